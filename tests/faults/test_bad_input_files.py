"""Bad input files and paths are refused before anything starts (exit 2, the file or
key named, no traceback), and at mission upload (MAV_MISSION_RESULT + STATUSTEXT reason)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from tests.helpers.e2e import ROOT, SCENARIOS
from tests.helpers.faults import M, Procs, RawGcs, autopilot_argv, free_port, item_int, upload

BINARY = bytes(range(256)) * 8  # not UTF-8


def _paper() -> dict:
    return yaml.safe_load((SCENARIOS / "paper-fig3.4.yaml").read_text())


def _tools(scenario: Path, tmp: Path) -> dict[str, list[str]]:
    py = sys.executable
    return {
        "mission.py": [py, str(ROOT / "gcs_tools" / "mission.py"), str(scenario),
                       "--out", str(tmp / "run"), "--ports", "auto"],
        "plant_sim": [py, "-m", "plant_sim", "--scenario", str(scenario)],
        "autopilot --comms": [py, "-m", "autopilot", "--sysid", "1", "--comms", str(scenario)],
        "fleet": [py, "-m", "gcs_tools.fleet", str(scenario), "--ports", "auto",
                  "--out", str(tmp / "fleet")],
        "sweep": [py, "-m", "gcs_tools.sweep", str(scenario), "--out", str(tmp / "sweep")],
        "report": [py, "-m", "gcs_tools.report", "--tlog", str(tmp / "none.tlog"), "--scenario",
                   str(scenario), "--out", str(tmp / "report")],
        "scenario": [py, "-m", "scenario", str(scenario)],
    }


def _refused(argv: list[str], *needles: str) -> str:
    res = subprocess.run(argv, cwd=ROOT, capture_output=True, text=True, timeout=120)
    out = res.stdout + res.stderr
    assert res.returncode == 2, f"exit {res.returncode}\n{out}"
    assert "Traceback" not in out, out
    for needle in needles:
        assert needle in out, out
    return out


@pytest.mark.parametrize("tool", ["mission.py", "plant_sim", "autopilot --comms", "fleet", "sweep",
                                  "report", "scenario"])
def test_binary_scenario_file_is_a_config_error_naming_it(tmp_path, tool):
    bad = tmp_path / "binary.yaml"
    bad.write_bytes(BINARY)
    _refused(_tools(bad, tmp_path)[tool], str(bad), "not a text (UTF-8) file")


@pytest.mark.parametrize("tool", ["mission.py", "plant_sim", "autopilot --comms", "fleet", "sweep",
                                  "report", "scenario"])
def test_missing_scenario_file_is_named_once(tmp_path, tool):
    """A missing scenario file is named once ("F: cannot read: ..."), not twice."""
    missing = tmp_path / "missing.yaml"
    out = _refused(_tools(missing, tmp_path)[tool], f"{missing}: cannot read")
    assert out.count(str(missing)) == 1, out


def test_binary_waypoint_file_is_a_config_error_naming_it(tmp_path):
    (tmp_path / "lines.waypoints").write_bytes(BINARY)
    data = _paper()
    data["path"] = "lines.waypoints"
    scenario = tmp_path / "s.yaml"
    scenario.write_text(yaml.safe_dump(data))
    for tool in ("mission.py", "plant_sim", "scenario"):
        _refused(_tools(scenario, tmp_path)[tool], "lines.waypoints", "not a text (UTF-8) file")


@pytest.mark.parametrize(("change", "needles"), [
    ({"controller": {"lookahead": 0.5}}, ("controller.lookahead", "Theorem 3.4")),
    ({"path": [[0.0, 0.0, 50.0], [3000.0, 0.0, -20.0]]}, ("path[1]", "above the sea surface")),
], ids=["los-condition", "above-surface"])
def test_scenario_checked_at_load_before_anything_starts(tmp_path, change, needles):
    data = _paper()
    for key, value in change.items():
        data[key] = {**data[key], **value} if isinstance(value, dict) else value
    scenario = tmp_path / "s.yaml"
    scenario.write_text(yaml.safe_dump(data))
    out = _refused(_tools(scenario, tmp_path)["mission.py"], *needles)
    assert "started plant" not in out


def test_mission_upload_refuses_a_path_above_the_surface_and_a_bad_lookahead(tmp_path):
    gcs_port = free_port()
    with Procs(tmp_path) as procs:
        procs.start("autopilot", autopilot_argv(1, free_port(), gcs_port, "--no-zenoh"))
        with RawGcs(gcs_port) as gcs:
            assert gcs.hello() is not None
            good = [(0.0, 0.0, 40.0), (3000.0, 0.0, 40.0)]
            ack = upload(gcs, 1, [item_int(gcs.mav, 1, k, *p) for k, p in enumerate(good)])
            assert ack is not None and ack.type == M.MAV_MISSION_ACCEPTED
            above = [(0.0, 0.0, 40.0), (3000.0, 0.0, -20.0)]
            ack = upload(gcs, 1, [item_int(gcs.mav, 1, k, *p) for k, p in enumerate(above)])
            assert ack is not None and ack.type == M.MAV_MISSION_INVALID
            assert gcs.wait_text("above the surface") is not None
            assert gcs.set_param(1, "LOS_DELTA", 0.5) == pytest.approx(0.5)
            ack = upload(gcs, 1, [item_int(gcs.mav, 1, k, *p) for k, p in enumerate(good)])
            assert ack is not None and ack.type == M.MAV_MISSION_INVALID
            text = gcs.wait_text("LOS_DELTA")
            assert text is not None and "Theorem 3.4" in text
            assert gcs.download(1) == [pytest.approx(p) for p in good]  # the first one kept

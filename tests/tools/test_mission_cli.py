"""mission.py's command line and what it derives from the scenario: the vehicles' parameters,
the processes' command lines, bad scenarios and bad flags (exit 2, nothing started)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import yaml

from gcs_tools.run.launch import Launcher
from gcs_tools.run.options import RunOptions
from gcs_tools.run.ports import plan_ports
from scenario.defaults import TUNABLES
from scenario.loader import load_scenario
from scenario.parameters import vehicle_parameters
from tests.helpers import ROOT as REPO

REFERENCE = REPO / "scenarios" / "paper-fig3.4.yaml"


def _file_value(raw: dict, key: str):
    """A dotted scenario key's value as written in the file, or None if the file leaves it."""
    node = raw
    for part in key.split("."):
        if not isinstance(node, dict) or part not in node:
            return None
        node = node[part]
    return node


def test_vehicle_parameters_follow_the_scenario() -> None:
    """Every parameter of vehicle 2 is what the file says, or the one defaults table's value
    where it says nothing: its offset, its links (gamma_2i of formation.links, both
    directions, 0 for a pair not listed), and one parameter per tunable, nothing else."""
    raw = yaml.safe_load(REFERENCE.read_text())
    sc = load_scenario(REFERENCE)
    params = vehicle_parameters(sc, 2)
    names = [name for name, _ in params]
    assert len(names) == len(set(names)), names
    got = dict(params)
    spec = next(v for v in raw["vehicles"] if v["id"] == 2)
    assert (got.pop("FORM_DX"), got.pop("FORM_DY"), got.pop("FORM_DZ")) == tuple(spec["offset"])
    weights = {frozenset((i, j)): w for i, j, w in raw["formation"]["links"]}
    for other in (v["id"] for v in raw["vehicles"] if v["id"] != 2):
        assert got.pop(f"FORM_G_{other}") == weights.get(frozenset((2, other)), 0.0), other
    assert "FORM_G_2" not in got  # no link to itself
    for t in TUNABLES:
        written = _file_value(raw, t.key)
        if t.key == "controller.guidance":
            want = float(["los", "ilos"].index(written or "los"))
        elif t.key == "turn_radius":
            want = 0.0  # one straight line: no corner to round
        else:
            want = t.default if written is None else float(written)
        assert got.pop(t.param) == want, t.key
    assert not got, got  # nothing the scenario and the table do not name


def test_launcher_command_lines() -> None:
    ports = plan_ports([1, 2, 3])
    opts = RunOptions(speed=2.0)
    plant = Launcher("py").plant(Path("/r/scenario.yaml"), ports, opts)
    assert plant[:5] == ["py", "-m", "plant_sim", "--scenario", "/r/scenario.yaml"]
    assert "1=4560" in plant and "3=4562" in plant and "--realtime" in plant
    assert plant[plant.index("--speed") + 1] == "2"
    ap = Launcher("py").autopilot(2, Path("/r/scenario.yaml"), ports, "fleet-1", opts)
    joined = " ".join(ap)
    assert "--sysid 2 --plant-port 4561 --gcs-port 14541" in joined
    assert "--comms /r/scenario.yaml --fleet fleet-1" in joined
    assert "--zenoh-listen tcp/127.0.0.1:7448" in joined
    connects = [ap[k + 1] for k, a in enumerate(ap) if a == "--zenoh-connect"]
    assert connects == ["tcp/127.0.0.1:7447"]  # the lower ids only: each pair linked once
    assert "--zenoh-mesh" in ap and "--zenoh-mesh" in plant
    assert [plant[k + 1] for k, a in enumerate(plant) if a == "--zenoh-connect"] == [
        "tcp/127.0.0.1:7447", "tcp/127.0.0.1:7448", "tcp/127.0.0.1:7449"]


def test_bad_scenario_exits_2_and_starts_nothing(tmp_path: Path) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text(REFERENCE.read_text().replace("cross_track: [-25.0, -25.0]", "cross_track: [1]"))
    out = tmp_path / "run"
    res = subprocess.run(
        [sys.executable, str(REPO / "gcs_tools" / "mission.py"), str(bad), "--out", str(out)],
        capture_output=True, text=True, cwd=tmp_path, timeout=60,
    )  # fmt: skip
    assert res.returncode == 2
    assert "vehicles[1].start.cross_track: expected 2 numbers, got 1" in res.stderr
    assert not out.exists()  # no folder, so no process logs: nothing was started
    helped = subprocess.run(
        [sys.executable, "-m", "gcs_tools.mission", "--help"],
        capture_output=True, text=True, cwd=REPO, timeout=60,
    )  # fmt: skip
    assert helped.returncode == 0 and "--ports" in helped.stdout


def test_command_line_checks(tmp_path: Path) -> None:
    mission = [sys.executable, str(REPO / "gcs_tools" / "mission.py"), str(REFERENCE)]

    def run(*args: str) -> subprocess.CompletedProcess[str]:
        return subprocess.run([*mission, *args], capture_output=True, text=True, cwd=tmp_path,
                              timeout=60)

    res = run("--vehicle", "1=127.0.0.1:14540")
    assert res.returncode == 2 and "--vehicle needs --no-spawn" in res.stderr
    res = run("--no-spawn", "--realtime")
    assert res.returncode == 2 and "with --no-spawn give them to the plant" in res.stderr
    res = run("--no-spawn", "--vehicle", "7=127.0.0.1:14546")
    assert res.returncode == 2 and "--vehicle 7: no vehicle with id 7" in res.stderr
    res = run("--no-spawn", "--vehicle", "1=nohost")
    assert res.returncode == 2 and "expected J=HOST:PORT" in res.stderr
    res = run("--gcs-out", "tcp:1.2.3.4")
    assert res.returncode == 2 and "udpout:HOST:PORT" in res.stderr
    res = run("--print-commands")
    assert res.returncode == 0, res.stderr
    lines = res.stdout.splitlines()
    assert lines[0].startswith("python -m plant_sim --scenario ") and "1=4560" in lines[0]
    assert "--sysid 2 --plant-port 4561 --gcs-port 14541" in lines[2]
    assert lines[-1].endswith("--no-spawn --vehicle 1=127.0.0.1:14540 --vehicle 2=127.0.0.1:14541 "
                              "--vehicle 3=127.0.0.1:14542")
    assert not list(tmp_path.iterdir())  # nothing written, nothing started
    res = run("--help")
    assert "attach mode (--no-spawn)" in res.stdout and "--gcs-out" in res.stdout

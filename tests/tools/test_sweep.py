"""The sweep runner (gcs_tools.sweep): planning, and two tiny real runs in parallel."""

from __future__ import annotations

import csv
import subprocess
import sys

import pytest
import yaml

from gcs_tools import sweep
from scenario.loader import parse_scenario
from tests.helpers import ROOT


def _base() -> dict:
    return yaml.safe_load((ROOT / "scenarios" / "paper-fig3.4.yaml").read_text())


def test_plan_is_the_product_of_values_and_seeds():
    sets = [sweep.parse_set("comms.loss.p=0,0.3"), sweep.parse_set("speed=1.5,2")]
    specs = sweep.plan(_base(), sets, seeds=3)
    assert len(specs) == 2 * 2 * 3
    assert len({s.tag for s in specs}) == len(specs)
    assert len({s.scenario["name"] for s in specs}) == len(specs)  # own Zenoh fleet each
    combos = {(dict(s.values)["comms.loss.p"], dict(s.values)["speed"], s.seed) for s in specs}
    assert len(combos) == 12
    for s in specs:
        sc = parse_scenario(s.scenario)
        assert sc.comms.loss.model == "bernoulli"  # switched from 'none' by setting p
        assert sc.comms.loss.p == dict(s.values)["comms.loss.p"]
        assert sc.speed == dict(s.values)["speed"]
        assert sc.comms.seed == s.seed


def test_set_key_paths_and_values():
    data = {"vehicles": [{"id": 1, "start": {"u": 0.5}}]}
    sweep.set_key(data, "vehicles.0.start.u", 1.25)
    sweep.set_key(data, "comms.latency", 0.5)
    assert data["vehicles"][0]["start"]["u"] == 1.25
    assert data["comms"] == {"latency": 0.5}
    assert sweep.parse_set("a.b=1,0.5,x") == ("a.b", [1, 0.5, "x"])
    with pytest.raises(ValueError):
        sweep.parse_set("nokey")


def test_invalid_combination_starts_nothing(tmp_path):
    proc = subprocess.run(
        [sys.executable, "-m", "gcs_tools.sweep", str(ROOT / "scenarios" / "paper-fig3.4.yaml"),
         "--set", "comms.loss.p=0,7", "--out", str(tmp_path / "out")],
        cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    assert "comms.loss.p" in proc.stderr
    assert not (tmp_path / "out").exists()


@pytest.mark.e2e
def test_two_tiny_runs_in_parallel(tmp_path):
    """Two 6 s runs of the paper scenario at once (loss 0 and 0.5): one CSV row each, the
    loss shows in the figures, the plot is written, and no run pinned its processes."""
    out = tmp_path / "sweep"
    proc = subprocess.run(
        [sys.executable, "-m", "gcs_tools.sweep", str(ROOT / "scenarios" / "paper-fig3.4.yaml"),
         "--set", "comms.loss.p=0,0.5", "--jobs", "2", "--duration", "6", "--window", "3",
         "--plot", "loss_ratio", "--out", str(out)],
        cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    rows = list(csv.DictReader(open(out / "sweep.csv")))
    assert [float(r["comms.loss.p"]) for r in rows] == [0.0, 0.5]
    for r in rows:
        assert r["exit_status"] == "0"
        assert float(r["final_cross_track_m"]) > 0.0  # the vehicles start 20-35 m off
        assert float(r["formation_speed_m_s"]) > 0.0
        assert (out / "runs" / r["run"] / "telemetry.tlog").stat().st_size > 0
        # Parallel runs are not pinned to CPUs (each would pin its plant to the same one).
        assert "pinned to CPU" not in (out / "runs" / r["run"] / "mission.log").read_text()
    if rows[0]["loss_ratio"]:  # summary.json figures (gcs_tools.report), when written
        assert float(rows[0]["loss_ratio"]) == 0.0
        assert 0.3 < float(rows[1]["loss_ratio"]) < 0.7
    assert (out / "sweep_loss_ratio.png").stat().st_size > 1000

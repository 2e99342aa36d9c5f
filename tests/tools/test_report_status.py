"""``python -m gcs_tools.report DIR`` keeps what happened to the run: the status and the
``runner`` block of the summary.json that mission.py wrote (a rebuilt report of an
interrupted run must not say "completed" nor lose its exit status), and without an earlier summary
it judges the status from the telemetry instead of assuming "completed"."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import pytest

from gcs_tools.results import report
from gcs_tools.run.options import EXIT_SIGINT
from tests.tools.test_mission_runner import SLEEPER, FakeLauncher, _InterruptedRun, _run


def _interrupted_run(tmp_path: Path, clock_runs: bool, duration: float | None = None) -> Path:
    launcher = FakeLauncher(tmp_path / "flags")
    if not clock_runs:  # a plant that never starts the clock: interrupted at t = 0
        launcher.plant = lambda *a: SLEEPER  # type: ignore[method-assign]
    run = _run(tmp_path, launcher, _InterruptedRun, report=True, plots=False)
    if duration is not None:  # longer than the stand-ins' 3 s of telemetry
        run.scenario = dataclasses.replace(run.scenario, duration=duration)
    assert run.execute() == EXIT_SIGINT
    return tmp_path / "run"


@pytest.mark.e2e
@pytest.mark.parametrize("clock_runs", [False, True], ids=["before-the-clock", "mid-run"])
def test_rebuilt_report_keeps_the_status_and_runner(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], clock_runs: bool
) -> None:
    out = _interrupted_run(tmp_path, clock_runs)
    before = json.loads((out / "summary.json").read_text())
    assert before["status"] == "interrupted during record"
    capsys.readouterr()
    assert report.main([str(out), "--no-plots"]) == 0
    printed = capsys.readouterr().out
    after = json.loads((out / "summary.json").read_text())
    assert after["status"] == "interrupted during record"
    assert after["runner"] == before["runner"] and after["runner"]["exit_status"] == EXIT_SIGINT
    assert "completed" not in printed and "interrupted during record" in printed


@pytest.mark.e2e
def test_report_without_summary_does_not_call_a_cut_run_completed(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = _interrupted_run(tmp_path, clock_runs=False, duration=1000.0)
    (out / "summary.json").unlink()
    assert report.main([str(out), "--no-plots"]) == 0
    status = json.loads((out / "summary.json").read_text())["status"]
    assert not status.startswith("completed"), status
    assert status.startswith("incomplete: the telemetry ends at t = "), status


def test_telemetry_status() -> None:
    assert report.telemetry_status({"sim_time_s": None, "duration_s": 10.0}).startswith(
        "not started")
    assert report.telemetry_status({"sim_time_s": 0.0, "duration_s": 10.0}).startswith(
        "not started")
    assert report.telemetry_status({"sim_time_s": 4.0, "duration_s": 10.0}) == (
        "incomplete: the telemetry ends at t = 4.0 s of 10 s")
    assert report.telemetry_status({"sim_time_s": 9.5, "duration_s": 10.0}) == "completed"


def test_link_line_says_delivered_and_lost_are_per_receiver() -> None:
    """3571 samples sent to two receivers each are 7142 receptions: "3571 sent, 7140
    delivered" would read as more delivered than sent, so the line says per receiver."""
    s = {"scenario": "x", "status": "completed", "sim_time_s": 300.0, "duration_s": 300.0,
         "wall": {}, "thresholds": {"cross_track_m": 1.0, "formation_m": 0.5},
         "vehicles": {}, "formation": {}, "u_d_m_s": 1.5,
         "link": {"sent": 3571, "delivered": 7140, "lost": 2, "loss_ratio": 2 / 7142}}
    line = report.format_summary(s).splitlines()[-1]
    assert line == "  links: 3571 samples sent; per receiver 7140 delivered, 2 lost (0.0 %)"

"""``python -m gcs_tools.monitor --run DIR`` on a run that has finished says so and exits 0
(rather than waiting for ever), and stops by itself when the run it watches ends."""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import pytest

from gcs_tools.run.monitor import run_finished
from gcs_tools.run.options import EXIT_OK, RUN_ENDED
from tests.helpers import ROOT
from tests.tools.test_mission_runner import FakeLauncher, _run

MONITOR = [sys.executable, "-m", "gcs_tools.monitor", "--lines", "--interval", "0.5"]


@pytest.mark.e2e
def test_monitor_on_a_finished_run_says_so_and_exits(tmp_path: Path) -> None:
    run = _run(tmp_path, FakeLauncher(tmp_path / "flags"), report=True, plots=False)
    assert run.execute() == EXIT_OK
    out = tmp_path / "run"
    assert (out / "mission.log").read_text().rstrip().endswith(f"{RUN_ENDED} 0")
    mon = subprocess.run([*MONITOR, "--run", str(out)], cwd=ROOT, capture_output=True,
                         text=True, timeout=60)
    assert mon.returncode == 0, mon.stderr
    assert f"the run in {out} has finished (exit status 0, completed at t = " in mon.stderr


def test_monitor_stops_when_the_watched_run_ends(tmp_path: Path) -> None:
    log = tmp_path / "mission.log"
    log.write_text("x INFO vehicle 1 ports: plant 1, gcs 9, zenoh 3\n")  # nobody on port 9
    mon = subprocess.Popen([*MONITOR, "--run", str(tmp_path), "--wait", "60"], cwd=ROOT,
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        time.sleep(2.0)
        assert mon.poll() is None  # still watching
        with log.open("a") as f:
            f.write(f"x INFO {RUN_ENDED} 130\n")
        _, err = mon.communicate(timeout=30)
    finally:
        if mon.poll() is None:
            mon.kill()
            mon.wait()
    assert mon.returncode == 0, err
    assert "has finished (exit status 130)" in err


def test_run_finished_reads_the_last_line(tmp_path: Path) -> None:
    assert run_finished(tmp_path) is None  # no mission.log yet
    (tmp_path / "mission.log").write_text(f"a INFO {RUN_ENDED} 1\nb INFO run x -> y\n")
    assert run_finished(tmp_path) is None  # a new run began in the same folder

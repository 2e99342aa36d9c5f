"""``python -m gcs_tools.fleet`` tells the truth about how it ended: left unarmed it
prints the plant's reason on its own stderr (not only in a temporary folder's plant.log) when
``--hold-timeout S`` runs out, waits for ever by default, and exits as mission.py does (1 on a
failure, 130 on Ctrl-C, 143 on SIGTERM)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from gcs_tools.run.fleet import FLEET_HOLD_TIMEOUT, Fleet, parse_args
from gcs_tools.run.launch import Launcher
from gcs_tools.run.options import EXIT_FAILED, EXIT_SIGINT, EXIT_SIGTERM, RunOptions
from tests.helpers import ROOT
from tests.helpers.e2e import lean_pair


def _start(tmp_path: Path, *extra: str) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, "-m", "gcs_tools.fleet", str(lean_pair(tmp_path)), "--ports", "auto",
         "--out", str(tmp_path / "fleet"), *extra],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        env={**os.environ, "PYTHONUNBUFFERED": "1"})


def _wait_up(proc: subprocess.Popen[str]) -> None:
    """Until fleet printed its attach command (every process started)."""
    assert proc.stdout is not None
    deadline = time.monotonic() + 60
    for line in proc.stdout:
        if "run it with:" in line:
            return
        assert time.monotonic() < deadline, "fleet never printed its attach command"
    raise AssertionError(f"fleet ended before it was up: {proc.wait(timeout=30)}")


@pytest.mark.e2e
def test_fleet_left_unarmed_prints_why_and_exits_1(tmp_path: Path) -> None:
    proc = _start(tmp_path, "--hold-timeout", "2")
    try:
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == EXIT_FAILED, err
    assert "plant exited unexpectedly (exit code 3)" in err, err
    assert "Clock held at t=0: waiting for vehicle(s) 1, 2" in err, err
    assert "no progress for 2 s wall (--hold-timeout)" in err, err


@pytest.mark.e2e
@pytest.mark.parametrize(("sig", "code"), [(signal.SIGINT, EXIT_SIGINT),
                                           (signal.SIGTERM, EXIT_SIGTERM)])
def test_fleet_signals_exit_as_mission_py(tmp_path: Path, sig: int, code: int) -> None:
    proc = _start(tmp_path)
    try:
        _wait_up(proc)
        proc.send_signal(sig)
        proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == code


def test_fleet_holds_for_ever_by_default_and_passes_the_timeout(tmp_path: Path) -> None:
    assert FLEET_HOLD_TIMEOUT == 0.0 and parse_args(["s.yaml"]).hold_timeout == 0.0
    assert parse_args(["s.yaml", "--hold-timeout", "30"]).hold_timeout == 30.0
    with pytest.raises(SystemExit):
        parse_args(["s.yaml", "--hold-timeout", "-1"])
    fleet = Fleet(lean_pair(tmp_path), tmp_path / "f", ports="auto", hold_timeout=7.5)
    argv = Launcher().plant(fleet.scenario_file, fleet.ports, fleet.options)
    assert argv[argv.index("--hold-timeout") + 1] == "7.5"
    # mission.py's runs leave the plant its own default (120 s)
    assert "--hold-timeout" not in Launcher().plant(fleet.scenario_file, fleet.ports,
                                                    RunOptions())

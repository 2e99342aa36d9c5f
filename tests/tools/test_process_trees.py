"""Every tool stops every process it started on SIGTERM/SIGINT, and its children die
with it even when it is SIGKILLed (gcs_tools.run.processes: PR_SET_PDEATHSIG)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from gcs_tools.run.processes import popen
from tests.helpers.e2e import ROOT, SCENARIOS
from tests.helpers.proctree import cmdlines, gone_within, kill_all, watch_tree

pytestmark = [pytest.mark.e2e, pytest.mark.timeout(180)]
ENV = {**os.environ, "PYTHONUNBUFFERED": "1",
       "PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")}


def _count(procs, needle: str) -> int:
    return sum(needle in c for c in cmdlines(procs))


def _start(argv: list[str], tmp: Path) -> subprocess.Popen:
    log = open(tmp / "tool.log", "wb")  # noqa: SIM115 - the child holds it
    proc = subprocess.Popen(argv, cwd=ROOT, stdout=log, stderr=subprocess.STDOUT,
                            stdin=subprocess.DEVNULL, env=ENV)
    log.close()
    return proc


def _stop_and_check(proc: subprocess.Popen, seen, sig: int, tmp: Path) -> int | None:
    """Send ``sig`` to the tool; every descendant seen must be gone soon after."""
    proc.send_signal(sig)
    try:
        code = proc.wait(timeout=60)
    except subprocess.TimeoutExpired:
        proc.kill()
        code = None
    left = gone_within(seen, 20.0)
    kill_all(left)
    log = (tmp / "tool.log").read_text(errors="replace")[-3000:]
    assert not left, f"still running after {signal.Signals(sig).name}: {cmdlines(left)}\n{log}"
    assert code is not None, f"the tool did not exit on {signal.Signals(sig).name}\n{log}"
    return code


def _fleet_ready(procs) -> bool:
    return _count(procs, "-m plant_sim") == 1 and _count(procs, "-m autopilot") == 3


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT, signal.SIGKILL])
def test_fleet_leaves_no_process(tmp_path, sig):
    proc = _start([sys.executable, "-m", "gcs_tools.fleet",
                   str(SCENARIOS / "paper-fig3.4.yaml"), "--ports", "auto",
                   "--out", str(tmp_path / "logs")], tmp_path)
    seen = watch_tree(proc, _fleet_ready, 60.0)
    time.sleep(1.0)  # the children are past their start-up (signal handlers installed)
    code = _stop_and_check(proc, seen, sig, tmp_path)
    if sig == signal.SIGTERM:
        assert code == 128 + signal.SIGTERM
    elif sig == signal.SIGINT:
        assert code == 128 + signal.SIGINT  # as mission.py, not 0


def test_popen_child_dies_with_its_parent_thread_exit(tmp_path):
    """A child started through gcs_tools.run.processes.popen by a process that is SIGKILLed."""
    code = (f"import sys, time; sys.path.insert(0, {str(ROOT)!r})\n"
            "from gcs_tools.run.processes import popen\n"
            "popen([sys.executable, '-c', 'import time; time.sleep(120)'])\n"
            "time.sleep(120)\n")
    parent = popen([sys.executable, "-c", code])
    try:
        seen = watch_tree(parent, lambda d: len(d) == 1, 30.0)
    finally:
        parent.kill()
        parent.wait()
    left = gone_within(seen, 10.0)
    kill_all(left)
    assert not left


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_monitor_stops_on_a_signal(tmp_path, sig):
    """gcs_tools.monitor starts no process; a signal ends it at once, its tlog closed."""
    from tests.helpers.faults import free_port

    tlog = tmp_path / "mon.tlog"
    proc = _start([sys.executable, "-m", "gcs_tools.monitor", "--vehicle",
                   f"1=127.0.0.1:{free_port()}", "--wait", "120", "--lines", "--tlog", str(tlog)],
                  tmp_path)
    deadline = time.monotonic() + 60
    while not tlog.exists():  # up, its tlog open
        assert proc.poll() is None and time.monotonic() < deadline
        time.sleep(0.1)
    time.sleep(0.5)
    t0 = time.monotonic()
    code = _stop_and_check(proc, set(), sig, tmp_path)
    assert time.monotonic() - t0 < 10.0
    assert code == (128 + signal.SIGTERM if sig == signal.SIGTERM else 0)


def _bench_ready(procs) -> bool:
    return _count(procs, "-m plant_sim") == 1 and _count(procs, "bench.echo_autopilot") == 3


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGKILL])
def test_bench_leaves_no_process(tmp_path, sig):
    # a long transport case (the plant with its stand-ins), stopped while it runs
    proc = _start([sys.executable, "-m", "bench", "--cases", "transport", "--repeat", "1",
                   "--out", str(tmp_path / "bench.json")], tmp_path)
    seen = watch_tree(proc, _bench_ready, 90.0)
    time.sleep(1.0)
    code = _stop_and_check(proc, seen, sig, tmp_path)
    if sig == signal.SIGTERM:
        assert code == 128 + signal.SIGTERM
    assert not (tmp_path / "bench.json").exists()


def _mission_ready(procs) -> bool:
    return _count(procs, "-m plant_sim") == 1 and _count(procs, "-m autopilot") == 3


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGKILL])
def test_mission_leaves_no_process(tmp_path, sig):
    """mission.py stops its processes on SIGTERM; SIGKILLed, its children still go
    (PR_SET_PDEATHSIG)."""
    proc = _start([sys.executable, str(ROOT / "gcs_tools" / "mission.py"),
                   str(SCENARIOS / "paper-fig3.4.yaml"), "--ports", "auto", "--max-speed", "1",
                   "--no-pin", "--out", str(tmp_path / "run")], tmp_path)
    seen = watch_tree(proc, _mission_ready, 60.0)
    time.sleep(1.0)
    code = _stop_and_check(proc, seen, sig, tmp_path)
    if sig == signal.SIGTERM:
        assert code == 128 + signal.SIGTERM

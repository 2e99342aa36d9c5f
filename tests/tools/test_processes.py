"""The process manager (gcs_tools.run.processes): children and grandchildren stopped on exit, on an
exception and on a signal; an unexpected exit reported with its code and log tail."""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from gcs_tools.run.processes import ProcessExited, ProcessGroup
from tests.helpers import ROOT as REPO
from tests.helpers import process_alive

SLEEPER = [sys.executable, "-c", "import time; time.sleep(60)"]


def test_process_group_stops_children_on_exit_and_on_exception(tmp_path: Path) -> None:
    with ProcessGroup(tmp_path) as group:
        procs = [group.start(f"sleeper-{k}", SLEEPER) for k in range(3)]
        assert all(p.poll() is None for p in procs)
    assert not any(process_alive(p.pid) for p in procs)
    with pytest.raises(RuntimeError, match="boom"), ProcessGroup(tmp_path) as group:
        proc = group.start("sleeper", SLEEPER)
        raise RuntimeError("boom")
    assert not process_alive(proc.pid)
    assert (tmp_path / "sleeper.log").exists()


def test_process_group_escalates_to_sigkill_and_reaches_grandchildren(tmp_path: Path) -> None:
    stubborn = (
        "import signal, subprocess, sys, time\n"
        "signal.signal(signal.SIGINT, signal.SIG_IGN)\n"
        "signal.signal(signal.SIGTERM, signal.SIG_IGN)\n"
        "p = subprocess.Popen([sys.executable, '-c', 'import time; time.sleep(60)'])\n"
        "print(p.pid, flush=True)\n"
        "time.sleep(60)\n"
    )
    group = ProcessGroup(tmp_path, sigint_timeout=0.3, sigterm_timeout=0.3)
    with group:
        proc = group.start("stubborn", [sys.executable, "-c", stubborn])
        deadline = time.monotonic() + 10
        while not proc.tail().strip() and time.monotonic() < deadline:
            time.sleep(0.05)
        grandchild = int(proc.tail().strip())
    assert proc.returncode == -signal.SIGKILL
    deadline = time.monotonic() + 5
    while process_alive(grandchild) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not process_alive(grandchild)


def test_unexpected_exit_is_reported_with_code_and_log_tail(tmp_path: Path) -> None:
    with ProcessGroup(tmp_path) as group:
        group.start("sleeper", SLEEPER)
        group.start("crasher", [sys.executable, "-c", "print('bad gain'); raise SystemExit(3)"])
        deadline = time.monotonic() + 10
        while not group.unexpected_exits() and time.monotonic() < deadline:
            time.sleep(0.05)
        with pytest.raises(ProcessExited) as info:
            group.check()
    assert info.value.name == "crasher" and info.value.returncode == 3
    assert "exit code 3" in str(info.value) and "bad gain" in str(info.value)


RUNNER = """
import sys, time
from pathlib import Path
from gcs_tools.run.processes import ProcessGroup
try:
    with ProcessGroup(Path(sys.argv[1])) as group:
        for k in range(3):
            group.start(f"s{k}", [sys.executable, "-c", "import time; time.sleep(60)"])
        print(" ".join(str(p.pid) for p in group.processes), flush=True)
        time.sleep(60)
except KeyboardInterrupt:
    sys.exit(130)
"""


def test_sigint_to_the_runner_stops_its_children(tmp_path: Path) -> None:
    runner = subprocess.Popen(
        [sys.executable, "-c", RUNNER, str(tmp_path)], stdout=subprocess.PIPE, text=True, cwd=REPO
    )
    try:
        assert runner.stdout is not None
        pids = [int(p) for p in runner.stdout.readline().split()]
        assert len(pids) == 3 and all(process_alive(p) for p in pids)
        runner.send_signal(signal.SIGINT)
        assert runner.wait(15) == 130
        assert not any(process_alive(p) for p in pids)
    finally:
        runner.kill()
        runner.wait()

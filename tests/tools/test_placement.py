"""CPU placement of a run's processes (gcs_tools.run.placement): the layout rule, and pinning."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from gcs_tools.run import placement


def test_paper_layout_on_two_cpus() -> None:
    """The measured layout: plant + the last-served vehicle on one CPU, the first two
    vehicles and the ground station on the other."""
    p = placement.plan([0, 1], [1, 2, 3])
    assert p is not None
    assert p.plant == {0}
    assert {j: set(c) for j, c in p.autopilots.items()} == {1: {1}, 2: {1}, 3: {0}}
    assert p.gcs == {1}


def test_spin_budgets_follow_the_layout() -> None:
    """The autopilot beside the plant never polls; in a small fleet the others poll 1 ms, in a
    bigger one they keep the autopilot's default (None)."""
    p = placement.plan([0, 1], [1, 2, 3])
    assert p is not None
    assert p.spin == {1: placement.SMALL_FLEET_SPIN, 2: placement.SMALL_FLEET_SPIN, 3: 0.0}
    big = placement.plan([0, 1], list(range(1, 11)))
    assert big is not None
    for j, cpus in big.autopilots.items():
        assert big.spin[j] == (0.0 if cpus == big.plant else None)


def test_autopilot_refuses_a_bad_spin_budget() -> None:
    for bad in ("-1", "nan", "inf"):
        res = subprocess.run([sys.executable, "-m", "autopilot", "--sysid", "1", "--spin-us", bad],
                             capture_output=True, text=True, timeout=60)
        assert res.returncode == 2, res.stderr
        assert "--spin-us must be a finite number >= 0" in res.stderr


@pytest.mark.parametrize("cpus", [[0, 1], [2, 5], [0, 1, 2, 3], list(range(8))])
@pytest.mark.parametrize("n", [1, 2, 3, 10, 30])
def test_loads_are_balanced(cpus: list[int], n: int) -> None:
    """Counting the plant as one vehicle's load, no CPU carries more than one more than
    another; every process gets one CPU of those allowed, the plant's CPU never the GCS."""
    p = placement.plan(cpus, list(range(1, n + 1)))
    assert p is not None
    load = {c: 0 for c in cpus}
    (plant_cpu,) = p.plant
    load[plant_cpu] += 1
    for j in range(1, n + 1):
        (c,) = p.autopilots[j]
        load[c] += 1
    assert max(load.values()) - min(load.values()) <= 1
    assert plant_cpu in cpus and p.gcs == set(cpus) - {plant_cpu}
    # The first vehicles served are on CPUs without the plant while there are such CPUs free.
    assert plant_cpu not in p.autopilots[1]


def test_one_run_at_a_time_claims_the_layout(tmp_path) -> None:
    """The claim is exclusive across processes, and free again once its holder closes it or
    exits (even killed)."""
    first = placement.claim_layout(str(tmp_path))
    assert first is not None and first >= 0
    assert placement.claim_layout(str(tmp_path)) is None
    os.close(first)
    again = placement.claim_layout(str(tmp_path))
    assert again is not None and again >= 0
    os.close(again)
    code = ("import sys, time; from gcs_tools.run import placement\n"
            f"fd = placement.claim_layout({str(tmp_path)!r}); print(fd is not None, flush=True)\n"
            "time.sleep(60)\n")
    holder = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout is not None and holder.stdout.readline().strip() == "True"
        assert placement.claim_layout(str(tmp_path)) is None
    finally:
        holder.kill()
        holder.wait(timeout=10)
    fd = placement.claim_layout(str(tmp_path))
    assert fd is not None and fd >= 0
    os.close(fd)


def test_an_unusable_lock_directory_claims_and_refuses_nothing(tmp_path) -> None:
    assert placement.claim_layout(str(tmp_path / "no" / "such" / "dir")) == -1


def test_one_cpu_places_nothing() -> None:
    assert placement.plan([3], [1, 2, 3]) is None
    assert placement.plan([], [1]) is None


@pytest.mark.skipif(len(os.sched_getaffinity(0)) < 2, reason="needs two CPUs")
def test_pin_applies_to_every_thread_and_its_children() -> None:
    """A process with threads already running (as a started autopilot's Zenoh would be):
    every thread, and a thread started afterwards, runs on the given CPUs only."""
    code = ("import threading, time, os, sys\n"
            "ev = threading.Event()\n"
            "t = threading.Thread(target=ev.wait, daemon=True); t.start()\n"
            "print('ready', flush=True); sys.stdin.readline()\n"
            "got = [os.sched_getaffinity(0)]\n"
            "t2 = threading.Thread(target=lambda: got.append(os.sched_getaffinity(0))); "
            "t2.start(); t2.join()\n"
            "tids = [int(x) for x in os.listdir('/proc/self/task')]\n"
            "print(sorted(set().union(*got)), all(os.sched_getaffinity(x) == got[0] "
            "for x in tids), len(tids))\n")
    cpu = sorted(os.sched_getaffinity(0))[-1]
    with subprocess.Popen([sys.executable, "-c", code], stdin=subprocess.PIPE,
                          stdout=subprocess.PIPE, text=True) as proc:
        assert proc.stdout.readline().strip() == "ready"
        assert placement.pin(proc.pid, frozenset((cpu,))) is None
        out, _ = proc.communicate("go\n", timeout=30)
    cpus, same, threads = out.rsplit(" ", 2)
    assert cpus == str([cpu]) and same == "True" and int(threads) >= 2


def test_pin_reports_a_process_that_is_gone() -> None:
    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    proc.wait()
    assert placement.pin(proc.pid, frozenset((0,))) is not None

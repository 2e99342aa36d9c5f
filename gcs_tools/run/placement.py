"""Which CPUs each process of a run may use (measured: bench/README.md, third and fourth pass).

Left to itself, Linux moves the plant and the autopilots between CPUs every few cycles, and
each move starts a process on a CPU whose caches hold another process's data; on 2 vCPUs that
cost the paper mission a fifth of its speed. Pinned, each process keeps its CPU, and the
lockstep cycle is laid out so that both CPUs work from the moment the plant sends the states:

- the plant gets the first CPU, and counts as one autopilot's load there;
- the autopilots go, in sysid order (the order the plant sends their states), each to the CPU
  with the least load so far, a CPU without the plant first on a tie: the first-served
  vehicles run on the other CPUs while the plant is still sending, the last ones share the
  plant's CPU, which is free once the plant has sent;
- the ground station may use every CPU but the plant's (it wakes often, for little).

Busy-waiting follows the layout (``Placement.spin``, passed as ``autopilot --spin-us``; see
comms/hil.py for why the processes spin). The plant polls its CPU while it waits for the answers,
so an autopilot beside it blocks instead: two pollers on one CPU only hand it to each other at
every poll, and the plant's datagram wakes the autopilot on that same CPU. While no other CPU
hosts more than two autopilots, those poll up to ``SMALL_FLEET_SPIN`` = 1 ms: an autopilot that
blocks after one long cycle (a 10 Hz broadcast or telemetry step) is woken slowly on the next.
Bigger fleets keep the default (``None``: comms.busy_wait.AUTOPILOT_SPIN), which was faster for
them.

An autopilot alone beside the plant does not yield its CPU after its answer (``autopilot
--no-yield``): the plant is then waiting for the other CPU's answers, so its telemetry runs
there, not in the plant's serial phase after the last answer, where a yielded one ran and took
the plant's CPU (paper mission 1.8 % faster). With several autopilots beside the plant the yield
lets the next one's state go first, as everywhere else.

Pinning is for a machine that runs one SITL: ``gcs_tools.sweep`` turns it off for parallel
runs (``mission.py --no-pin``), which the scheduler then spreads over the CPUs. Two runs started
by hand at once would both put their plant on the first CPU, so a pinned run first claims the
layout (:func:`claim_layout`: a lock the kernel drops when the holder exits, however it exits);
a run that finds it claimed runs unpinned and says so.
"""

from __future__ import annotations

import fcntl
import os
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

LAYOUT_LOCK = "auv-formation-sitl-cpu-layout.lock"


@dataclass(frozen=True)
class Placement:
    """CPU sets: the plant's, each autopilot's (by sysid) and the ground station's."""

    plant: frozenset[int]
    autopilots: dict[int, frozenset[int]]
    gcs: frozenset[int]
    spin: dict[int, float | None]  # busy-wait budget (s) by sysid; None: the autopilot's default
    no_yield: frozenset[int] = frozenset()  # sysids alone beside the plant (autopilot --no-yield)


SMALL_FLEET_SPIN = 1e-3


def plan(cpus: Sequence[int], sysids: Sequence[int]) -> Placement | None:
    """The layout described in the module docstring, or None on one CPU (nothing to place)."""
    cpus = sorted(set(cpus))
    if len(cpus) < 2:
        return None
    plant_cpu = cpus[0]
    load = {c: 0 for c in cpus}
    load[plant_cpu] = 1
    autopilots = {}
    for j in sysids:
        # min() keeps the first of equal loads: the plant's CPU is first in the list, so put
        # it last for the tie rule.
        c = min(cpus[1:] + [plant_cpu], key=lambda c: load[c])
        load[c] += 1
        autopilots[j] = frozenset((c,))
    plant = frozenset((plant_cpu,))
    small = all(load[c] <= 2 for c in cpus)
    spin = {j: 0.0 if cpu == plant else SMALL_FLEET_SPIN if small else None
            for j, cpu in autopilots.items()}
    beside = [j for j, cpu in autopilots.items() if cpu == plant]
    no_yield = frozenset(beside) if len(beside) == 1 else frozenset()
    return Placement(plant, autopilots, frozenset(cpus[1:]), spin, no_yield)


def available_cpus() -> list[int]:
    """The CPUs this process may run on (a container or taskset may allow fewer than all)."""
    return sorted(os.sched_getaffinity(0))


def pin(pid: int, cpus: frozenset[int]) -> str | None:
    """Restrict every thread of process ``pid`` to ``cpus``; why not, or None. Threads the
    process starts later inherit the set from the thread that starts them."""
    try:
        tids = [int(t) for t in os.listdir(f"/proc/{pid}/task")]
    except OSError:
        tids = [pid]
    try:
        for tid in tids:
            os.sched_setaffinity(tid, cpus)
    except OSError as e:  # e.g. a thread that just ended, or a process already gone
        return str(e)
    return None


def claim_layout(directory: str | None = None) -> int | None:
    """Claim this machine's CPU layout for one run: a file descriptor holding an exclusive lock
    on ``LAYOUT_LOCK`` in ``directory`` (default: the temporary directory, shared by every user
    of the machine), or None if another run holds it. Close the descriptor to release it early.
    A lock file that cannot be opened (permissions, read-only directory) claims nothing and
    refuses nothing: the caller pins as before (-1 is returned, nothing to close)."""
    path = Path(directory or tempfile.gettempdir()) / LAYOUT_LOCK
    try:
        # Read-only is enough for flock, so a file another user created works too.
        fd = os.open(path, os.O_RDONLY | os.O_CREAT | os.O_CLOEXEC, 0o644)
    except OSError:
        return -1
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:  # BlockingIOError: held by another run
        os.close(fd)
        return None
    return fd

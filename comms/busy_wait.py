"""Busy waiting: the one home of the budgets and of the yielding poll before a blocking wait.

In lockstep each process sleeps and is woken several times a control period; a blocking wait
costs CPU per wake-up, and code run after a CPU has idled runs slower. A waiter may therefore
first poll for up to a budget of ``spin`` s, yielding the CPU between polls (``sched_yield``: a
runnable process or thread on the same CPU goes first, Zenoh's receive thread among them), then
block (:func:`wait_readable`: a socket) or poll at growing pauses (:func:`poll_wait`: a Zenoh
ring channel, which has no wake-up a loop could block on without a Python callback).

Budgets (:func:`budget`): none in real time (answers are not expected within a budget there);
else a process's ``--spin-us`` flag when given (``mission.py`` sets each autopilot's from its
CPU layout, gcs_tools.placement); else ``SITL_SPIN_US`` microseconds from the environment (one
budget for every process; 0 turns spinning off, as gcs_tools.sweep does when it runs several
missions at once); else the defaults ``PLANT_SPIN`` (the plant, for the answers and the
announced packets) and ``AUTOPILOT_SPIN`` (an autopilot, for the next sample and the medium's
records). Callers spin only while the last wait ended within the budget. The measurements
behind the defaults: bench/README.md, "Why the code is shaped this way".
"""

from __future__ import annotations

import math
import os
import select
import socket
import time
from collections.abc import Callable, Sequence
from typing import TypeVar

SPIN_ENV = "SITL_SPIN_US"
PLANT_SPIN = 1e-3  # s of yielding busy wait before blocking, by default (module docstring)
AUTOPILOT_SPIN = 0.5e-3
FIRST_PAUSE = 20e-6  # s: the first sleep of a poll_wait past its spin budget
MAX_PAUSE = 1e-3
OFF = {SPIN_ENV: "0"}  # the environment of processes that must not spin (several runs at once)

T = TypeVar("T")


def budget(default: float, flag: float | None = None, realtime: bool = False) -> float:
    """A process's busy-wait budget in s (module docstring): ``flag`` in s (a ``--spin-us``
    already converted), else ``SITL_SPIN_US``, else ``default``; 0 in real time."""
    if realtime:
        return 0.0
    if flag is not None:
        return flag
    raw = os.environ.get(SPIN_ENV)
    if raw is None:
        return default
    try:
        value = float(raw) * 1e-6
    except ValueError:
        return default
    return value if math.isfinite(value) and value > 0.0 else 0.0


def poll(ready: Callable[[], T], spin: float) -> T | None:
    """``ready()`` polled for up to ``spin`` s, yielding the CPU between polls: its first truthy
    result, or None when the budget ran out."""
    clock = time.perf_counter
    end = clock() + spin
    while True:
        result = ready()
        if result:
            return result
        if clock() >= end:
            return None
        os.sched_yield()


def wait_readable(socks: Sequence[socket.socket], timeout: float,
                  spin: float = 0.0) -> list[socket.socket]:
    """The sockets with data within ``timeout`` s: polled for up to ``spin`` s first, then a
    blocking select() for the rest. [] on timeout or a signal."""
    try:
        if spin > 0.0:
            ready = poll(lambda: select.select(socks, (), (), 0.0)[0], min(spin, timeout))
            if ready:
                return ready
            timeout -= spin
            if timeout <= 0.0:
                return []
        return select.select(socks, (), (), timeout)[0]
    except InterruptedError:
        return []


def poll_wait(ready: Callable[[], bool], timeout: float, spin: float = 0.0) -> bool:
    """``ready()`` until true, at most ``timeout`` s: polled, yielding, for up to ``spin`` s,
    then at pauses growing from ``FIRST_PAUSE`` to ``MAX_PAUSE``."""
    if spin > 0.0 and poll(ready, min(spin, timeout)):
        return True
    clock = time.perf_counter
    end = clock() + timeout - (spin if spin > 0.0 else 0.0)
    pause = FIRST_PAUSE
    while not ready():
        left = end - clock()
        if left <= 0.0:
            return False
        time.sleep(min(pause, left))
        pause = min(2.0 * pause, MAX_PAUSE)
    return True

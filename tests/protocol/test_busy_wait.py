"""comms.busy_wait: the one rule for a process's busy-wait budget, and the yielding polls."""

from __future__ import annotations

import socket
import threading
import time

import pytest

from comms import busy_wait


@pytest.mark.parametrize(("env", "flag", "realtime", "expected"), [
    (None, None, False, 1e-3),       # the default
    ("250", None, False, 250e-6),    # $SITL_SPIN_US, microseconds
    ("0", None, False, 0.0),         # off (what parallel runs get: busy_wait.OFF)
    ("-3", None, False, 0.0),
    ("junk", None, False, 1e-3),     # unreadable: the default
    ("250", 2e-3, False, 2e-3),      # a process's flag wins
    ("250", 2e-3, True, 0.0),        # never in real time
    (None, None, True, 0.0),
])
def test_budget(monkeypatch, env, flag, realtime, expected):
    if env is None:
        monkeypatch.delenv(busy_wait.SPIN_ENV, raising=False)
    else:
        monkeypatch.setenv(busy_wait.SPIN_ENV, env)
    assert busy_wait.budget(1e-3, flag, realtime) == pytest.approx(expected)
    assert busy_wait.OFF == {busy_wait.SPIN_ENV: "0"}


def test_poll_wait_sees_a_set_from_another_thread_within_the_budget_and_times_out_without():
    event = threading.Event()
    threading.Timer(0.002, event.set).start()
    t0 = time.perf_counter()
    assert busy_wait.poll_wait(event.is_set, 5.0, spin=1.0)
    assert time.perf_counter() - t0 < 1.0
    event.clear()
    threading.Timer(0.05, event.set).start()  # past the budget: seen at one of the pauses
    t0 = time.perf_counter()
    assert busy_wait.poll_wait(event.is_set, 5.0, spin=0.01)
    assert 0.045 < time.perf_counter() - t0 < 1.0
    event.clear()
    t0 = time.perf_counter()
    assert not busy_wait.poll_wait(event.is_set, 0.05, spin=0.02)  # 20 ms polled, 30 ms paused
    assert 0.045 < time.perf_counter() - t0 < 1.0
    t0 = time.perf_counter()
    assert not busy_wait.poll_wait(event.is_set, 0.05)  # no budget: paused from the start
    assert 0.045 < time.perf_counter() - t0 < 1.0


def test_wait_readable_polls_then_blocks():
    a, b = socket.socketpair(socket.AF_UNIX, socket.SOCK_DGRAM)
    try:
        t0 = time.perf_counter()
        assert busy_wait.wait_readable([a], 0.05, spin=0.02) == []
        assert 0.045 < time.perf_counter() - t0 < 1.0
        b.send(b"x")
        assert busy_wait.wait_readable([a], 1.0, spin=0.5) == [a]
        assert busy_wait.wait_readable([a], 1.0) == [a]
    finally:
        a.close()
        b.close()

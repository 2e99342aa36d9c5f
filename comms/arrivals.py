"""Which neighbour broadcasts a receiver must hold before a control step (pure: no clock).

Deterministic delivery in lockstep. A sample broadcast at simulated time t_s over a
link of latency L is used at the first control step at or after t_s + L, and never before the
step after t_s: with L = 0 it is used at the next step, the least delay a sampled system can
have (the sample of step t_s leaves after that step's command). Every vehicle of a lockstep run
steps through the same instants, so this rule gives the same hand-over step on every machine and
at every speed, as long as the receiver holds every packet that can be due when it takes a step.

The transport (Zenoh) is quick but not instant: the state of t_s + dt may reach a receiver
before the sample of t_s does. So the receiver works out from the TDMA schedule when each
neighbour broadcasts and, before it takes step t, makes sure it holds each neighbour's
broadcasts up to t - lag, lag = max(L_min, dt), L_min being the least latency the link can have
(the fixed latency, or the airtime with ``latency: range``): no packet sent later can be due at
t. Packets are ordered per sender (Zenoh keeps a publisher's order), so holding the newest one
that is owed means holding all of them. The waiting itself (wall-clock, bounded) is the I/O
shell's (autopilot.formation).

Schedule: vehicle k of n (by sorted id) broadcasts once per ``period`` at the first control step
at or after m period + k period / n (comms.link_model.BroadcastSchedule). Having heard a sample
of time a from a neighbour, its next broadcast is at the first step at or after its first slot
time after a. Before the receiver has heard anything, it owes only broadcasts made at or after
its own first step (a receiver that starts or restarts late does not wait for the past).
"""

from __future__ import annotations

import math
from collections.abc import Iterable

SLACK = 5e-4
"""s: sample times travel in whole milliseconds; step times come from integer microseconds."""
_EPS = 1e-9


class ExpectedBroadcasts:
    """When each vehicle of a fleet broadcasts, on a control-step grid of ``step`` s."""

    def __init__(self, period: float, fleet_ids: Iterable[int], step: float) -> None:
        if not period > 0.0:
            raise ValueError(f"period must be > 0, got {period}")
        if not step >= 0.0:
            raise ValueError(f"step must be >= 0, got {step}")
        ids = sorted(set(fleet_ids))
        self.period = period
        self.step = step
        self._offset = {i: k * period / len(ids) for k, i in enumerate(ids)}

    def _on_grid(self, t: float) -> float:
        """The first control step at or after t."""
        if self.step <= 0.0:
            return t
        return math.ceil((t - _EPS) / self.step) * self.step

    def next_after(self, sender: int, heard: float) -> float:
        """Time of ``sender``'s first broadcast after the one sent at ``heard``."""
        off = self._offset[sender]
        m = math.floor((heard + SLACK - off) / self.period) + 1
        return self._on_grid(m * self.period + off)

    def first_from(self, sender: int, start: float) -> float:
        """Time of ``sender``'s first broadcast at or after ``start`` (a control step)."""
        off = self._offset[sender]
        m = max(0, math.floor((start - off) / self.period))
        t = self._on_grid(m * self.period + off)
        while t < start - SLACK:
            m += 1
            t = self._on_grid(m * self.period + off)
        return t


def owed_through(t: float, lag: float) -> float:
    """Broadcasts sent at or before this time may be due at step t (lag = max(L_min, dt))."""
    return t - lag + SLACK

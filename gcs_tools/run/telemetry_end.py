"""The end of a run seen from the telemetry alone (attach mode, ``--no-spawn``: there is no
plant process to wait for): the simulated time reached the scenario's duration and stopped
advancing, the plant's exit. A simulated time that stands still before that fails the run."""

from __future__ import annotations

import math
import time

from gcs_tools.run.options import RunFailed
from gcs_tools.run.progress import LiveState

END_SLACK = 0.5  # sim s: telemetry this close to the duration means the plant is at its end
END_QUIET = 1.0  # wall s without a newer sample after that: the plant has exited
STALL_TIMEOUT = 30.0  # wall s the simulated time may stand still mid-run before giving up


class TelemetryEnd:
    """Whether the vehicles' telemetry (``state``) shows a run of ``duration`` sim s ended."""

    def __init__(self, state: LiveState, duration: float) -> None:
        self.state = state
        self.duration = duration

    def reached(self, started: float) -> bool:
        """The simulated time reached the duration and stopped (wall clock since ``started``,
        the record phase's start); RunFailed if it stands still for STALL_TIMEOUT before."""
        now = time.monotonic()
        t = self.state.sim_time()
        last = self.state.last_advance()
        quiet = now - (last if not math.isnan(last) and last > started else started)
        if not math.isnan(t) and t >= self.duration - END_SLACK:
            return quiet >= END_QUIET
        if quiet > STALL_TIMEOUT:
            at = "never advanced" if math.isnan(t) or t <= 0 else f"stuck at t={t:.2f} s"
            raise RunFailed(
                f"the simulated time {at} for {STALL_TIMEOUT:g} s: the plant stopped or a "
                "vehicle hangs (in lockstep the plant waits for every vehicle)"
            )
        return False

"""The runner's parts on their own, without processes: the attach mode's end from the telemetry
(gcs_tools.run.telemetry_end), the loss policy (gcs_tools.run.loss: silence, rejoining) and
what the record phase tells the operator (gcs_tools.run.notices)."""

from __future__ import annotations

import math
import time
from types import SimpleNamespace

import pytest
from pymavlink.dialects.v20 import common as mavlink

from gcs_tools.run.launch import CpuPinning
from gcs_tools.run.loss import LossPolicy
from gcs_tools.run.notices import SILENCE_WARNING, RecordNotices
from gcs_tools.run.options import RunFailed
from gcs_tools.run.telemetry_end import END_QUIET, END_SLACK, STALL_TIMEOUT, TelemetryEnd


class _State:
    """A LiveState's two answers TelemetryEnd reads."""

    def __init__(self, t: float, advanced: float) -> None:
        self.t, self.advanced = t, advanced

    def sim_time(self) -> float:
        return self.t

    def last_advance(self) -> float:
        return self.advanced


def test_the_end_is_the_duration_reached_then_quiet() -> None:
    now = time.monotonic()
    started = now - 100.0
    at_end = 60.0 - END_SLACK / 2
    assert TelemetryEnd(_State(at_end, now - 2 * END_QUIET), 60.0).reached(started)
    assert not TelemetryEnd(_State(at_end, now), 60.0).reached(started)  # still advancing
    assert not TelemetryEnd(_State(60.0 - 2 * END_SLACK, now - 2 * END_QUIET), 60.0).reached(
        started)  # not at the end yet, and not stalled for STALL_TIMEOUT


@pytest.mark.parametrize(("t", "words"), [(math.nan, "never advanced"), (12.5, "stuck at t=12.50")])
def test_a_stalled_simulated_time_fails_the_run(t: float, words: str) -> None:
    now = time.monotonic()
    stalled = now - STALL_TIMEOUT - 1.0
    with pytest.raises(RunFailed, match=words):
        TelemetryEnd(_State(t, stalled if not math.isnan(t) else math.nan), 60.0).reached(stalled)
    assert not TelemetryEnd(_State(t, math.nan), 60.0).reached(now)  # quiet, not for long


def _link(last_rx: float, armed: bool) -> SimpleNamespace:
    mode = mavlink.MAV_MODE_FLAG_SAFETY_ARMED if armed else 0
    return SimpleNamespace(last_rx=last_rx, last_heartbeat=SimpleNamespace(base_mode=mode))


def test_silence_fails_the_run_unless_the_others_continue() -> None:
    said: list[str] = []
    with pytest.raises(RunFailed, match="vehicle 2 silent"):
        LossPolicy("abort", said.append, CpuPinning(said.append)).vehicle_silent(
            2, "vehicle 2 silent")
    with pytest.raises(RunFailed):  # restart has nothing to restart in attach mode
        LossPolicy("restart", said.append, CpuPinning(said.append)).vehicle_silent(2, "x")
    loss = LossPolicy("continue", said.append, CpuPinning(said.append))
    loss.vehicle_silent(2, "vehicle 2 silent")
    assert (loss.lost, loss.lost_ids) == (["vehicle-2"], {2})
    assert said[-1] == "warning: vehicle 2 silent; vehicle lost, the others continue"


def test_a_lost_vehicle_rejoins_once_it_heartbeats_disarmed() -> None:
    said: list[str] = []
    loss = LossPolicy("continue", said.append, CpuPinning(said.append))
    loss.lose(1, "autopilot-1", "autopilot-1 died")
    lost_at = loss.lost_at[1]
    set_up: list[int] = []

    def ok(link: SimpleNamespace) -> None:
        set_up.append(link.sysid)

    links = {1: _link(lost_at - 1.0, armed=False)}  # nothing since it was lost
    links[1].sysid = 1
    loss.check_rejoined(links, ok)
    links[1].last_rx, links[1].last_heartbeat.base_mode = lost_at + 1.0, (
        mavlink.MAV_MODE_FLAG_SAFETY_ARMED)  # heard again, but armed: not a restart
    loss.check_rejoined(links, ok)
    assert set_up == [] and loss.lost_ids == {1}

    def fails(link: SimpleNamespace) -> None:
        raise RunFailed("upload refused")

    links[1].last_heartbeat.base_mode = 0
    loss.check_rejoined(links, fails)
    assert loss.lost_ids == {1} and loss.lost_at[1] > lost_at  # retried on a later heartbeat
    assert "warning: vehicle 1: setting it up again failed: upload refused" in said
    links[1].last_rx = loss.lost_at[1] + 1.0
    loss.check_rejoined(links, ok)
    assert set_up == [1] and loss.lost_ids == set() and loss.lost == ["autopilot-1"]
    assert said[-1] == "vehicle 1 rejoined: mission, parameters, armed, started"


def test_the_record_notices_relay_each_text_once_and_warn_of_silence() -> None:
    said: list[str] = []
    now = time.monotonic()
    sep = "Sep 1-2 3.000 m<5 m t=12.00"  # the plant's report, relayed by both vehicles
    links = {1: SimpleNamespace(statustexts=[(0.0, 6, "Clock held at t=0: waiting for 2"),
                                            (0.0, 6, sep), (0.0, 6, "an ordinary text")],
                                last_rx=now),
             2: SimpleNamespace(statustexts=[(0.0, 6, sep)], last_rx=now - SILENCE_WARNING - 1),
             3: SimpleNamespace(statustexts=[], last_rx=now - SILENCE_WARNING - 1)}
    status = SimpleNamespace(alert="")
    notices = RecordNotices(links, {3}, said.append)  # 3 is lost: no warning about it
    notices.check(status)
    assert said == ["warning: no telemetry from vehicle 2 for 10 s wall",
                    "vehicle 1: Clock held at t=0: waiting for 2",
                    f"plant (via vehicle 1): {sep}"]
    assert status.alert == "SEPARATION: 1 violation"
    notices.check(status)  # nothing new: nothing said
    links[2].last_rx = time.monotonic()  # it speaks again, then falls silent again: said again
    notices.check(status)
    links[2].last_rx -= SILENCE_WARNING + 1
    links[1].statustexts.append((0.0, 6, "vehicle 2 sample late: run may differ"))
    notices.check(status)
    assert said[3:] == ["warning: no telemetry from vehicle 2 for 10 s wall",
                        "vehicle 1: vehicle 2 sample late: run may differ"]

"""Unit tests of the pure pieces behind the fault cases: the two-clock link watch
(autopilot.failsafe), the blackout windows of the medium (comms.medium), and the vehicle's
supervision (autopilot.link_supervision) and input checks driven in-process (no sockets)."""

from __future__ import annotations

import logging
import math

from pymavlink.dialects.v20 import common as M

from autopilot.failsafe import GCS_MIN_WALL, GCS_TIMEOUT, LinkWatch
from autopilot.formation import Formation
from autopilot.params import ParamStore
from autopilot.vehicle import Vehicle
from comms.config import parse_comms
from comms.hil import SensorSample
from laws.nominal_model import NominalModel
from tests.helpers.medium import FleetOnMedium

ORIGIN = (0.0, 0.0, 0.0)
LOG = logging.getLogger("test")


def test_link_watch_needs_both_clocks_and_reports_the_outage():
    w = LinkWatch(sim_timeout=10.0, wall_timeout=3.0)
    assert not w.check(100.0, 100.0)  # never heard: nothing to lose
    assert w.contact(0.0, 0.0) is None
    assert not w.check(50.0, 1.0)  # 50 s simulated (50x) but 1 s wall: a late heartbeat
    assert not w.check(5.0, 5.0)  # 5 s wall but 5 s simulated (real time)
    assert w.check(10.0, 3.0) and w.lost
    assert not w.check(20.0, 6.0)  # reported once
    assert w.contact(24.0, 8.0) == (24.0, 8.0) and not w.lost
    plant = LinkWatch(0.0, 3.0)  # the plant: wall clock only (simulated time stops with it)
    plant.contact(7.0, 0.0)
    assert not plant.check(7.0, 2.9) and plant.check(7.0, 3.0)


def test_blackout_drops_what_is_sent_inside_the_windows():
    cfg = parse_comms({"period": 1.0, "blackout": [[5.0, 8.0]]})
    fleet = FleetOnMedium(cfg, [1, 2], 0.01)
    got = fleet.run(1200, {1: ORIGIN, 2: ORIGIN}, xi=lambda j, t: t)[1]
    # Vehicle 2 owns the second TDMA slot: it broadcasts at 0.5, 1.5, ... s.
    assert [round(s.t, 1) for s in got] == [0.5, 1.5, 2.5, 3.5, 4.5, 8.5, 9.5, 10.5, 11.5]
    rx = fleet.modems[1]
    assert rx.blacked_out == 3 and rx.stats(12.0).links[2]["blackout"] == 3


def _vehicle() -> Vehicle:
    formation = Formation(1, parse_comms(None), [1], None, 0.01, LOG, fleet_known=True)
    return Vehicle(1, ParamStore(), NominalModel(), formation, LOG)


class _Gcs:
    """The part of autopilot.gcs_link.GcsLink that supervision uses: its last contact (wall s)
    and its STATUSTEXTs, recorded."""

    def __init__(self) -> None:
        self.last_contact: float | None = None
        self.texts: list[str] = []

    def statustext(self, severity: int, text: str) -> None:
        self.texts.append(text)


def _sample(t: float, **kw) -> SensorSample:
    state = dict(pos=(0.0, 0.0, 40.0), quat=(1.0, 0.0, 0.0, 0.0), vel_body=(1.5, 0.0, 0.0),
                 rates=(0.0, 0.0, 0.0), specific_force=(0.0, 0.0, -9.81))
    state.update(kw)
    return SensorSample(int(round(t * 1e6)), **state)


def test_commands_with_absurd_parameters_act_on_nothing():
    v = _vehicle()
    v.on_sensors(_sample(0.0))
    for cmd, prm in [
        (M.MAV_CMD_COMPONENT_ARM_DISARM, (math.nan,)),
        (M.MAV_CMD_COMPONENT_ARM_DISARM, (2.0,)),
        (M.MAV_CMD_MISSION_START, (math.inf, 0.0)),
        (M.MAV_CMD_DO_SET_MODE, (1.0, math.nan)),
        (M.MAV_CMD_SET_MESSAGE_INTERVAL, (30.0, math.nan)),
        (M.MAV_CMD_SET_MESSAGE_INTERVAL, (math.inf, 1e5)),
        (M.MAV_CMD_REQUEST_MESSAGE, (math.nan,)),
        (M.MAV_CMD_REQUEST_MESSAGE, (1e30,)),
    ]:
        result, reason = v.command(cmd, prm)
        assert result in (M.MAV_RESULT_DENIED, M.MAV_RESULT_UNSUPPORTED), (cmd, prm)
        assert reason, (cmd, prm)
    assert not v.armed and not v.auto
    assert v.telemetry.streams.interval[M.MAVLINK_MSG_ID_ATTITUDE] == 0.1  # unchanged


def test_plant_loss_disarms_and_drops_navigation():
    v = _vehicle()
    v.gcs = _Gcs()
    texts = v.gcs.texts
    v.on_sensors(_sample(0.0))
    v.armed = True
    v.supervise(100.0, 100.0)
    v.supervise(102.9, 100.0)
    assert v.armed and not texts
    v.supervise(103.0, 100.0)
    assert not v.armed and v.nav is None
    assert texts == ["Plant lost: no sensor data 3.0 s wall: disarmed"]
    v.on_sensors(_sample(0.0))
    v.supervise(110.0, 110.0)
    assert texts[-1] == "Sensor data back after 10.0 s wall"


def test_gcs_loss_needs_both_the_simulated_and_the_wall_timeout():
    """The vehicle's GCS watch trips once GCS_TIMEOUT simulated s AND GCS_MIN_WALL wall s have
    passed since the last GCS message, not a moment before either."""

    v = _vehicle()
    v.gcs = _Gcs()
    texts = v.gcs.texts
    v.on_sensors(_sample(0.0))
    v.gcs.last_contact = 500.0  # a GCS message at wall 500 s, simulated t = 0

    def at(t_sim: float, wall: float) -> list[str]:
        v.t = t_sim
        v.supervise(wall, wall)
        return [t for t in texts if t.startswith("GCS link lost")]

    assert not at(0.0, 500.0)  # the contact is seen at t = 0
    assert not at(GCS_TIMEOUT - 0.01, 500.0 + 10 * GCS_MIN_WALL)  # wall long, sim short
    assert not at(10 * GCS_TIMEOUT, 500.0 + GCS_MIN_WALL - 0.01)  # sim long, wall short
    assert at(GCS_TIMEOUT, 500.0 + GCS_MIN_WALL) == [
        f"GCS link lost ({GCS_TIMEOUT:.1f} s sim): vehicle idle"]
    v.gcs.last_contact = 520.0
    at(GCS_TIMEOUT + 1.0, 520.0)
    assert texts[-1].startswith("GCS link regained after")

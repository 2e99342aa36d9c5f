"""What a vehicle sends its ground stations and when: a part of
:class:`autopilot.vehicle.Vehicle`.

The message builders and the default rates are autopilot.telemetry; this part picks their inputs
from the vehicle's state and sends them: the streams due at the simulated time (batched into few
datagrams), the position snapshot while the clock is held, the 1 Hz HEARTBEAT and SYS_STATUS, the
origin (GPS_GLOBAL_ORIGIN, HOME_POSITION) to every new ground station, MISSION_CURRENT, the
identification (AUTOPILOT_VERSION, EXTENDED_SYS_STATE), and the answers to
``MAV_CMD_SET_MESSAGE_INTERVAL`` and ``MAV_CMD_REQUEST_MESSAGE``.
"""

from __future__ import annotations

import math
import time
from typing import Protocol

from pymavlink.dialects.v20 import common as mavlink2

from autopilot import identity
from autopilot import telemetry as tm
from autopilot.client_requests import command_param as _param
from autopilot.control_step import ControlStep
from autopilot.formation import Formation
from autopilot.gcs_link import GcsLink, Outgoing
from autopilot.mission import Mission
from autopilot.navigation import NavState
from autopilot.telemetry import LINK_STATS, StreamScheduler
from comms.flight_modes import FlightMode
from geometry.geodesy import Origin

M = mavlink2
Result = tuple[int, str | None]
WALL_RATE_MESSAGES = (M.MAVLINK_MSG_ID_HEARTBEAT, M.MAVLINK_MSG_ID_SYS_STATUS,
                      M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE)
"""Sent once a wall second whatever the clock does (they tell a GCS the link is alive)."""


def message_name(msg_id: int) -> str:
    cls = M.mavlink_map.get(msg_id)
    return f"{cls.msgname} ({msg_id})" if cls is not None else f"message {msg_id}"


class VehicleState(Protocol):
    """What the telemetry reads of its vehicle (autopilot.vehicle.Vehicle)."""

    sysid: int
    gcs: GcsLink | None
    nav: NavState | None
    t: float
    origin: Origin | None
    armed: bool
    auto: bool
    mission: Mission
    control: ControlStep
    formation: Formation

    @property
    def mode_flags(self) -> int: ...


class TelemetrySender:
    """The messages above for ``vehicle``; ``streams`` their rates (SET_MESSAGE_INTERVAL)."""

    def __init__(self, vehicle: VehicleState) -> None:
        self.vehicle = vehicle
        self.streams = StreamScheduler()

    def stream_command(self, cmd: int, prm: tuple[float, ...]) -> Result | None:
        """The result of SET_MESSAGE_INTERVAL / REQUEST_MESSAGE, None for other commands."""
        if cmd == M.MAV_CMD_SET_MESSAGE_INTERVAL:
            msg_id = _whole(_param(prm, 0), LINK_STATS, 2**24 - 1)
            interval = _param(prm, 1)
            if msg_id is None or not math.isfinite(interval):
                return M.MAV_RESULT_DENIED, (f"message interval refused: id {_param(prm, 0)}, "
                                             f"interval {interval}")
            if self.streams.set_interval_us(msg_id, interval):
                return M.MAV_RESULT_ACCEPTED, None
            return interval_refusal(msg_id, interval)
        if cmd == M.MAV_CMD_REQUEST_MESSAGE:
            msg_id = _whole(_param(prm, 0), 0, 2**24 - 1)
            if msg_id is None:
                return M.MAV_RESULT_DENIED, f"request refused: message id {_param(prm, 0)}"
            return self.request_message(msg_id)
        return None

    def heartbeat(self) -> mavlink2.MAVLink_heartbeat_message:
        v = self.vehicle
        assert v.gcs is not None
        mode = FlightMode.MISSION if v.auto else FlightMode.MANUAL
        return tm.heartbeat(v.gcs.mav, v.mode_flags, mode.custom_mode, v.armed)

    def sys_status(self) -> mavlink2.MAVLink_sys_status_message:
        v = self.vehicle
        assert v.gcs is not None
        return tm.sys_status(v.gcs.mav, v.nav is not None, v.gcs.bad_packets)

    def extended_sys_state(self) -> mavlink2.MAVLink_message:
        v = self.vehicle
        assert v.gcs is not None
        return identity.extended_sys_state(v.gcs.mav, v.armed)

    def send_identity(self, msg_id: int) -> Result:
        """AUTOPILOT_VERSION or EXTENDED_SYS_STATE, on request."""
        v = self.vehicle
        if v.gcs is None:
            return M.MAV_RESULT_TEMPORARILY_REJECTED, None
        if msg_id == M.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            msg = identity.autopilot_version(v.gcs.mav, v.sysid)
        else:
            msg = self.extended_sys_state()
        v.gcs.broadcast(msg)
        return M.MAV_RESULT_ACCEPTED, None

    def mission_current(self) -> mavlink2.MAVLink_message:
        v = self.vehicle
        assert v.gcs is not None
        mission, tracker = v.mission, v.control.tracker
        seg = tracker.k if tracker is not None and v.auto else mission.start_segment
        return tm.mission_current(v.gcs.mav, mission.current_seq(seg), len(mission.items),
                                  v.auto)

    def greeting(self) -> list[mavlink2.MAVLink_message]:
        """GcsLink: a new ground station gets a HEARTBEAT at once (it need not wait for the
        1 Hz one to know the vehicle is there), and GPS_GLOBAL_ORIGIN and HOME_POSITION once
        the origin is known."""
        v = self.vehicle
        if v.gcs is None:
            return []
        return [self.heartbeat(), *(self._origin_messages() if v.origin is not None else ())]

    def send_origin(self) -> None:
        gcs = self.vehicle.gcs
        if gcs is None or self.vehicle.origin is None:
            return
        for msg in self._origin_messages():
            gcs.broadcast(msg)

    def _origin_messages(self) -> list[mavlink2.MAVLink_message]:
        v = self.vehicle
        assert v.gcs is not None and v.origin is not None
        return tm.origin_messages(v.gcs.mav, v.origin)

    def request_message(self, msg_id: int) -> Result:
        v = self.vehicle
        if v.gcs is None:
            return M.MAV_RESULT_TEMPORARILY_REJECTED, None
        if msg_id in (M.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN, M.MAVLINK_MSG_ID_HOME_POSITION):
            if v.origin is None:
                return M.MAV_RESULT_TEMPORARILY_REJECTED, "origin not known yet"
            msgs = [m for m in self._origin_messages() if m.get_msgId() == msg_id]
        elif msg_id == M.MAVLINK_MSG_ID_HEARTBEAT:
            msgs = [self.heartbeat()]
        elif msg_id == M.MAVLINK_MSG_ID_SYS_STATUS:
            msgs = [self.sys_status()]
        elif msg_id == M.MAVLINK_MSG_ID_MISSION_CURRENT:
            msgs = [self.mission_current()]
        else:
            msgs = self._stream(msg_id)
            if not msgs:
                return M.MAV_RESULT_UNSUPPORTED, f"cannot send message {msg_id}"
        for m in msgs:
            v.gcs.broadcast(m)
        return M.MAV_RESULT_ACCEPTED, None

    def send_due(self) -> None:
        """Send the streams due at the current simulated time, batched into few datagrams
        (GcsLink.send_telemetry): one datagram a message woke the GCS ~10 times as often."""
        gcs = self.vehicle.gcs
        if gcs is None or not gcs.peers:
            return
        msgs = [m for sid in self.streams.due(self.vehicle.t) for m in self._stream(sid)]
        if msgs:
            gcs.send_telemetry(msgs, time.monotonic())

    def send_position_snapshot(self) -> None:
        """The position streams once (used at 1 Hz wall while the clock is held at 0)."""
        gcs = self.vehicle.gcs
        if gcs is None or not gcs.peers:
            return
        for sid in (M.MAVLINK_MSG_ID_ATTITUDE, M.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
                    M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT):
            for m in self._stream(sid):
                gcs.broadcast(m)

    def _stream(self, sid: int) -> list[Outgoing]:
        v = self.vehicle
        nav, gcs = v.nav, v.gcs
        if nav is None or gcs is None:
            return []
        msgs = tm.position_stream(sid, v.t, nav, v.origin)
        if msgs is not None:
            return msgs
        if sid == M.MAVLINK_MSG_ID_MISSION_CURRENT:
            return [self.mission_current()]
        control = v.control
        ps, out = control.pstate, control.last_out
        if ps is None or out is None:
            return []
        return tm.control_stream(sid, v.t, nav, ps, out, v.mission.path, control.u_c,
                                 v.formation.error, v.formation.link_summary,
                                 control.current_compensation.telemetry())


def interval_refusal(msg_id: int, interval_us: float) -> Result:
    """SET_MESSAGE_INTERVAL for a message that has no settable stream."""
    name = message_name(msg_id)
    if msg_id in WALL_RATE_MESSAGES:
        if interval_us in (0.0, 1e6):
            return M.MAV_RESULT_ACCEPTED, None  # what it is already
        return M.MAV_RESULT_DENIED, f"{name}: fixed at 1 Hz of wall time"
    if msg_id in M.mavlink_map:
        return M.MAV_RESULT_UNSUPPORTED, (f"{name}: no stream (sent on request or on events; "
                                          "MAV_CMD_REQUEST_MESSAGE)")
    return M.MAV_RESULT_UNSUPPORTED, f"{name}: not a MAVLink message this vehicle sends"


def _whole(x: float, lo: int, hi: int) -> int | None:
    """x as an int if it is a whole number in [lo, hi], else None (NaN, inf, 2.5...)."""
    if not (math.isfinite(x) and x == int(x) and lo <= x <= hi):
        return None
    return int(x)

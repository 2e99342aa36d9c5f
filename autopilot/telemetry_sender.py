"""What a vehicle sends its ground stations and when, as a mixin of
:class:`autopilot.vehicle.Vehicle`.

The message builders and the default rates are autopilot.telemetry; this mixin picks their inputs
from the vehicle's state and sends them: the streams due at the simulated time (batched into few
datagrams), the position snapshot while the clock is held, the 1 Hz HEARTBEAT and SYS_STATUS, the
origin (GPS_GLOBAL_ORIGIN, HOME_POSITION) to every new ground station, MISSION_CURRENT, and the
answers to ``MAV_CMD_SET_MESSAGE_INTERVAL`` and ``MAV_CMD_REQUEST_MESSAGE``.
"""

from __future__ import annotations

import math
import time

from pymavlink.dialects.v20 import common as mavlink2

from autopilot import telemetry as tm
from autopilot.client_requests import command_param as _param
from autopilot.gcs_link import Outgoing
from autopilot.telemetry import LINK_STATS
from comms.flight_modes import FlightMode

M = mavlink2
Result = tuple[int, str | None]


class TelemetrySender:
    """Vehicle mixin: the messages above. It reads the vehicle's state (``gcs``, ``nav``, ``t``,
    ``origin``, ``streams``, ``mode_flags``, ``armed``, ``auto``, ``mission``, ``control``,
    ``formation``) and uses ``interval_refusal`` (autopilot.client_requests)."""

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
            return self.interval_refusal(msg_id, interval)
        if cmd == M.MAV_CMD_REQUEST_MESSAGE:
            msg_id = _whole(_param(prm, 0), 0, 2**24 - 1)
            if msg_id is None:
                return M.MAV_RESULT_DENIED, f"request refused: message id {_param(prm, 0)}"
            return self.request_message(msg_id)
        return None

    def heartbeat(self) -> mavlink2.MAVLink_heartbeat_message:
        assert self.gcs is not None
        mode = FlightMode.MISSION if self.auto else FlightMode.MANUAL
        return tm.heartbeat(self.gcs.mav, self.mode_flags, mode.custom_mode, self.armed)

    def sys_status(self) -> mavlink2.MAVLink_sys_status_message:
        assert self.gcs is not None
        return tm.sys_status(self.gcs.mav, self.nav is not None, self.gcs.bad_packets)

    def mission_current(self) -> mavlink2.MAVLink_message:
        assert self.gcs is not None
        mission, tracker = self.mission, self.control.tracker
        seg = tracker.k if tracker is not None and self.auto else mission.start_segment
        return tm.mission_current(self.gcs.mav, mission.current_seq(seg), len(mission.items),
                                  self.auto)

    def greeting(self) -> list[mavlink2.MAVLink_message]:
        """GcsLink: a new ground station gets a HEARTBEAT at once (it need not wait for the
        1 Hz one to know the vehicle is there), and GPS_GLOBAL_ORIGIN and HOME_POSITION once
        the origin is known."""
        if self.gcs is None:
            return []
        return [self.heartbeat(), *(self._origin_messages() if self.origin is not None else ())]

    def send_origin(self) -> None:
        if self.gcs is None or self.origin is None:
            return
        for msg in self._origin_messages():
            self.gcs.broadcast(msg)

    def _origin_messages(self) -> list[mavlink2.MAVLink_message]:
        assert self.gcs is not None and self.origin is not None
        return tm.origin_messages(self.gcs.mav, self.origin)

    def request_message(self, msg_id: int) -> Result:
        if self.gcs is None:
            return M.MAV_RESULT_TEMPORARILY_REJECTED, None
        if msg_id in (M.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN, M.MAVLINK_MSG_ID_HOME_POSITION):
            if self.origin is None:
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
            self.gcs.broadcast(m)
        return M.MAV_RESULT_ACCEPTED, None

    def send_due_telemetry(self) -> None:
        """Send the streams due at the current simulated time, batched into few datagrams
        (GcsLink.send_telemetry): one datagram a message woke the GCS ~10 times as often."""
        if self.gcs is None or not self.gcs.peers:
            return
        msgs = [m for sid in self.streams.due(self.t) for m in self._stream(sid)]
        if msgs:
            self.gcs.send_telemetry(msgs, time.monotonic())

    def send_position_snapshot(self) -> None:
        """The position streams once (used at 1 Hz wall while the clock is held at 0)."""
        if self.gcs is None or not self.gcs.peers:
            return
        for sid in (M.MAVLINK_MSG_ID_ATTITUDE, M.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
                    M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT):
            for m in self._stream(sid):
                self.gcs.broadcast(m)

    def _stream(self, sid: int) -> list[Outgoing]:
        nav, gcs = self.nav, self.gcs
        if nav is None or gcs is None:
            return []
        msgs = tm.position_stream(sid, self.t, nav, self.origin)
        if msgs is not None:
            return msgs
        if sid == M.MAVLINK_MSG_ID_MISSION_CURRENT:
            return [self.mission_current()]
        control = self.control
        ps, out = control.pstate, control.last_out
        if ps is None or out is None:
            return []
        return tm.control_stream(sid, self.t, nav, ps, out, self.mission.path, control.u_c,
                                 self.formation.error, self.formation.link_summary,
                                 control.current_compensation.telemetry())


def _whole(x: float, lo: int, hi: int) -> int | None:
    """x as an int if it is a whole number in [lo, hi], else None (NaN, inf, 2.5...)."""
    if not (math.isfinite(x) and x == int(x) and lo <= x <= hi):
        return None
    return int(x)

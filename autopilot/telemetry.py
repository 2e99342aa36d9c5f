"""Telemetry streams and their rates, in simulated time.

Default rates (Hz of simulated time; ``MAV_CMD_SET_MESSAGE_INTERVAL`` changes them):

==========================  =====  =================================================
message                     rate   content
==========================  =====  =================================================
ATTITUDE                    10     roll, pitch, yaw (NED) and body rates
LOCAL_POSITION_NED          10     position and NED velocity
GLOBAL_POSITION_INT         5      position on the scenario's origin (for map views)
NAV_CONTROLLER_OUTPUT       10     xtrack_error = |(e_y, e_z)|, alt_error = e_z,
                                   nav_pitch/nav_bearing = LOS pitch/heading (deg),
                                   aspd_error = u - u_c, wp_dist = m to segment end
NAMED_VALUE_FLOAT           10     formation state: ``u_c``, ``x_along``, ``xi``
                                   (= x - D_x), ``e_y``, ``e_z``, ``form_err``
MISSION_CURRENT             1      current waypoint (also sent on every change)
NAMED_VALUE_FLOAT (link)    1      ``lnk_sent``, ``lnk_rx``, ``lnk_lost``, ``lnk_late``,
                                   ``lnk_age`` (oldest newest-sample age), ``lnk_nbrs``
==========================  =====  =================================================

``HEARTBEAT`` and ``SYS_STATUS`` go out at 1 Hz of wall time: they tell a GCS the link is
alive, which is a wall-clock matter (while the clock is held at 0 before the mission, the
position streams also go out at 1 Hz of wall time so a map shows the vehicles).
"""

from __future__ import annotations

from pymavlink.dialects.v20 import common as mavlink2

from comms.mavframe import Encoder

M = mavlink2

# The streams' serializers (comms.mavframe.Encoder: pymavlink's _encode argument order).
ATTITUDE = Encoder(M.MAVLink_attitude_message)
LOCAL_POSITION_NED = Encoder(M.MAVLink_local_position_ned_message)
GLOBAL_POSITION_INT = Encoder(M.MAVLink_global_position_int_message)
NAV_CONTROLLER_OUTPUT = Encoder(M.MAVLink_nav_controller_output_message)
NAMED_VALUE_FLOAT = Encoder(M.MAVLink_named_value_float_message)

# Stream ids: MAVLink message ids, plus a pseudo id for the link-statistics batch.
LINK_STATS = -1
DEFAULT_RATES_HZ: dict[int, float] = {
    M.MAVLINK_MSG_ID_ATTITUDE: 10.0,
    M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 10.0,
    M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 5.0,
    M.MAVLINK_MSG_ID_NAV_CONTROLLER_OUTPUT: 10.0,
    M.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT: 10.0,
    M.MAVLINK_MSG_ID_MISSION_CURRENT: 1.0,
    LINK_STATS: 1.0,
}


class StreamScheduler:
    """Which streams are due at a simulated time; intervals settable per message id."""

    def __init__(self) -> None:
        self.interval: dict[int, float] = {k: 1.0 / v for k, v in DEFAULT_RATES_HZ.items()}
        self._next: dict[int, float] = dict.fromkeys(self.interval, 0.0)
        self.next_due = 0.0

    def set_interval_us(self, msg_id: int, interval_us: float) -> bool:
        """MAV_CMD_SET_MESSAGE_INTERVAL semantics: -1 off, 0 default, else microseconds."""
        if msg_id not in DEFAULT_RATES_HZ:
            return False
        if interval_us < 0:
            self.interval.pop(msg_id, None)
            self._next.pop(msg_id, None)
        else:
            iv = 1.0 / DEFAULT_RATES_HZ[msg_id] if interval_us == 0 else interval_us * 1e-6
            self.interval[msg_id] = iv
            self._next[msg_id] = 0.0
        self.next_due = min(self._next.values(), default=float("inf"))
        return True

    def due(self, t: float) -> list[int]:
        # t comes from integer microseconds (k * 10000e-6 may land 1e-17 below the grid).
        if t < self.next_due - 1e-9:
            return []
        out = []
        for k, nxt in self._next.items():
            if t >= nxt - 1e-9:
                out.append(k)
                iv = self.interval[k]
                # Stay on the grid k*iv so the samples land on round simulated times.
                self._next[k] = (int((t + 1e-9) / iv) + 1) * iv
        self.next_due = min(self._next.values(), default=float("inf"))
        return out

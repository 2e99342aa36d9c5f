"""Mission items as this project flies them: one waypoint of a MAVLink mission.

Shared by the autopilot's mission store (autopilot.mission_store), the GCS client
(gcs_tools) and the QGC WPL waypoint files (scenario.waypoints), so all three decode,
encode, scale and check an item the same way.

Supported items: ``MAV_CMD_NAV_WAYPOINT`` in ``MAV_FRAME_LOCAL_NED`` (north, east, down in
metres) or a global frame (``MAV_FRAME_GLOBAL``, ``MAV_FRAME_GLOBAL_RELATIVE_ALT``, their
``_INT`` forms: latitude, longitude in degrees, altitude in metres, negative below the
surface, as ArduSub does). In ``MISSION_ITEM_INT`` x/y are metres * 1e4 in local frames and
degrees * 1e7 in global ones, as MAVLink's common.xml says (MAVProxy sends frame 3 inside
``MISSION_ITEM_INT`` too).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

from pymavlink.dialects.v20 import common as mavlink2

if TYPE_CHECKING:
    from geometry.geodesy import Origin

M = mavlink2

LOCAL_FRAMES = frozenset({M.MAV_FRAME_LOCAL_NED})
"""The local frame the vehicles fly (x north, y east, z down, m)."""
GLOBAL_FRAMES = frozenset({
    M.MAV_FRAME_GLOBAL,
    M.MAV_FRAME_GLOBAL_RELATIVE_ALT,
    M.MAV_FRAME_GLOBAL_TERRAIN_ALT,
    M.MAV_FRAME_GLOBAL_INT,
    M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
    M.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT,
})
"""Every frame whose x/y are latitude/longitude (how MISSION_ITEM_INT scales them)."""
SUPPORTED_FRAMES = LOCAL_FRAMES | {
    M.MAV_FRAME_GLOBAL,
    M.MAV_FRAME_GLOBAL_RELATIVE_ALT,
    M.MAV_FRAME_GLOBAL_INT,
    M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
}
"""The frames a mission may use (terrain-relative altitude means nothing under water)."""

LOCAL_INT_SCALE = 1e4  # MISSION_ITEM_INT x/y in local frames: metres * 1e4
GLOBAL_INT_SCALE = 1e7  # MISSION_ITEM_INT x/y in global frames: degrees * 1e7
MAX_LOCAL = 1e6  # m: |x|, |y| of a local item
MAX_Z = 12000.0  # m: |z| (deeper than any ocean)


@dataclass(frozen=True)
class MissionItem:
    """One mission item (as uploaded, and as a GCS downloads it): x, y in metres (local
    frames) or degrees (global), z in metres; param1-4 as sent (returned on download)."""

    seq: int
    frame: int
    command: int
    x: float
    y: float
    z: float
    params: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)

    @property
    def is_global(self) -> bool:
        return self.frame in GLOBAL_FRAMES

    def to_ned(self, origin: Origin) -> tuple[float, float, float]:
        """The item's local NED point (m); global items on ``origin`` (geometry.geodesy)."""
        if self.is_global:
            return origin.to_ned(self.x, self.y, self.z)
        return (self.x, self.y, self.z)


def waypoint(seq: int, point: Sequence[float],
             frame: int = M.MAV_FRAME_LOCAL_NED) -> MissionItem:
    """A ``MAV_CMD_NAV_WAYPOINT`` item at ``point`` (x, y, z of ``frame``)."""
    x, y, z = (float(c) for c in point)
    return MissionItem(seq, frame, M.MAV_CMD_NAV_WAYPOINT, x, y, z)


def int_scale(frame: int) -> float:
    """The factor MISSION_ITEM_INT multiplies x and y by in ``frame``."""
    return GLOBAL_INT_SCALE if frame in GLOBAL_FRAMES else LOCAL_INT_SCALE


def item_from_message(msg: mavlink2.MAVLink_message) -> MissionItem:
    """Decode MISSION_ITEM or MISSION_ITEM_INT into metres / degrees."""
    x, y = float(msg.x), float(msg.y)
    if msg.get_msgId() == M.MAVLINK_MSG_ID_MISSION_ITEM_INT:
        scale = int_scale(msg.frame)
        x, y = x / scale, y / scale
    return MissionItem(msg.seq, msg.frame, msg.command, x, y, float(msg.z),
                       (msg.param1, msg.param2, msg.param3, msg.param4))


def encode_item(mav: mavlink2.MAVLink, target_system: int, target_component: int,
                item: MissionItem, as_int: bool) -> mavlink2.MAVLink_message:
    """MISSION_ITEM_INT (``as_int``; x/y scaled to integers) or the legacy MISSION_ITEM of
    ``item``; item 0 is marked current, every item autocontinues."""
    current = int(item.seq == 0)
    if as_int:
        scale = int_scale(item.frame)
        return mav.mission_item_int_encode(
            target_system, target_component, item.seq, item.frame, item.command, current, 1,
            *item.params, int(round(item.x * scale)), int(round(item.y * scale)), item.z,
            M.MAV_MISSION_TYPE_MISSION)
    return mav.mission_item_encode(
        target_system, target_component, item.seq, item.frame, item.command, current, 1,
        *item.params, item.x, item.y, item.z, M.MAV_MISSION_TYPE_MISSION)


def check_mission_item(item: MissionItem) -> tuple[int, str] | None:
    """:func:`check_item` for an item of a vehicle's mission, which may also be a
    ``MAV_CMD_DO_CHANGE_SPEED`` (no position, any frame; autopilot.mission_plan reads and
    checks its params). Waypoint files and scenario paths hold waypoints only."""
    if item.command == M.MAV_CMD_DO_CHANGE_SPEED:
        return None
    return check_item(item)


def check_item(item: MissionItem) -> tuple[int, str] | None:
    """(MAV_MISSION_RESULT, reason) if the item cannot be flown, else None."""
    if item.command != M.MAV_CMD_NAV_WAYPOINT:
        return M.MAV_MISSION_UNSUPPORTED, f"item {item.seq}: command {item.command} unsupported"
    if item.frame not in SUPPORTED_FRAMES:
        return M.MAV_MISSION_UNSUPPORTED_FRAME, f"item {item.seq}: frame {item.frame} unsupported"
    is_global = item.is_global
    lim_x, lim_y = (90.0, 180.0) if is_global else (MAX_LOCAL, MAX_LOCAL)
    unit = " deg" if is_global else " m"
    for name, value, lim, result, u in (
        ("x", item.x, lim_x, M.MAV_MISSION_INVALID_PARAM5_X, unit),
        ("y", item.y, lim_y, M.MAV_MISSION_INVALID_PARAM6_Y, unit),
        ("z", item.z, MAX_Z, M.MAV_MISSION_INVALID_PARAM7, " m"),
    ):
        if not math.isfinite(value):
            return result, f"item {item.seq}: {name}={value} invalid: not finite"
        if abs(value) > lim:
            return result, f"item {item.seq}: {name}={value} invalid: beyond +-{lim:g}{u}"
    return None

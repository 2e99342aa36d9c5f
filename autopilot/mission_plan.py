"""A mission as planners write it, read as the formation flies it.

A mission is a list of items (autopilot.mission_store): ``MAV_CMD_NAV_WAYPOINT`` items are the
vertices of the formation reference path; ``MAV_CMD_DO_CHANGE_SPEED`` items between them set the
desired formation speed u_d from there on. This module turns the items into that plan (pure, no
I/O) and maps between item sequence numbers and path segments.

- **Waypoints**: x, y, z make the path. param1-4 (hold time, acceptance radius, pass radius,
  yaw) are kept and returned on download, but not used: the laws follow straight lines and a
  segment becomes active when the vehicle passes the end of the one before (the path frame's
  x_p >= L_k), not when it comes within a radius of a waypoint, so there is nothing to hold at
  or turn towards.
- **DO_CHANGE_SPEED** (param1 speed type 0 or 1, water and ground speed being the same surge
  command here; param2 the speed in m/s, -1 = no change; param3-4 ignored): the speed applies
  from the waypoint before the item on, i.e. to segment k when the item comes after waypoint k
  (before the first waypoint: from the start). It switches when the vehicle's estimate of the
  *formation reference point*, xi = x - D_x, passes the start of segment k (arc length S_k):
  every vehicle of a formation that flies together switches at the same reference position, so
  the switch is simultaneous to within the formation error, whatever the vehicles' offsets.
  Each vehicle checks the speed against its envelope (3.50) on upload and on arming. That every
  vehicle has the *same* speeds is checked by the vehicles among themselves before the start
  (autopilot.plan_check, autopilot.fleet_plans: the preflight plan handshake over Zenoh).
- **Segments shorter than** :data:`MIN_MISSION_SEGMENT` are refused: the usual cause is a
  LOCAL_NED mission sent in metres inside MISSION_ITEM_INT, whose x/y are metres x 1e4.
- **Current item** (``MISSION_SET_CURRENT``, ``MAV_CMD_DO_SET_MISSION_CURRENT``): item ``seq`` is
  the one to fly to, as PX4 says, so waypoint i >= 1 makes segment i - 1 active (waypoint 0 or a
  speed item: the segment of the next waypoint).
"""

from __future__ import annotations

import math
from bisect import bisect_right
from collections.abc import Sequence
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink2

from comms.mission_item import MissionItem

M = mavlink2
MIN_MISSION_SEGMENT = 1.0  # m
SPEED_COMMANDS = (M.MAV_CMD_DO_CHANGE_SPEED,)
NAV_COMMANDS = (M.MAV_CMD_NAV_WAYPOINT,)
SPEED_NO_CHANGE = -1.0
_SPEED_TYPES = (0.0, 1.0)  # airspeed (here: through the water), ground speed


@dataclass(frozen=True)
class MissionPlan:
    """The waypoints (with their item seq) and the speed changes of a mission."""

    waypoints: tuple[MissionItem, ...]
    speeds: tuple[tuple[int, float], ...]  # (segment k it applies from, u_d m/s), k ascending
    n_items: int

    def seq_of_waypoint(self, i: int) -> int:
        """The item seq of waypoint i (clamped to the last)."""
        return self.waypoints[min(max(i, 0), len(self.waypoints) - 1)].seq

    def segment_of_seq(self, seq: int) -> int | None:
        """The segment that MISSION_SET_CURRENT ``seq`` makes active, None if out of range."""
        if not 0 <= seq < self.n_items:
            return None
        for i, wp in enumerate(self.waypoints):
            if wp.seq >= seq:
                return max(i - 1, 0)
        return len(self.waypoints) - 2

    def speed_thresholds(self, s_start: Sequence[float]) -> tuple[list[float], list[float]]:
        """(arc lengths S_k where a speed starts, the speeds), from the segments' S_k."""
        return [s_start[k] if k > 0 else -math.inf for k, _ in self.speeds], \
            [u for _, u in self.speeds]


def speed_at(thresholds: list[float], speeds: list[float], xi: float) -> float | None:
    """The mission's u_d at reference position ``xi`` (None: before any speed item)."""
    i = bisect_right(thresholds, xi)
    return speeds[i - 1] if i > 0 else None


def plan_mission(items: Sequence[MissionItem]) -> MissionPlan:
    """The plan of ``items`` (in seq order); ValueError with the reason if it cannot be flown."""
    waypoints: list[MissionItem] = []
    speeds: list[tuple[int, float]] = []
    for it in items:
        if it.command in NAV_COMMANDS:
            waypoints.append(it)
        elif it.command in SPEED_COMMANDS:
            kind, speed = it.params[0], it.params[1]
            if kind not in _SPEED_TYPES:
                raise ValueError(f"item {it.seq}: DO_CHANGE_SPEED type {kind:g} unsupported "
                                 "(0 = through the water, 1 = ground speed)")
            if speed == SPEED_NO_CHANGE:
                continue
            if not (math.isfinite(speed) and speed > 0.0):
                raise ValueError(f"item {it.seq}: DO_CHANGE_SPEED speed {speed:g} m/s invalid")
            k = max(len(waypoints) - 1, 0)
            if speeds and speeds[-1][0] == k:
                speeds[-1] = (k, speed)  # two changes on one segment: the later one holds
            else:
                speeds.append((k, speed))
        else:
            raise ValueError(f"item {it.seq}: command {it.command} unsupported")
    if len(waypoints) < 2:
        raise ValueError(f"{len(waypoints)} waypoint(s): a path needs at least 2")
    return MissionPlan(tuple(waypoints), tuple(speeds), len(items))


def short_segment(points: Sequence[Sequence[float]], plan: MissionPlan) -> str | None:
    """Why a segment between consecutive NED points is too short, or None."""
    for k in range(len(points) - 1):
        length = math.dist(points[k], points[k + 1])
        if length < MIN_MISSION_SEGMENT:
            a, b = plan.waypoints[k].seq, plan.waypoints[k + 1].seq
            return (f"segment {k} (items {a}-{b}) is {length:.3g} m long, under "
                    f"{MIN_MISSION_SEGMENT:g} m: MISSION_ITEM_INT x/y in MAV_FRAME_LOCAL_NED are "
                    "metres x 1e4 (global frames: degrees x 1e7)")
    return None

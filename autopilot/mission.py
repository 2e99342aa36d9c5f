"""The mission a vehicle holds: whether an upload may replace it, the path it makes, the segment to
fly from, and the mission's speed schedule along it (pure: no I/O, no clock).

A mission's items become a plan (autopilot.mission_plan) and, resolved against the origin of
the local NED frame, the reference path (geometry.path). The plan's ``DO_CHANGE_SPEED`` items
switch u_d when the vehicle's reference position xi passes the start of their segment:
:meth:`Mission.update_speed` says when the speed in force changes, the vehicle configures its
formation with it. :func:`mission_problem` is the upload check (autopilot.mission_store calls it
through the vehicle); the checks that also hold at arming are autopilot.arming's.
"""

from __future__ import annotations

import math

from pymavlink.dialects.v20 import common as mavlink2

from autopilot.arming import mission_speed_problem
from autopilot.fleet_plans import FleetPlans
from autopilot.mission_plan import MissionPlan, plan_mission, short_segment, speed_at
from autopilot.mission_store import Refusal
from autopilot.params import ParamStore
from autopilot.plan_check import speed_schedule
from comms.mission_item import MissionItem
from geometry.geodesy import Origin
from geometry.path import Path, above_surface
from laws.nominal_model import NominalModel

M = mavlink2
_NO_ORIGIN = Origin(0.0, 0.0)  # a local-frame mission does not need one


class Mission:
    """Items, plan and path of one vehicle's mission, its start segment and speed schedule."""

    def __init__(self) -> None:
        self.items: list[MissionItem] = []
        self.plan: MissionPlan | None = None
        self.path: Path | None = None
        self.start_segment = 0  # MISSION_SET_CURRENT before the start (autopilot.client_requests)
        self.speed: float | None = None  # u_d of the mission's DO_CHANGE_SPEED in force, m/s
        self.next_speed_xi = math.inf  # reference position of the next speed change, m
        self._speed_table: tuple[list[float], list[float]] = ([], [])
        self._speed_floor = -math.inf  # a jump ahead: the speeds before it do not apply

    def accept(self, items: list[MissionItem], origin: Origin | None) -> None:
        """A new mission (it passed :func:`mission_problem`): flown from its first segment."""
        self.items = list(items)
        self.start_segment = 0
        self._speed_floor = -math.inf
        self.rebuild(origin)

    def rebuild(self, origin: Origin | None) -> None:
        """Plan and path of the items for this origin (None: a local-frame mission)."""
        if not self.items:
            self.path = self.plan = None
            return
        self.plan = plan_mission(self.items)
        self.path = Path([i.to_ned(origin or _NO_ORIGIN) for i in self.plan.waypoints])

    def schedule(self, form_ud: float) -> tuple[float, ...] | None:
        """The speed schedule the formation compares (autopilot.plan_check), None without one."""
        return speed_schedule(self.plan, form_ud) if self.plan is not None else None

    def restart_speeds(self) -> None:
        """A start or a new mission in flight: the speed thresholds of this path, none in force
        yet (:meth:`update_speed` at -inf then applies the one of the start segment)."""
        self.speed = None
        s_start = [seg.s_start for seg in self.path.segments] if self.path is not None else []
        self._speed_table = (self.plan.speed_thresholds(s_start) if self.plan is not None
                             else ([], []))

    def update_speed(self, xi: float) -> bool:
        """Apply the mission's u_d at reference position ``xi`` (m); True if the speed in force
        changed (called once xi passes :attr:`next_speed_xi`, and at a start or a jump)."""
        thresholds, speeds = self._speed_table
        xi = max(xi, self._speed_floor)
        speed = speed_at(thresholds, speeds, xi)
        i = next((n for n, s in enumerate(thresholds) if s > xi), None)
        self.next_speed_xi = thresholds[i] if i is not None else math.inf
        if speed is not None and speed != self.speed:
            self.speed = speed
            return True
        return False

    def set_current(self, seq_f: float) -> int | str:
        """``MISSION_SET_CURRENT`` to item ``seq_f``: the segment to fly from, or why not."""
        if self.plan is None or self.path is None:
            return "no mission"
        seq = int(seq_f) if math.isfinite(seq_f) and seq_f == int(seq_f) else -1
        k = self.plan.segment_of_seq(seq)
        if k is None:
            return f"item {seq_f:g} not in 0..{self.plan.n_items - 1}"
        self.start_segment = k
        self._speed_floor = self.path.segments[k].s_start if k > 0 else -math.inf
        return k

    def current_seq(self, segment: int) -> int:
        """The item seq of the waypoint that ends ``segment`` (MISSION_CURRENT)."""
        return self.plan.seq_of_waypoint(segment + 1) if self.plan is not None else segment + 1

    def reached_seq(self, waypoint: int) -> int:
        """The item seq of waypoint ``waypoint`` (MISSION_ITEM_REACHED)."""
        return self.plan.seq_of_waypoint(waypoint) if self.plan is not None else waypoint


def mission_problem(items: list[MissionItem], origin: Origin | None, params: ParamStore,
                    model: NominalModel, armed: bool, plans: FleetPlans) -> str | Refusal | None:
    """Why an upload of ``items`` is refused (a Refusal names its MAV_MISSION_RESULT), or None."""
    try:
        plan = plan_mission(items)
    except ValueError as e:
        return str(e)
    if origin is None and any(i.frame != M.MAV_FRAME_LOCAL_NED for i in plan.waypoints):
        return "global-frame mission but no origin known yet"
    points = [i.to_ned(origin or _NO_ORIGIN) for i in plan.waypoints]
    try:
        Path(points)
    except ValueError as e:
        return str(e)
    k = above_surface(points)
    if k is not None:
        return f"waypoint {k} is above the surface (down {points[k][2]:g} m < 0)"
    los = model.los_condition_problem(params["LOS_DELTA"])
    if los is not None:
        return f"LOS_DELTA {los}"
    problem = short_segment(points, plan) or mission_speed_problem(params, plan)
    if problem is None and armed:
        # Armed or running, this mission replaces the one the formation agreed on: it must
        # agree with the other vehicles' as arming checks (autopilot.fleet_plans).
        other = plans.disagreement_with(speed_schedule(plan, params["FORM_UD"]))
        if other is not None:
            return Refusal(M.MAV_MISSION_DENIED,
                           f"armed in a formation that flies another plan: {other} "
                           "(upload the same mission to every vehicle while disarmed)")
    return problem

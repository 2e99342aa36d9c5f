"""The preflight plan check, pure: every vehicle of a formation flies the same speed
schedule, or none starts.

The coordination law (3.51) steers each vehicle's along-path position towards its neighbours'
around one desired formation speed u_d: vehicles whose u_d differ on a segment drift apart by
the difference (at most ``FORM_A`` can be made up), and vehicles with different numbers of
segments switch segments at different reference positions. Each vehicle's mission comes from a
ground station (maybe a third-party one), so only the vehicles can see that two missions
disagree: each shares its :func:`speed_schedule` (comms.bus, ``formation/<fleet>/<sysid>/plan``)
and refuses to arm or start, or leaves the mission while the clock is still held, when
:func:`fleet_disagreement` names a vehicle (autopilot.fleet_plans wires this).

What is compared: per segment k of the reference path (waypoint k to k + 1), the u_d in force
there, the last ``DO_CHANGE_SPEED`` item at or before it (autopilot.mission_plan), else the
vehicle's ``FORM_UD`` parameter; and the number of segments. Not compared: the waypoints'
positions (a global-frame mission resolves against each vehicle's origin), the current item
(``MISSION_SET_CURRENT`` before the start) and the other parameters.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

from autopilot.mission_plan import MissionPlan

Schedule = tuple[float, ...]
"""u_d (m/s) in force on each segment of the reference path, segment 0 first."""
SPEED_TOLERANCE = 1e-6
"""m/s: speeds closer than this agree (both travel as float32 in MAVLink: a speed uploaded to
two vehicles arrives as the same number)."""


def speed_schedule(plan: MissionPlan, form_ud: float) -> Schedule:
    """The u_d on each segment of ``plan``: the latest speed item at or before it, ``form_ud``
    (the FORM_UD parameter) before the first one."""
    changes = dict(plan.speeds)
    u = form_ud
    out = []
    for k in range(len(plan.waypoints) - 1):
        u = changes.get(k, u)
        out.append(u)
    return tuple(out)


def disagreement(own: Schedule, other: Schedule, other_id: int) -> str | None:
    """Why vehicle ``other_id``'s schedule cannot be flown in formation with ``own``, or None."""
    if len(own) != len(other):
        return (f"vehicle {other_id}'s mission has {len(other)} path segment(s), this one "
                f"{len(own)}: every vehicle must fly the same mission")
    for k, (mine, theirs) in enumerate(zip(own, other, strict=True)):
        if not math.isclose(mine, theirs, rel_tol=0.0, abs_tol=SPEED_TOLERANCE):
            return (f"vehicle {other_id}'s mission disagrees on segment {k} (waypoints {k}-"
                    f"{k + 1}): u_d {theirs:g} m/s there, {mine:g} m/s here")
    return None


def fleet_disagreement(own: Schedule | None, others: Mapping[int, Schedule]) -> str | None:
    """The first disagreement (by vehicle id) of ``own`` with the other vehicles' schedules;
    None if all agree, or if this vehicle has no mission (nothing to fly yet)."""
    if own is None:
        return None
    for i in sorted(others):
        reason = disagreement(own, others[i], i)
        if reason is not None:
            return reason
    return None

"""The arming checks of one vehicle: every condition that can be checked before it may arm.

Configuration problems come first (a ground station must fix them); the transient ones last: the
linkage rows of vehicles not up yet, navigation data while the plant starts. The speed checks
are (3.50) (laws.linkage.validate_speed), for the parameters and for every ``DO_CHANGE_SPEED``
of the mission; the mission upload repeats the latter (autopilot.mission).
"""

from __future__ import annotations

from autopilot.formation import Formation
from autopilot.mission_plan import MissionPlan
from autopilot.params import ParamStore
from autopilot.turn_tracker import turn_problem
from geometry.path import Path
from laws.linkage import Problem, validate_speed
from laws.nominal_model import NominalModel


def arm_problem(sysid: int, params: ParamStore, model: NominalModel, path: Path | None,
                plan: MissionPlan | None, formation: Formation,
                has_navigation: bool) -> Problem | None:
    """(why vehicle ``sysid`` may not arm, whether that may pass by itself), or None."""
    p = params
    if path is None:
        return "no mission: upload at least 2 waypoints", False
    problem = speed_problem(p, p["FORM_UD"])
    if problem is not None:
        return f"speed envelope (3.50): {problem}", False
    problem = mission_speed_problem(p, plan)
    if problem is not None:
        return problem, False
    if p[f"FORM_G_{sysid}"] != 0.0:
        return f"FORM_G_{sysid}: a vehicle cannot link to itself (gamma_jj = 0)", False
    los = model.los_condition_problem(p["LOS_DELTA"])
    if los is not None:
        return f"LOS_DELTA {los}", False
    if p["LOS_GUIDE"] == 1.0:
        slowest = p["FORM_UD"] - p["FORM_A"]
        for name in ("LOS_SIGMA_Y", "LOS_SIGMA_Z"):
            if p[name] >= slowest:
                return (f"{name} {p[name]:g} m/s: integral LOS needs sigma below the slowest "
                        f"commanded speed FORM_UD - FORM_A = {slowest:g} m/s", False)
    turns = turn_problem(path, p["LOS_TURN_R"]) if p["LOS_TURN_R"] > 0.0 else None
    if turns is not None:
        return turns, False
    plans = formation.plans.check()
    if plans is not None:
        return plans, False
    linkage = formation.linkage_problem()
    if linkage is not None:
        return linkage
    if not has_navigation:
        return "no navigation data from the plant (starting, or lost)", True
    return None


def speed_problem(params: ParamStore, u_d: float) -> str | None:
    """Why the desired speed ``u_d`` (m/s) breaks (3.50) with FORM_A and the envelope, or None.
    A vehicle without links needs only the envelope (laws.linkage.validate_speed)."""
    p = params
    try:
        validate_speed(u_d, p["FORM_A"], p["VEH_UMIN"], p["VEH_UMAX"],
                       linked=bool(p.gamma_row()))
    except ValueError as e:
        return str(e)
    return None


def mission_speed_problem(params: ParamStore, plan: MissionPlan | None) -> str | None:
    """Why a DO_CHANGE_SPEED of ``plan`` breaks (3.50) with the parameters now, or None."""
    if plan is None:
        return None
    for k, speed in plan.speeds:
        problem = speed_problem(params, speed)
        if problem is not None:
            return f"mission speed for segment {k}: {problem}"
    return None

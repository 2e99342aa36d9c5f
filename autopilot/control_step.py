"""The control step of one vehicle flying its mission: navigation state -> path tracker ->
coordination (3.51) -> cross-track laws -> allocation -> normalized actuator command.

The mathematics is the laws' and the trackers': the tracker's state says how its path parameter
moves and what the reference's commanded speed is for this vehicle (autopilot.path,
autopilot.turn_tracker: the same on a straight line, scaled on a turn arc); in a current
(``LOS_GUIDE`` 1) the laws run on the velocity through the water with integral LOS
(autopilot.current_compensation). A non-finite command is replaced by zeros, counted and
reported. Waypoints reached and the next mission speed change are the vehicle's to act on
(``on_path_event``), before the formation steps.
"""

from __future__ import annotations

import math
from collections.abc import Callable

from pymavlink.dialects.v20 import common as mavlink2

from autopilot.allocation import allocate
from autopilot.current_compensation import CurrentCompensation
from autopilot.formation import Formation
from autopilot.mission import Mission
from autopilot.navigation import NavState
from autopilot.path import PathState, PathTracker, path_relative
from autopilot.turn_tracker import TurnTracker
from laws.cross_track import CrossTrackGains, CrossTrackOutput, cross_track_control
from laws.nominal_model import NominalModel

M = mavlink2
STATS_LOG_PERIOD = 30.0  # simulated s between link-statistics lines in the process log
Command = tuple[float, float, float, int]  # pitch, yaw, thrust (normalized), mode flags


class ControlStep:
    """Tracker, laws' configuration, current compensation and the last step's outputs."""

    def __init__(self, model: NominalModel, gains: CrossTrackGains, formation: Formation,
                 mission: Mission, on_path_event: Callable[[PathState], None],
                 status: Callable[[str, int], None]) -> None:
        self.model = model
        self.gains = gains
        self.formation = formation
        self.mission = mission
        self.on_path_event = on_path_event  # waypoints reached, or the next speed change due
        self.status = status
        self.current_compensation = CurrentCompensation(model)  # ILOS, current estimate
        self.tracker: PathTracker | TurnTracker | None = None
        self.pstate: PathState | None = None
        self.u_c = 0.0  # this vehicle's commanded speed, m/s
        self.last_out: CrossTrackOutput | None = None
        self.nonfinite_output = 0
        self._next_stats_log = 0.0

    def configure(self, gains: CrossTrackGains, model: NominalModel, integral_los: bool,
                  sigma_y: float, sigma_z: float, offset: tuple[float, float, float]) -> None:
        """The laws' gains and model, integral LOS (LOS_GUIDE 1) with its sigmas (m/s) and the
        lookahead of the gains, and the formation offset (D_x, D_y, D_z), m, of the tracker."""
        self.gains = gains
        self.model = model
        self.current_compensation.configure(integral_los, sigma_y, sigma_z, gains.delta, model)
        if self.tracker is not None:
            self.tracker.offset = offset

    def step(self, t: float, nav: NavState, mode: int) -> Command:
        """The command for navigation state ``nav`` at simulated time ``t`` (s); ``mode``
        (HEARTBEAT base mode flags) is passed through. Needs a tracker."""
        assert self.tracker is not None
        ps = self.tracker.update(nav.pos, nav.R_nb)
        self.pstate = ps
        if ps.reached or ps.xi >= self.mission.next_speed_xi:
            self.on_path_event(ps)
        formation = self.formation
        if t >= self._next_stats_log:
            self._next_stats_log = t + STATS_LOG_PERIOD
            formation.log_stats(t)
        xi_dot, omega_p = ps.path_rates(nav.u, nav.v, nav.w)
        u_c, u_c_dot = ps.own_speed(*formation.step(t, ps.xi, xi_dot, nav.pos))
        self.u_c = u_c
        model = self.model
        compensation = self.current_compensation
        ilos, nu_r = compensation.prepare(nav, ps, u_c)
        if nu_r is None:
            out = cross_track_control(path_relative(nav, ps), u_c, u_c_dot, self.gains, model,
                                      omega_p=omega_p)
            u, v, w = nav.u, nav.v, nav.w
        else:  # in a current: the laws' model in the velocity through the water
            u, v, w = nu_r
            f = model.f(u, v, w, nav.q, nav.r, nav.theta)
            out = cross_track_control(path_relative(nav, ps), u_c, u_c_dot, self.gains, model,
                                      f=f, ilos=ilos, u_r=u, omega_p=omega_p)
        self.last_out = out
        cmd = allocate(out.tau_bar_u, out.tau_bar_q, out.tau_bar_r, u, v, w, nav.q, nav.r, model)
        pitch, yaw, thrust = cmd.pitch, cmd.yaw, cmd.thrust
        if nu_r is not None:
            compensation.commanded(cmd.physical(model))
        if not (math.isfinite(pitch) and math.isfinite(yaw) and math.isfinite(thrust)):
            self.nonfinite_output += 1
            if decade(self.nonfinite_output):
                self.status(f"Non-finite control output ({self.nonfinite_output}x): zeroed",
                            M.MAV_SEVERITY_ERROR)
            return 0.0, 0.0, 0.0, mode
        return pitch, yaw, thrust, mode


def decade(n: int) -> bool:
    """True for n = 1, 10, 100, ...: report repeated faults without flooding."""
    while n % 10 == 0:
        n //= 10
    return n == 1

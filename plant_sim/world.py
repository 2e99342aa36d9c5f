"""The simulated world: every vehicle of a scenario, its actuators, sensors and the ocean.

This is the plant's pure side (no sockets, no clocks): the server feeds it commands and
asks it for sensor samples; it integrates all vehicles at once in one compiled call.
"""

from __future__ import annotations

import math

import numpy as np

from comms.hil import SensorSample
from comms.navlink import NavSample
from geometry.path import Path
from plant_sim import dynamics as dyn
from plant_sim.nav_sensors import NavSensors
from plant_sim.ocean import OceanCurrent
from plant_sim.remus100 import params_to_array, remus100
from plant_sim.sensors import SensorNoise, euler_to_quaternion
from scenario.model import Scenario


def initial_states(sc: Scenario) -> np.ndarray:
    """(N, STATE_SIZE) initial states from each vehicle's ``start`` (design notes, Path frame).

    Vehicle j starts at along-path position x_j(0) = ``start.along`` on the formation's
    reference path, displaced by (D_y + e_y(0), D_z + e_z(0)) in that segment's path frame,
    aligned with the segment (theta = psi = 0 relative to the path, as in the paper), with
    surge speed u(0) and all other velocities zero.
    """
    path = Path(sc.path)
    states = np.zeros((len(sc.vehicles), dyn.STATE_SIZE))
    for n, v in enumerate(sc.vehicles):
        seg = path.segments[-1]
        for s in path.segments:
            if v.start.along < s.s_start + s.length:
                seg = s
                break
        along = v.start.along - seg.s_start
        dy = v.offset[1] + v.start.cross_track[0]
        dz = v.offset[2] + v.start.cross_track[1]
        pos = [seg.start[i] + seg.x_axis[i] * along + seg.y_axis[i] * dy + seg.z_axis[i] * dz
               for i in range(3)]
        x = seg.x_axis
        states[n, dyn.IX:dyn.IZ + 1] = pos
        states[n, dyn.ITHETA] = -math.asin(max(-1.0, min(1.0, x[2])))
        states[n, dyn.IPSI] = math.atan2(x[1], x[0])
        states[n, dyn.IU] = v.start.u
    return states


def _unit(value: float) -> float:
    """``value`` clipped to [-1, 1] (itself if inside, so -0.0 stays -0.0)."""
    return -1.0 if value < -1.0 else 1.0 if value > 1.0 else value


class World:
    """All vehicles of one scenario, stepped together."""

    def __init__(self, sc: Scenario) -> None:
        self.ids = [v.id for v in sc.vehicles]
        self.control_rate = sc.control_rate
        self.origin = sc.origin
        self.vehicle = remus100()
        self.params = params_to_array(self.vehicle)
        self.states = initial_states(sc)
        n = len(self.ids)
        self.cmd = np.zeros((n, 3))  # physical commands (T, delta_s, delta_r)
        self._cmd_rows = list(self.cmd)  # views of its rows, for set_command
        self._t_max, self._delta_max = self.vehicle.T_max, self.vehicle.delta_max
        self.ocean = OceanCurrent(sc.ocean_current, sc.ocean_gauss_markov)
        self.current = self.ocean.ned  # NED m/s, held over each step (plant_sim.ocean)
        self.noise = SensorNoise(enabled=sc.sensors.noise, seed=sc.sensors.seed)
        self._noise_t_us: int | None = None  # the instant of _noise_draw
        self._noise_draw: tuple[np.ndarray, ...] = ()
        # navigation: ins: the sensors' measurements instead of the ideal solution
        self.nav_sensors = NavSensors(sc) if sc.navigation == "ins" else None

    def set_command(self, index: int, pitch: float, yaw: float, thrust: float) -> bool:
        """Store vehicle ``index``'s normalized command (HIL_ACTUATOR_CONTROLS) as the physical
        commands the dynamics integrate; True if it held NaN/inf (replaced by 0).

        Mapping (docs/design-notes.md, PX4 actuator group-0 order; each clipped to [-1, 1]):

        =====  ==================  ===================  ==================================
        index  channel             +1 means             physical command
        =====  ==================  ===================  ==================================
        1      pitch: stern planes max nose-UP          delta_s = -pitch * delta_max
        2      yaw: rudder         max nose-RIGHT       delta_r = -yaw * delta_max
        3      thrust: propeller   max forward thrust   T = thrust * T_max (< 0: reverse)
        =====  ==================  ===================  ==================================

        The minus signs come from Prestero's fin signs (plant_sim.remus100): M_uuds < 0, so a
        negative delta_s gives a nose-up moment; N_uudr < 0, so a negative delta_r gives a
        nose-right (positive r) moment. These are the *commanded* values; the first-order
        actuator lags live in plant_sim.dynamics. Plain floats: per vehicle and step.
        """
        isfinite = math.isfinite
        bad = not (isfinite(thrust) and isfinite(pitch) and isfinite(yaw))
        if bad:
            thrust, pitch, yaw = (v if isfinite(v) else 0.0 for v in (thrust, pitch, yaw))
        # Element by element into a row view made once: assigning a tuple to self.cmd[index]
        # costs more than all the arithmetic (bench/README.md).
        row = self._cmd_rows[index]
        row[0] = _unit(thrust) * self._t_max
        row[1] = -_unit(pitch) * self._delta_max
        row[2] = -_unit(yaw) * self._delta_max
        return bad

    def advance(self, dt: float) -> None:
        dyn.step_fleet(self.states, self.cmd, dt, self.params, self.current)
        if self.ocean.varying:
            self.current = self.ocean.step(dt)

    def navigation(self, t_us: int | None = None) -> list[list[float]]:
        """Every vehicle's ideal navigation solution now, as rows of plain floats in
        comms.hil.SensorSample.from_row's order (noise added if enabled: drawn once per
        instant ``t_us``, so a state sent again, as while the clock is held at t = 0 or on a
        resend, carries the same noise, and the noise stream does not depend on how often
        that happened: a wall-clock matter)."""
        if self.noise.enabled:
            return self._noisy_navigation(t_us)
        return dyn.navigation_rows(self.states, self.cmd, self.params, self.current).tolist()

    def nav_samples(self, t_us: int) -> list[NavSample]:
        """navigation: ins: what every vehicle's navigation sensors measure at ``t_us``."""
        assert self.nav_sensors is not None
        rows = dyn.navigation_rows(self.states, self.cmd, self.params, self.current)
        return self.nav_sensors.samples(t_us, self.states, rows)

    def sensor_samples(self, t_us: int) -> list[SensorSample]:
        """Every vehicle's navigation solution at ``t_us`` as sensor samples."""
        return [SensorSample.from_row(t_us, r) for r in self.navigation(t_us)]

    def _noisy_navigation(self, t_us: int | None) -> list[list[float]]:
        # The noise stream depends on the shapes of SensorNoise.apply's calls: keep them (N, 3).
        st = self.states
        clean = (st[:, dyn.IX:dyn.IZ + 1], st[:, dyn.IU:dyn.IW + 1],
                 st[:, dyn.IPHI:dyn.IPSI + 1], st[:, dyn.IP:dyn.IR + 1],
                 dyn.specific_force(st, self.cmd, self.params, self.current))
        if t_us is None or t_us != self._noise_t_us:
            self._noise_t_us = t_us
            self._noise_draw = self.noise.apply(*(np.zeros_like(c) for c in clean))
        pos, vel, att, rates, acc = (c + e for c, e in zip(clean, self._noise_draw, strict=True))
        quat = np.column_stack(euler_to_quaternion(att[:, 0], att[:, 1], att[:, 2]))
        return np.hstack((pos, quat, vel, rates, acc)).tolist()

"""The navigation sensors of ``navigation: ins``, generated from the plant's true state.

Pure (no sockets, no clocks): :meth:`NavSensors.samples` turns every vehicle's true state at
t into what its sensors measure (comms.navlink.NavSample), each sensor from its own random
stream numpy.random.default_rng([sensors.seed, vehicle id, sensor]) so a run is reproducible
and fitting one sensor does not change another's draws. The models (scenario.sensors;
docs/navigation.md):

* AHRS: roll, pitch + N(0, attitude_noise); heading + heading_bias + N(0, heading_noise);
  the gyro and accelerometer are the ideal ones (the specific force of plant_sim.dynamics);
* depth: down + N(0, noise_m), every control period;
* DVL (bottom track, Stonefish's model): every 1/rate_hz s, body velocity over ground
  v (1 + scale_error) + N(0, noise_frac |v| + noise_m_s) per axis, only while the altitude
  seabed.depth - down is within [min_altitude, max_altitude];
* GPS: 1 Hz, north/east + N(0, noise_m), only within 0.5 m of the surface; at t = 0 the
  launch fix (the true start, 1-sigma LAUNCH_SIGMA: the vehicle starts from a surveyed point);
* USBL: every ``period`` s the station's fix of the vehicle, position + N(0, noise_frac x
  slant range + noise_m) per axis, stamped with the instant it refers to, sent to the vehicle
  as an acoustic packet from station USBL_STATION: through the acoustic medium
  (:attr:`NavSensors.medium`, comms.medium: loss, range, travel time, half-duplex and
  collisions at the true positions; it reaches the vehicle's modem), or, without a medium
  (``plant_sim --no-medium``), through plant_sim.usbl_link's stand-in, in the sensor datagram.
"""

from __future__ import annotations

import math

import numpy as np

from comms.medium import Medium
from comms.navlink import Fix, NavSample, fix_frame
from plant_sim import dynamics as dyn
from plant_sim.sensors import euler_to_quaternion
from plant_sim.usbl_link import UsblLink
from scenario.model import Scenario
from scenario.sensors import GPS_SURFACE_DEPTH

LAUNCH_SIGMA = 0.01  # m: the launch fix's stated accuracy (HIL_GPS carries 1e-7 deg, ~1 cm)
GPS_PERIOD_US = 1_000_000
USBL_STATION = 250  # the USBL transceiver's id in the medium (outside the fleet's 1..32, < 256)
_AHRS, _DVL, _DEPTH, _GPS, _USBL = 1, 2, 3, 4, 5  # stream ids


class NavSensors:
    """Every vehicle's navigation sensors (module docstring)."""

    def __init__(self, sc: Scenario) -> None:
        s = sc.sensors
        self.ids = [v.id for v in sc.vehicles]
        self.origin = sc.origin
        self.seabed = sc.seabed_depth if sc.seabed_depth is not None else math.inf
        self.dt_us = int(round(1e6 / sc.control_rate))
        self.ahrs, self.dvl, self.depth, self.gps, self.usbl = s.ahrs, s.dvl, s.depth, s.gps, s.usbl

        def rng(code: int) -> list[np.random.Generator]:
            return [np.random.default_rng([s.seed, vid, code]) for vid in self.ids]

        self._rng = {c: rng(c) for c in (_AHRS, _DVL, _DEPTH, _GPS, _USBL)}
        self.dvl_period_us = (int(round(1e6 / self.dvl.rate_hz)) if self.dvl is not None
                              else 0)
        self.usbl_period_us = int(round(self.usbl.period * 1e6)) if self.usbl is not None else 0
        self.usbl_links = ([UsblLink(sc.comms, vid) for vid in self.ids]
                           if self.usbl is not None else [])
        self._pending: list[list[tuple[int, Fix]]] = [[] for _ in self.ids]
        self.medium: Medium | None = None  # the plant's acoustic medium, when it has one
        self.usbl_sent = 0
        self._t_us = -1
        self._last: list[NavSample] = []

    def samples(self, t_us: int, states: np.ndarray, rows: np.ndarray) -> list[NavSample]:
        """What each vehicle's sensors measure at ``t_us``: ``states`` (N, STATE_SIZE) the true
        states, ``rows`` their plant_sim.dynamics.navigation_rows. Made once per instant (the
        plant re-sends a state it has to: the same measurements again)."""
        if t_us == self._t_us:
            return self._last
        self._t_us = t_us
        xs, rs = states.tolist(), rows.tolist()  # plain floats from here (per vehicle, step)
        self._last = [self._sample(i, t_us, xs[i], rs[i]) for i in range(len(xs))]
        return self._last

    def _sample(self, i: int, t_us: int, x: list[float], row: list[float]) -> NavSample:
        down = x[dyn.IZ]
        sample = NavSample(t_us, (row[13], row[14], row[15]), (row[10], row[11], row[12]),
                           self._attitude(i, x))
        if self.depth is not None:
            sample.depth = down + float(self._rng[_DEPTH][i].normal(0.0, self.depth.noise_m))
        if self.dvl is not None and t_us % self.dvl_period_us == 0:
            sample.dvl = self._dvl(i, down, row)
        pos = (x[dyn.IX], x[dyn.IY], down)
        if t_us == 0:
            sample.gps = self._fix(t_us, pos, LAUNCH_SIGMA)
        elif self.gps is not None and t_us % GPS_PERIOD_US == 0 and down < GPS_SURFACE_DEPTH:
            e = self._rng[_GPS][i].normal(0.0, self.gps.noise_m, 2)
            sample.gps = self._fix(t_us, (pos[0] + e[0], pos[1] + e[1], 0.0),
                                   self.gps.noise_m)
        if self.usbl is not None:
            if t_us > 0 and t_us % self.usbl_period_us == 0:
                self._usbl_fix(i, t_us, pos)
            sample.usbl = self._arrived(i, t_us)
        return sample

    def _attitude(self, i: int, x: list[float]) -> tuple[float, float, float, float]:
        """The AHRS quaternion: Euler angles + bias + noise."""
        phi, theta, psi = x[dyn.IPHI], x[dyn.ITHETA], x[dyn.IPSI]
        a = self.ahrs
        if a is not None:
            n = self._rng[_AHRS][i].normal(0.0, 1.0, 3).tolist()
            att = math.radians(a.attitude_noise_deg)
            phi += att * n[0]
            theta += att * n[1]
            psi += math.radians(a.heading_bias_deg) + math.radians(a.heading_noise_deg) * n[2]
        w, qx, qy, qz = euler_to_quaternion(phi, theta, psi)  # compiled, scalar
        return w, qx, qy, qz

    def _dvl(self, i: int, down: float, row: list[float]) -> tuple[float, float, float] | None:
        d = self.dvl
        assert d is not None
        u, v, w = row[7], row[8], row[9]
        n = self._rng[_DVL][i].normal(0.0, 1.0, 3).tolist()  # drawn in lock or not: one stream
        altitude = self.seabed - down
        if not d.min_altitude <= altitude <= d.max_altitude:
            return None
        sigma = d.noise_frac * math.sqrt(u * u + v * v + w * w) + d.noise_m_s
        k = 1.0 + d.scale_error
        return k * u + sigma * n[0], k * v + sigma * n[1], k * w + sigma * n[2]

    def _fix(self, t_us: int, pos: tuple[float, float, float], sigma_h: float,
             sigma_v: float = math.nan) -> Fix:
        lat, lon, alt = self.origin.to_geodetic(*pos)
        return Fix(t_us, lat, lon, alt, sigma_h, sigma_v)

    def _usbl_fix(self, i: int, t_us: int, pos: tuple[float, float, float]) -> None:
        u = self.usbl
        assert u is not None
        slant = math.dist(pos, u.station)
        sigma = u.noise_frac * slant + u.noise_m
        e = self._rng[_USBL][i].normal(0.0, sigma, 3)
        fix = self._fix(t_us, (pos[0] + e[0], pos[1] + e[1], pos[2] + e[2]), sigma, sigma)
        self.usbl_sent += 1
        if self.medium is not None:  # the station's packet, through the acoustic medium
            self.medium.transmit(USBL_STATION, t_us * 1e-6, fix_frame(fix, self.usbl_sent,
                                                                      USBL_STATION),
                                 u.station, receivers=[self.ids[i]])
            return
        arrival = self.usbl_links[i].arrival(t_us * 1e-6, u.station, pos)
        if arrival is None:
            return
        due_us = int(math.ceil(arrival * 1e6 / self.dt_us - 1e-6)) * self.dt_us
        self._pending[i].append((due_us, fix))

    def _arrived(self, i: int, t_us: int) -> Fix | None:
        pending = self._pending[i]
        if not pending or pending[0][0] > t_us:
            return None
        return pending.pop(0)[1]

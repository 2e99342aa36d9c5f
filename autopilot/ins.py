"""The vehicle's navigation with ``navigation: ins``: its sensors -> the navigation filter ->
the sample the laws steer on.

Each datagram of the plant (comms.navlink) is one control period's measurements. The AHRS
attitude, the gyro rates and the specific force go to the laws as measured; the position is
the filter's (autopilot.nav_filter): dead reckoning on the DVL's body velocity rotated by the
AHRS attitude, the depth sensor fused every period, GPS fixes at once, USBL fixes with their
delay (the estimate at the instant a fix refers to is kept ``HISTORY_S`` back), every update
gated on its innovation. The body velocity the laws see is the DVL's last measurement. The
vehicle never sees the plant's state: what :meth:`Ins.sample` returns is its belief.

The filter's noise model comes from the sensors' stated accuracy (:func:`filter_model`); the
configured biases enter only as the magnitude of that accuracy, never as a correction.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, field

from pymavlink.dialects.v20 import common as mavlink2

from autopilot import nav_filter as nf
from comms import navlink
from comms.config import ConfigError
from comms.hil import SensorSample
from comms.payload import Record
from geometry.geodesy import Origin
from geometry.rotations import quat_to_rotation
from scenario.loader import navigation_of
from scenario.sensors import (
    Sensors,
    check_navigation,
    parse_seabed,
    parse_sensors,
)

HISTORY_S = 30.0  # s of past estimates kept for delayed fixes (a USBL fix is ~0.1-3 s late)
DVL_LOST_Q = 0.05  # m^2/s added to q_h while the DVL has no bottom lock (dead reckoning on
#                    the last velocity: roughly a 0.2 m/s velocity uncertainty at 1 Hz)
RESET_AFTER = 3  # horizontal fixes rejected in a row before the estimate is reset to one
BIAS_TAU = 100.0  # s: the correlation time the filter gives the heading / scale error
MIN_SIGMA = 0.005  # m: the smallest measurement sigma the filter assumes (float32 transport)


def filter_model(sensors: Sensors, speed: float) -> nf.FilterModel:
    """The filter's process noise for the scenario's sensors at the surge speed ``speed``."""
    dvl, ahrs = sensors.dvl, sensors.ahrs
    assert dvl is not None and ahrs is not None
    sigma_v = dvl.noise_frac * speed + dvl.noise_m_s
    heading = math.radians(ahrs.heading_noise_deg) * speed
    q_h = sigma_v * sigma_v / dvl.rate_hz + heading * heading / 100.0 + 1e-6
    bias = math.hypot(math.radians(max(abs(ahrs.heading_bias_deg), 0.01)),
                      max(abs(dvl.scale_error), 1e-3))
    return nf.FilterModel(q_h=q_h, q_v=dvl.noise_m_s ** 2 / dvl.rate_hz + 1e-6, bias=bias,
                          tau=BIAS_TAU)


@dataclass
class InsStats:
    """Counters: fixes fused and rejected by their innovation, resets to a fix after
    RESET_AFTER rejections in a row, fixes too old (another fix fused after the instant they
    refer to), DVL samples; USBL fixes the medium lost, by cause."""

    gps: int = 0
    usbl: int = 0
    usbl_lost: dict[str, int] = field(default_factory=dict)
    rejected: int = 0
    resets: int = 0
    stale: int = 0
    dvl: int = 0
    last_nis: float = 0.0


class Ins:
    """One vehicle's navigation (module docstring)."""

    def __init__(self, sensors: Sensors, speed: float) -> None:
        self.model = filter_model(sensors, speed)
        depth = sensors.depth
        self.r_depth = max(depth.noise_m if depth is not None else 0.0, MIN_SIGMA) ** 2
        dvl = sensors.dvl
        assert dvl is not None
        self.dvl_timeout = 2.5 / dvl.rate_hz
        self.x: nf.Estimate | None = None
        self.history: deque[nf.Estimate] = deque()
        self.v_body = (0.0, 0.0, 0.0)
        self.t_dvl = -math.inf
        self.t_fix = -math.inf  # the instant of the last horizontal fix fused
        self.stats = InsStats()
        self._last: tuple[int, SensorSample] | None = None  # a re-sent state: the same answer
        self._next_status_us = 0
        self._fixes: list[navlink.Fix] = []  # USBL fixes the modem delivered, not fused yet
        self._rejected_in_a_row = 0

    def sample(self, data: bytes, origin: Origin | None,
               stations: Sequence[Record] = ()) -> SensorSample | None:
        """The sample of one navigation datagram (None: not one, or no position yet: the
        launch fix needs the origin). A datagram of an instant already taken (the plant
        re-sends while the clock is held) gives the same sample: nothing is fused twice.
        ``stations``: the records of fixed stations the vehicle's modem took since the last
        call (comms.modem.Modem.take_stations): a delivered USBL fix is fused with its delay."""
        for r in stations:
            fix = navlink.decode_fix(r.data) if r.cause == "delivered" else None
            if fix is None:
                self.stats.usbl_lost[r.cause] = self.stats.usbl_lost.get(r.cause, 0) + 1
            else:
                self._fixes.append(fix)
        m = navlink.decode(data)
        if m is None:
            return None
        if self._last is not None and self._last[0] == m.time_usec:
            return self._last[1]
        if self._fixes and (self.x is not None and origin is not None):
            newest = max(self._fixes, key=lambda f: f.time_usec)  # one a period: rarely two
            self._fixes.clear()
            if m.usbl is None or newest.time_usec > m.usbl.time_usec:
                m.usbl = newest
        out = self._take(m, origin)
        if out is not None:
            self._last = (m.time_usec, out)
        return out

    def due_status(self, t_us: int) -> mavlink2.MAVLink_estimator_status_message | None:
        """ESTIMATOR_STATUS once a simulated second (None in between)."""
        if t_us < self._next_status_us:
            return None
        self._next_status_us = (t_us // 1_000_000 + 1) * 1_000_000
        return self.estimator_status()

    def _take(self, m: navlink.NavSample, origin: Origin | None) -> SensorSample | None:
        t = m.time_usec * 1e-6
        rot = quat_to_rotation(*m.quat)
        if m.dvl is not None:
            self.v_body, self.t_dvl = m.dvl, t
            self.stats.dvl += 1
        if self.x is None:
            if m.gps is None or origin is None:
                return None
            pos = origin.to_ned(m.gps.lat, m.gps.lon, m.gps.alt)
            sigma = max(m.gps.sigma_h, MIN_SIGMA)
            self.x = nf.initial(t, (pos[0], pos[1], m.depth if m.depth is not None else pos[2]),
                                sigma, sigma)
            self.t_fix = t
        elif t > self.x.t:
            self._predict(t, rot)
        if m.depth is not None:
            self.x = nf.fuse_depth(self.x, m.depth, self.r_depth).estimate
        if origin is not None:
            if m.gps is not None and t > 0.0:
                self._fix(m.gps, origin, immediate=True)
            if m.usbl is not None:
                self._fix(m.usbl, origin, immediate=False)
        x = self.x
        return SensorSample(m.time_usec, (x.n, x.e, x.d), m.quat, self.v_body, m.rates,
                            m.specific_force)

    def _predict(self, t: float, rot: tuple) -> None:
        x = self.x
        assert x is not None
        u, v, w = self.v_body
        v_ned = tuple(r[0] * u + r[1] * v + r[2] * w for r in rot)
        model = self.model
        if t - self.t_dvl > self.dvl_timeout:
            model = nf.FilterModel(model.q_h + DVL_LOST_Q, model.q_v + DVL_LOST_Q, model.bias,
                                   model.tau)
        self.history.append(x)
        while self.history and self.history[0].t < t - HISTORY_S:
            self.history.popleft()
        self.x = nf.predict(x, (v_ned[0], v_ned[1], v_ned[2]), t - x.t, model)

    def _fix(self, fix: navlink.Fix, origin: Origin, immediate: bool) -> None:
        x = self.x
        assert x is not None
        t_f = fix.time_usec * 1e-6
        if t_f <= self.t_fix:
            self.stats.stale += 1
            return
        then = x if immediate else self._at(t_f)
        if then is None:
            self.stats.stale += 1
            return
        n, e, _ = origin.to_ned(fix.lat, fix.lon, fix.alt)
        r = max(fix.sigma_h, MIN_SIGMA) ** 2
        out = nf.fuse_horizontal(x, then, (n, e), r)
        self.stats.last_nis = out.nis
        if not out.accepted:
            self.stats.rejected += 1
            self._rejected_in_a_row += 1
            if self._rejected_in_a_row < RESET_AFTER:
                return
            # The fixes agree with each other and not with the estimate: the estimate is what
            # is wrong (a DVL dropout, a bad start): take the fix, as EKFs reset to GPS.
            out = nf.reset_horizontal(x, then, (n, e), r)
            self.stats.resets += 1
        self._rejected_in_a_row = 0
        self.x = out.estimate
        self.t_fix = t_f
        if immediate:
            self.stats.gps += 1
        else:
            self.stats.usbl += 1

    def _at(self, t: float) -> nf.Estimate | None:
        """The estimate at the instant ``t`` (the newest kept at or before it)."""
        if self.x is not None and self.x.t <= t + 1e-9:
            return self.x
        for past in reversed(self.history):
            if past.t <= t + 1e-9:
                return past
        return None

    def estimator_status(self) -> mavlink2.MAVLink_estimator_status_message | None:
        """ESTIMATOR_STATUS of the filter now: 1-sigma horizontal / vertical accuracy, the last
        fix's innovation test ratio (NIS / gate), the flags of what it has."""
        x = self.x
        if x is None:
            return None
        flags = (mavlink2.ESTIMATOR_ATTITUDE | mavlink2.ESTIMATOR_POS_HORIZ_REL
                 | mavlink2.ESTIMATOR_POS_VERT_ABS | mavlink2.ESTIMATOR_PRED_POS_HORIZ_REL)
        if x.t - self.t_dvl <= self.dvl_timeout:
            flags |= mavlink2.ESTIMATOR_VELOCITY_HORIZ | mavlink2.ESTIMATOR_VELOCITY_VERT
        if self.stats.gps or self.stats.usbl:
            flags |= mavlink2.ESTIMATOR_POS_HORIZ_ABS
        return mavlink2.MAVLink_estimator_status_message(
            int(x.t * 1e6), flags, 0.0, self.stats.last_nis / nf.GATE_2D, 0.0, 0.0, 0.0, 0.0,
            math.sqrt(max(x.p_nn + x.p_ee, 0.0)), math.sqrt(max(x.p_dd, 0.0)))


def ins_for(scenario_file: str | None) -> Ins | None:
    """The vehicle's navigation of a scenario file: an :class:`Ins` with ``navigation: ins``,
    else None (the plant's ideal solution). The file was checked by its loader already."""
    if scenario_file is None:
        return None
    navigation, top = navigation_of(scenario_file)
    if navigation != "ins":
        return None
    sensors = parse_sensors(top)
    check_navigation("ins", sensors, parse_seabed(top), -math.inf)
    speed = top.get("speed")
    if isinstance(speed, bool) or not isinstance(speed, int | float) or not speed > 0:
        raise ConfigError("speed", "a speed > 0 is required by navigation: ins (the filter's "
                          "noise model)")
    return Ins(sensors, float(speed))

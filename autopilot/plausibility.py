"""Plausibility of a sensor sample: could it be this vehicle's state, one period after the last?

Pure: the caller passes its own clock and mode in. A sample that is not finite, outside a physical
envelope (``SENSOR_LIMITS``) or, while the vehicle runs its mission, not continuous in time is a
sensor or link fault; :class:`autopilot.vehicle.Vehicle` does not steer on it (the step outputs
zeros) and counts and reports it.
"""

from __future__ import annotations

from comms.hil import SensorSample

SENSOR_LIMITS = {"pos": 1e7, "vel": 50.0, "rate": 20.0, "force": 1000.0}
"""Physical envelope of a sensor sample (|component| at most): m (a mission's reach), m/s, rad/s,
m/s^2 (a 3 m/s, 1 rad/s vehicle is far inside; anything outside is a sensor or link fault)."""
_POS, _VEL, _RATE, _FORCE = (SENSOR_LIMITS[k] for k in ("pos", "vel", "rate", "force"))
MAX_TIME_STEP = 1.0  # simulated s: a running vehicle's clock advances by one period, not more
MAX_TIME_US = 4_000_000_000_000  # ~46 days: time_boot_ms of the telemetry is a uint32 of ms


def sample_problem(s: SensorSample, t: float, running: bool) -> str | None:
    """Why a sample cannot be a vehicle's state (outside SENSOR_LIMITS, or, when ``running``, a
    time step from ``t`` (s) a running vehicle cannot take), or None. NaN fails every
    comparison. Hot path: one chain of float comparisons when the sample is fine."""
    t_us = s.time_usec
    if not 0 <= t_us <= MAX_TIME_US:
        return f"time {t_us} us out of range"
    if running and not 0.0 <= t_us * 1e-6 - t <= MAX_TIME_STEP:
        return f"time step {t_us * 1e-6 - t:+.3f} s"
    (x, y, z), (u, v, w), (p, q, r), (fx, fy, fz) = s.pos, s.vel_body, s.rates, \
        s.specific_force
    if (-_POS <= x <= _POS and -_POS <= y <= _POS and -_POS <= z <= _POS
            and -_VEL <= u <= _VEL and -_VEL <= v <= _VEL and -_VEL <= w <= _VEL
            and -_RATE <= p <= _RATE and -_RATE <= q <= _RATE and -_RATE <= r <= _RATE
            and -_FORCE <= fx <= _FORCE and -_FORCE <= fy <= _FORCE
            and -_FORCE <= fz <= _FORCE):
        return None
    for name, values, lim, unit in (("position", s.pos, _POS, "m"),
                                    ("velocity", s.vel_body, _VEL, "m/s"),
                                    ("rates", s.rates, _RATE, "rad/s"),
                                    ("specific force", s.specific_force, _FORCE, "m/s^2")):
        if not all(-lim <= c <= lim for c in values):
            return f"{name} {values} outside +-{lim:g} {unit}"
    return "implausible"  # unreachable: one of the four failed

"""Navigation state from the simulated ideal sensors (ODOMETRY + HIGHRES_IMU), plain floats.

The accelerometer reports specific force in body axes (design notes):
    f = dv/dt + omega x v - R^T [0, 0, g]
so the body-axis velocity derivatives the laws (3.19)/(3.37) need are recovered as
    dv/dt = f - omega x v + R^T [0, 0, g].
Here R = R_nb rotates body vectors into NED, and dv/dt = (u_dot, v_dot, w_dot) is the rate of
change of the body-axis components of the velocity, the quantity in (3.4).

Rotation conventions: :mod:`geometry.rotations`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from geometry.rotations import Rot, Vec3, quat_to_rotation, rotation_to_euler

G = 9.81  # m/s^2, the plant's gravity (design notes)


@dataclass(slots=True)
class NavState:
    """Navigation solution at sim time ``t`` (s).

    ``pos`` NED (m); ``quat`` (w, x, y, z) body->NED, normalized; body velocity (u, v, w) (m/s);
    body rates (p, q, r) (rad/s); body-axis velocity derivatives (u_dot, v_dot, w_dot) (m/s^2);
    and, derived from ``quat``, ``R_nb`` and the ZYX Euler angles (phi, theta, psi) w.r.t. NED.
    """

    t: float
    pos: Vec3
    quat: tuple[float, float, float, float]
    u: float
    v: float
    w: float
    p: float
    q: float
    r: float
    u_dot: float
    v_dot: float
    w_dot: float
    R_nb: Rot
    phi: float
    theta: float
    psi: float


def nav_from_sensors(
    t: float,
    pos: Sequence[float],
    quat: Sequence[float],
    vel_body: Sequence[float],
    rates: Sequence[float],
    specific_force: Sequence[float],
    g: float = G,
) -> NavState:
    """Build a NavState from ODOMETRY (pos, quat, body velocity, rates) and HIGHRES_IMU (f).

    Recovers (u_dot, v_dot, w_dot) = f - omega x v + R^T [0, 0, g]. The quaternion is
    normalized (float32 transport). Raises ValueError on NaN/inf input, wrong lengths, or a
    degenerate quaternion; the caller drops such a sample.
    """
    try:
        n, e, d = pos
        qw, qx, qy, qz = quat
        u, v, w = vel_body
        p, q, r = rates
        fx, fy, fz = specific_force
        # One test for all 17 values (NaN and inf propagate through a sum); the per-field
        # checks below name the culprit (or pass: a sum of huge finite values overflows).
        finite = math.isfinite(n + e + d + qw + qx + qy + qz + u + v + w + p + q + r + fx + fy
                               + fz + t)
    except (TypeError, ValueError):
        finite = False
    if not finite:
        n, e, d = _finite3("pos", pos)
        qw, qx, qy, qz = _finite("quat", quat, 4)
        u, v, w = _finite3("vel_body", vel_body)
        p, q, r = _finite3("rates", rates)
        fx, fy, fz = _finite3("specific_force", specific_force)
        if not math.isfinite(t):
            raise ValueError(f"t must be finite, got {t!r}")
    norm = math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
    if norm < 1e-6:
        raise ValueError("quaternion has (near) zero norm")
    qw, qx, qy, qz = qw / norm, qx / norm, qy / norm, qz / norm
    rot = quat_to_rotation(qw, qx, qy, qz)
    # R^T [0, 0, g] is g times the last row of R_nb.
    g_x, g_y, g_z = g * rot[2][0], g * rot[2][1], g * rot[2][2]
    # omega x v with omega = (p, q, r), v = (u, v, w).
    u_dot = fx - (q * w - r * v) + g_x
    v_dot = fy - (r * u - p * w) + g_y
    w_dot = fz - (p * v - q * u) + g_z
    phi, theta, psi = rotation_to_euler(rot)
    # Positional (in field order): keyword arguments cost a dataclass this size more per call,
    # and this runs every control step.
    return NavState(float(t), (n, e, d), (qw, qx, qy, qz), u, v, w, p, q, r,
                    u_dot, v_dot, w_dot, rot, phi, theta, psi)


def _finite(name: str, values: Sequence[float], n: int) -> tuple[float, ...]:
    if len(values) != n:
        raise ValueError(f"{name} must have {n} components, got {len(values)}")
    out = tuple(float(x) for x in values)
    for x in out:
        if not math.isfinite(x):
            raise ValueError(f"{name} contains a non-finite value: {out!r}")
    return out


def _finite3(name: str, values: Sequence[float]) -> Vec3:
    a, b, c = _finite(name, values, 3)
    return a, b, c

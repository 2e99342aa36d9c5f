"""The vehicle's estimate of the ocean current, from what a real vehicle has.

A vehicle's navigation (INS + DVL bottom track) gives its velocity over ground nu = (u, v, w),
not its velocity through the water nu_r = nu - R^T V_c that the hydrodynamics (and so the
feedback-linearizing laws (3.17), (3.22), (3.40)) depend on (Fossen, Handbook of Marine Craft
Hydrodynamics and Motion Control, 2011, Section 8.3 and Property 8.1: for an irrotational current
the whole model M nu_r' + C(nu_r) nu_r + D(nu_r) nu_r + g = tau holds in nu_r). The observer
predicts nu_r with the vehicle's own nominal model driven by its own actuator commands, and takes
the current as the low-passed difference of the two velocities in NED:

    nu_r_hat' = f_uvw(nu_r_hat, q, r, theta) + tau_bar_uvw(u_r_hat, T, delta_s, delta_r)  (OBS-1)
    V_c_hat'  = k_c (R_nb nu - R_nb nu_r_hat - V_c_hat)                                (OBS-2)

(f and tau_bar of (3.4), rows u, v, w, from laws.nominal_model; the rates q, r are the same
through the water and over ground). For a constant current and an exact model the errors decay
independently: nu_r_hat at the model's own damping (surge ~0.15 1/s at 1.5 m/s, sway faster) and
V_c_hat at k_c (default 0.05 1/s, a 20 s time constant that filters the turn transients). Feeding
the measured velocity back into (OBS-1) would make the current unobservable (the damping is what
tells a current from a speed change), so the predictor runs open loop on its stable model; a model
mismatch (``autopilot.nominal`` overrides) becomes a bias of the estimate, the price of not having
a water-track DVL. The estimate is what ``cur_n``, ``cur_e``, ``cur_d`` report.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from autopilot.navigation import NavState
from geometry.rotations import Rot, Vec3
from laws.nominal_model import NominalModel

#: Default bandwidth k_c of (OBS-2), 1/s.
K_CURRENT = 0.05
#: Largest explicit-Euler step of (OBS-1), s (sway damping reaches ~12 1/s at 0.3 m/s sideslip).
MAX_STEP = 0.02


def body_to_ned(rot: Rot, v: Vec3) -> Vec3:
    """R_nb v."""
    r0, r1, r2 = rot
    return (r0[0] * v[0] + r0[1] * v[1] + r0[2] * v[2],
            r1[0] * v[0] + r1[1] * v[1] + r1[2] * v[2],
            r2[0] * v[0] + r2[1] * v[1] + r2[2] * v[2])


def ned_to_body(rot: Rot, v: Vec3) -> Vec3:
    """R_nb^T v."""
    r0, r1, r2 = rot
    return (r0[0] * v[0] + r1[0] * v[1] + r2[0] * v[2],
            r0[1] * v[0] + r1[1] * v[1] + r2[1] * v[2],
            r0[2] * v[0] + r1[2] * v[1] + r2[2] * v[2])


def relative_velocity(nav: NavState, current_ned: Vec3) -> Vec3:
    """nu_r = nu - R_nb^T V_c: body velocity through the water from ground velocity and current."""
    cu, cv, cw = ned_to_body(nav.R_nb, current_ned)
    return nav.u - cu, nav.v - cv, nav.w - cw


@dataclass
class CurrentObserver:
    """(OBS-1), (OBS-2) for one vehicle; :meth:`update` once per control step."""

    model: NominalModel
    k_c: float = K_CURRENT
    nu_r: Vec3 | None = None  # predicted water-relative body velocity, m/s
    current: Vec3 = (0.0, 0.0, 0.0)  # V_c_hat, NED m/s
    t: float | None = None

    def __post_init__(self) -> None:
        if not (math.isfinite(self.k_c) and self.k_c > 0.0):
            raise ValueError(f"CurrentObserver.k_c must be finite and > 0, got {self.k_c!r}")

    def reset(self) -> None:
        """Forget the estimate (a new run)."""
        self.nu_r, self.current, self.t = None, (0.0, 0.0, 0.0), None

    def update(self, nav: NavState, physical: tuple[float, float, float]) -> Vec3:
        """Advance to ``nav.t`` with the actuators held at ``physical`` = (T [N], delta_s [rad],
        delta_r [rad]) since the previous call (the command of the previous step); returns
        V_c_hat (NED m/s). The first call starts nu_r_hat at the measured velocity (no current
        assumed) and V_c_hat at zero."""
        if self.nu_r is None or self.t is None:
            self.nu_r, self.t = (nav.u, nav.v, nav.w), nav.t
            return self.current
        dt = nav.t - self.t
        self.t = nav.t
        if not dt > 0.0:
            return self.current
        thrust, delta_s, delta_r = physical
        n = max(1, math.ceil(dt / MAX_STEP - 1e-9))
        h = dt / n
        u, v, w = self.nu_r
        model = self.model
        for _ in range(n):  # (OBS-1), explicit Euler
            f = model.f(u, v, w, nav.q, nav.r, nav.theta)
            tb = model.tau_bar(u, thrust, delta_s, delta_r)
            u, v, w = u + h * (f[0] + tb[0]), v + h * (f[1] + tb[1]), w + h * (f[2] + tb[2])
        self.nu_r = (u, v, w)
        ground = body_to_ned(nav.R_nb, (nav.u, nav.v, nav.w))
        water = body_to_ned(nav.R_nb, self.nu_r)
        alpha = 1.0 - math.exp(-self.k_c * dt)  # (OBS-2), exact for a held input
        c = self.current
        self.current = tuple(c[i] + alpha * (ground[i] - water[i] - c[i])  # type: ignore[assignment]
                             for i in range(3))
        return self.current

"""The autopilot's own 5-DOF design model of a REMUS 100 AUV (surge, sway, heave, pitch, yaw).

This is the model the cross-track laws cancel (feedback linearization, paper (3.4), (3.17), (3.22),
(3.40)) and the model the allocation inverts. It is deliberately separate from the plant simulator's
6-DOF model, so that a mismatch between controller and plant can be configured with
``dataclasses.replace(NominalModel(), X_uu=...)``.

Source of every number: T. Prestero, "Verification of a six-degree of freedom simulation model for
the REMUS autonomous underwater vehicle", MSc thesis, MIT/WHOI, 2001, chapter 4 (mass properties
and the summary tables of the non-linear maneuvering coefficients, forces and moments). SNAME
notation, body axes with the origin at the centre of buoyancy (x_b = z_b = 0) and the centre of
gravity at (0, 0, z_g). The default trim is neutral (W = B = 306 N) as in the design notes;
Prestero's W = 299 N is ``replace(NominalModel(), W=299.0)``.

Equations (roll p = phi = 0, as the paper assumes), with nu = (u, v, w, q, r):

    M nu_dot = F(nu, theta) + B(u) (T, delta_s, delta_r)^T

    F_u = m (v r - w q) + X_uu u|u| + X_wq w q + X_qq q^2 + X_vr v r + X_rr r^2 - (W - B) sin(theta)
    F_v = -m u r - m z_g q r + Y_vv v|v| + Y_rr r|r| + Y_uv u v + Y_ur u r
    F_w = m u q + m z_g q^2 + Z_ww w|w| + Z_qq q|q| + Z_uw u w + Z_uq u q + (W - B) cos(theta)
    F_q = m z_g (v r - w q) + M_ww w|w| + M_qq q|q| + M_uw u w + M_uq u q - z_g W sin(theta)
    F_r = N_vv v|v| + N_rr r|r| + N_uv u v + N_ur u r

(Fossen's rigid-body equations with x_g = y_g = 0, p = 0, plus Prestero's hydrodynamic and
hydrostatic terms), so that f = M^-1 F is the paper's f of (3.4) and tau_bar = M^-1 B tau.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

Matrix = tuple[tuple[float, ...], ...]
Vec5 = tuple[float, float, float, float, float]


@dataclass(frozen=True)
class NominalModel:
    """5-DOF REMUS 100 design model; every field may be overridden (``dataclasses.replace``).

    Units: SI (kg, m, s, N, rad). Coefficient names follow Prestero (2001) in SNAME notation;
    e.g. ``Z_uuds`` is Z_{uu delta_s}, the heave force per u^2 per radian of stern plane.
    """

    # Mass properties, Prestero (2001) ch. 4 and App. B (the coefficients as adjusted to his
    # sea trials, Table 8.2). Trimmed neutral: W = B = 306 N, so m = W/g = 31.19 kg.
    m: float = 306.0 / 9.81
    W: float = 306.0  # weight, N (neutral trim, design notes; Prestero: 299 N)
    B: float = 306.0  # buoyancy, N
    zg: float = 1.96e-2  # centre of gravity below the centre of buoyancy, m
    Iyy: float = 3.45
    Izz: float = 3.45
    # Surge.
    X_uu: float = -1.62
    X_udot: float = -0.93
    X_wq: float = -35.5
    X_qq: float = -1.93
    X_vr: float = 35.5
    X_rr: float = -1.93
    # Sway.
    Y_vv: float = -1310.0  # App. B, Table B.1 (x10 adjustment of Table 8.2)
    Y_rr: float = 0.632
    Y_uv: float = -28.6
    Y_vdot: float = -35.5
    Y_rdot: float = 1.93
    Y_ur: float = 5.22
    Y_uudr: float = 9.64
    # Heave.
    Z_ww: float = -131.0
    Z_qq: float = -0.632
    Z_uw: float = -28.6
    Z_wdot: float = -35.5
    Z_qdot: float = -1.93
    Z_uq: float = -5.22
    Z_uuds: float = -9.64
    # Pitch.
    M_ww: float = 3.18
    M_qq: float = -188.0
    M_uw: float = 24.0
    M_wdot: float = -1.93
    M_qdot: float = -4.88
    M_uq: float = -2.0
    M_uuds: float = -6.15
    # Yaw.
    N_vv: float = -3.18
    N_rr: float = -94.0
    N_uv: float = -24.0
    N_vdot: float = 1.93
    N_rdot: float = -4.88
    N_ur: float = -2.0
    N_uudr: float = -6.15
    # Actuator limits (design notes); speed envelope (3.49) that the coordination keeps u_c in.
    T_MAX: float = 20.0  # N
    DELTA_MAX: float = math.radians(13.6)  # rad
    U_MIN: float = 0.5  # m/s
    U_MAX: float = 3.0  # m/s

    # Derived constants, filled by __post_init__ (not constructor arguments).
    M: Matrix = field(init=False, repr=False, compare=False)
    M_inv: Matrix = field(init=False, repr=False, compare=False)
    #: Rows (u, q, r) of M^-1 B(u) with u^2 factored out: columns (T, delta_s/u^2, delta_r/u^2).
    A_uqr: Matrix = field(init=False, repr=False, compare=False)
    #: Inverse of A_uqr, used by the allocation.
    A_uqr_inv: Matrix = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        for name, value in self.__dict__.items():
            if not math.isfinite(value):
                raise ValueError(f"NominalModel.{name} must be finite, got {value!r}")
        for name in ("m", "W", "B", "Iyy", "Izz", "T_MAX", "DELTA_MAX"):
            if getattr(self, name) <= 0.0:
                raise ValueError(f"NominalModel.{name} must be positive, got {getattr(self, name)}")
        if not np.all(np.linalg.eigvalsh(_symmetric_mass(self)) > 0.0):
            raise ValueError("NominalModel mass matrix M must be positive definite (3.2)")
        if not 0.0 < self.U_MIN < self.U_MAX:
            raise ValueError("NominalModel needs 0 < U_MIN < U_MAX")
        mass = _mass_matrix(self)
        if np.linalg.cond(mass) > 1e12:
            raise ValueError("NominalModel mass matrix M is singular")
        mass_inv = np.linalg.inv(mass)
        b_unit = np.array(self.control_matrix(1.0))
        a_uqr = (mass_inv @ b_unit)[[0, 3, 4], :]
        # The paper's standing assumption det([e1 e4 e5] M^-1 B) != 0 (after (3.4)).
        if abs(np.linalg.det(a_uqr)) < 1e-12:
            raise ValueError("rows (u, q, r) of M^-1 B are singular: surge/pitch/yaw not actuated")
        object.__setattr__(self, "M", _as_tuple(mass))
        object.__setattr__(self, "M_inv", _as_tuple(mass_inv))
        object.__setattr__(self, "A_uqr", _as_tuple(a_uqr))
        object.__setattr__(self, "A_uqr_inv", _as_tuple(np.linalg.inv(a_uqr)))

    def forces(self, u: float, v: float, w: float, q: float, r: float, theta: float) -> Vec5:
        """F(nu, theta) = -(C(nu) nu + D(nu) nu + g(eta)) of (3.2): all but the control forces.

        ``theta`` is the pitch angle relative to the NED frame (hydrostatics).
        """
        m = self.m
        st = math.sin(theta)
        ct = math.cos(theta)
        wb = self.W - self.B
        uw = u * w
        uq = u * q
        vr = v * r
        wq = w * q
        f_u = (
            m * (vr - wq)
            + self.X_uu * u * abs(u)
            + self.X_wq * wq
            + self.X_qq * q * q
            + self.X_vr * vr
            + self.X_rr * r * r
            - wb * st
        )
        f_v = (
            -m * u * r
            - m * self.zg * q * r
            + self.Y_vv * v * abs(v)
            + self.Y_rr * r * abs(r)
            + self.Y_uv * u * v
            + self.Y_ur * u * r
        )
        f_w = (
            m * uq
            + m * self.zg * q * q
            + self.Z_ww * w * abs(w)
            + self.Z_qq * q * abs(q)
            + self.Z_uw * uw
            + self.Z_uq * uq
            + wb * ct
        )
        f_q = (
            m * self.zg * (vr - wq)
            + self.M_ww * w * abs(w)
            + self.M_qq * q * abs(q)
            + self.M_uw * uw
            + self.M_uq * uq
            - self.zg * self.W * st
        )
        f_r = (
            self.N_vv * v * abs(v) + self.N_rr * r * abs(r) + self.N_uv * u * v + self.N_ur * u * r
        )
        return f_u, f_v, f_w, f_q, f_r

    def f(self, u: float, v: float, w: float, q: float, r: float, theta: float) -> Vec5:
        """f(nu, eta) = M^-1 F(nu, theta) of (3.4): the acceleration with zero control input.

        Returns (f_u, f_v, f_w, f_q, f_r). ``theta`` is the pitch angle relative to NED.
        """
        return _mat5_vec(self.M_inv, self.forces(u, v, w, q, r, theta))

    def control_matrix(self, u: float) -> Matrix:
        """B(u) of (3.2): 5x3 map from (T [N], delta_s [rad], delta_r [rad]) to generalized forces.

        Fin forces and moments scale with u^2 (Prestero's Y_uudr, Z_uuds, M_uuds, N_uudr).
        """
        uu = u * u
        return (
            (1.0, 0.0, 0.0),
            (0.0, 0.0, self.Y_uudr * uu),
            (0.0, self.Z_uuds * uu, 0.0),
            (0.0, self.M_uuds * uu, 0.0),
            (0.0, 0.0, self.N_uudr * uu),
        )

    def tau_bar(self, u: float, thrust: float, delta_s: float, delta_r: float) -> Vec5:
        """tau_bar = M^-1 B(u) tau of (3.4) for physical inputs (T, delta_s, delta_r)."""
        uu = u * u
        force = (
            thrust,
            self.Y_uudr * uu * delta_r,
            self.Z_uuds * uu * delta_s,
            self.M_uuds * uu * delta_s,
            self.N_uudr * uu * delta_r,
        )
        return _mat5_vec(self.M_inv, force)

    def c_w_u_max(self) -> float:
        """Estimate of C_w U_max in assumption (3.5), |w| <= C_w U_max |q| (metres).

        From the steady, linearized heave equation the quadratic terms dropped:
        0 = Z_uw u w + (m + Z_uq) u q + Z_uuds u^2 delta_s. The ratio |w/q| does not depend on u.
        Two cases bound it: fins neutral, |w/q| = |(m + Z_uq)/Z_uw|; and fins trimming the pitch
        moment (0 = M_uw u w + M_uq u q + M_uuds u^2 delta_s) so the fin's heave force adds in.
        The larger ratio is returned, so the check U_max < Delta/C_w of Theorem 3.3, i.e.
        ``c_w_u_max() < Delta``, is conservative.
        """
        return _steady_ratio(
            self.Z_uw, self.m + self.Z_uq, self.Z_uuds, self.M_uw, self.M_uq, self.M_uuds
        )

    def c_v_u_max(self) -> float:
        """Estimate of C_v U_max in assumption (3.5), |v| <= C_v U_max |r| (metres).

        Same construction as :meth:`c_w_u_max` from the steady sway equation
        0 = Y_uv u v + (Y_ur - m) u r + Y_uudr u^2 delta_r and the yaw trim
        0 = N_uv u v + N_ur u r + N_uudr u^2 delta_r. Theorem 3.4 needs ``c_v_u_max() < Delta``.
        """
        return _steady_ratio(
            self.Y_uv, self.Y_ur - self.m, self.Y_uudr, self.N_uv, self.N_ur, self.N_uudr
        )

    def satisfies_los_condition(self, delta: float) -> bool:
        """Theorem 3.4's U_max < min(Delta/C_w, Delta/C_v) for the lookahead ``delta`` (m)."""
        return max(self.c_w_u_max(), self.c_v_u_max()) < delta

    def los_condition_problem(self, delta: float) -> str | None:
        """Why the lookahead ``delta`` (m) breaks Theorem 3.4's condition ("<delta> m breaks
        ...", for the caller to prefix with the quantity's name), or None."""
        if self.satisfies_los_condition(delta):
            return None
        need = max(self.c_w_u_max(), self.c_v_u_max())
        return (f"{delta:g} m breaks U_max < Delta/C of Theorem 3.4 (needs > "
                f"{need:.2f} m)")

    def min_turn_radius(self, margin: float = 2.0) -> float:
        """The tightest radius (m) the vehicle should be asked to fly (scenario.turns):
        ``margin`` times the steady turn at full rudder of the linearized sway/yaw balance
        0 = Y_uv u v + (Y_ur - m) u r + Y_uudr u^2 delta_r and
        0 = N_uv u v + N_ur u r + N_uudr u^2 delta_r (the radius u / r does not depend on u;
        11.7 m for REMUS with the default margin, which leaves the yaw loop rudder to correct
        errors with)."""
        a11, a12 = self.Y_uv, self.Y_ur - self.m
        a21, a22 = self.N_uv, self.N_ur
        b1, b2 = -self.Y_uudr * self.DELTA_MAX, -self.N_uudr * self.DELTA_MAX
        r_per_u = (a11 * b2 - a21 * b1) / (a11 * a22 - a12 * a21)
        return margin / abs(r_per_u)


def _steady_ratio(
    lin_vel: float,
    lin_rate: float,
    fin_force: float,
    mom_vel: float,
    mom_rate: float,
    fin_moment: float,
) -> float:
    """max |velocity/rate| of a steady sway/heave balance, fins neutral or trimming the moment."""
    neutral = abs(lin_rate / lin_vel)
    # Eliminate the fin angle with the moment balance, then solve the force balance.
    k = fin_force / fin_moment
    denom = lin_vel - k * mom_vel
    trimmed = abs((lin_rate - k * mom_rate) / denom) if denom != 0.0 else math.inf
    return max(neutral, trimmed)


def _as_tuple(a: np.ndarray) -> Matrix:
    return tuple(tuple(float(x) for x in row) for row in a)


def _mat5_vec(a: Matrix, x: Vec5) -> Vec5:
    """5x5 matrix times 5-vector in plain floats (faster than numpy at this size)."""
    x0, x1, x2, x3, x4 = x
    r0, r1, r2, r3, r4 = a
    return (
        r0[0] * x0 + r0[1] * x1 + r0[2] * x2 + r0[3] * x3 + r0[4] * x4,
        r1[0] * x0 + r1[1] * x1 + r1[2] * x2 + r1[3] * x3 + r1[4] * x4,
        r2[0] * x0 + r2[1] * x1 + r2[2] * x2 + r2[3] * x3 + r2[4] * x4,
        r3[0] * x0 + r3[1] * x1 + r3[2] * x2 + r3[3] * x3 + r3[4] * x4,
        r4[0] * x0 + r4[1] * x1 + r4[2] * x2 + r4[3] * x3 + r4[4] * x4,
    )


def _mass_matrix(p: NominalModel) -> np.ndarray:
    """M of (3.2): rigid body plus added mass, 5-DOF (u, v, w, q, r)."""
    return np.array(
        [
            [p.m - p.X_udot, 0.0, 0.0, p.m * p.zg, 0.0],
            [0.0, p.m - p.Y_vdot, 0.0, 0.0, -p.Y_rdot],
            [0.0, 0.0, p.m - p.Z_wdot, -p.Z_qdot, 0.0],
            [p.m * p.zg, 0.0, -p.M_wdot, p.Iyy - p.M_qdot, 0.0],
            [0.0, -p.N_vdot, 0.0, 0.0, p.Izz - p.N_rdot],
        ]
    )


def _symmetric_mass(p: NominalModel) -> np.ndarray:
    m = _mass_matrix(p)
    return 0.5 * (m + m.T)

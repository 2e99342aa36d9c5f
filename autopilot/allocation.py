"""Allocation of the control accelerations (tau_bar_u, tau_bar_q, tau_bar_r) to actuator commands.

The paper designs for tau_bar = M^-1 B tau (3.4) and assumes the rows (u, q, r) of M^-1 B are
invertible. Here the nominal model's B(u) (NominalModel.control_matrix) gives

    [tau_bar_u, tau_bar_q, tau_bar_r]^T = A_uqr diag(1, u_f^2, u_f^2) [T, delta_s, delta_r]^T

with A_uqr the rows (u, q, r) of M^-1 B at unit speed, precomputed (and inverted) once by the
model, so a call is a 3x3 product in plain floats. The fins' authority vanishes as u -> 0;
``u_f = max(|u|, U_FLOOR)`` keeps the solve well-conditioned at low speed (below U_FLOOR the
fins are commanded as if the vehicle moved at U_FLOOR, i.e. less deflection than the exact
inverse, which saturates anyway there). |u| rather than u because the fin forces scale with u^2.

Normalization (design notes table, HIL_ACTUATOR_CONTROLS group 0):
    pitch  = -delta_s / DELTA_MAX   (+1: max nose-up, delta_s = -DELTA_MAX)
    yaw    = -delta_r / DELTA_MAX   (+1: max nose-right, delta_r = -DELTA_MAX)
    thrust =  T / T_MAX
Each is clipped to [-1, 1] independently and its ``saturated`` flag set. A saturated channel
delivers less than the requested tau_bar, so its error decays at the rate the actuator limit
allows instead of at k_q / k_r (or k_u); the laws have no integrators, so there is no windup and
the exponential decay resumes as soon as the command re-enters [-1, 1]. The sway/heave
accelerations tau_bar_v, tau_bar_w that the fins also produce are not zero for REMUS (the paper
assumes they vanish); they act on v, w, which the laws treat through the measured accelerations.
"""

from __future__ import annotations

from dataclasses import dataclass

from laws.nominal_model import NominalModel

#: Speed floor (m/s) for the fins' u^2 authority in the allocation (see module docstring).
U_FLOOR = 0.3


@dataclass(slots=True)
class ActuatorCommand:
    """Normalized commands in [-1, 1] (design notes table) and which ones were clipped.

    ``saturated`` = (pitch, yaw, thrust). ``delta_s``, ``delta_r`` (rad) and ``thrust_n`` (N)
    are the unclipped physical values the allocation asked for (diagnostics).
    """

    pitch: float
    yaw: float
    thrust: float
    saturated: tuple[bool, bool, bool]
    delta_s: float
    delta_r: float
    thrust_n: float

    def physical(self, model: NominalModel) -> tuple[float, float, float]:
        """The commanded physical actuators after clipping: (T [N], delta_s [rad], delta_r
        [rad]), the inverse of the normalization (what the vehicle's current observer, autopilot.
        current_observer, knows it applied)."""
        return (self.thrust * model.T_MAX, -self.pitch * model.DELTA_MAX,
                -self.yaw * model.DELTA_MAX)


def allocate(
    tau_bar_u: float,
    tau_bar_q: float,
    tau_bar_r: float,
    u: float,
    v: float,
    w: float,
    q: float,
    r: float,
    model: NominalModel,
    u_floor: float = U_FLOOR,
) -> ActuatorCommand:
    """Solve rows (u, q, r) of M^-1 B(u) tau = tau_bar for tau = (T, delta_s, delta_r).

    ``v, w, q, r`` are accepted for a B that depends on them (e.g. angle-of-attack effects on the
    fins); Prestero's B(u) of NominalModel depends on u only, so they are unused.
    """
    (a00, a01, a02), (a10, a11, a12), (a20, a21, a22) = model.A_uqr_inv
    thrust_n = a00 * tau_bar_u + a01 * tau_bar_q + a02 * tau_bar_r
    au = abs(u)
    uf = au if au > u_floor else u_floor
    inv_uu = 1.0 / (uf * uf)
    delta_s = (a10 * tau_bar_u + a11 * tau_bar_q + a12 * tau_bar_r) * inv_uu
    delta_r = (a20 * tau_bar_u + a21 * tau_bar_q + a22 * tau_bar_r) * inv_uu
    pitch, sat_p = _clip(-delta_s / model.DELTA_MAX)
    yaw, sat_y = _clip(-delta_r / model.DELTA_MAX)
    thrust, sat_t = _clip(thrust_n / model.T_MAX)
    return ActuatorCommand(pitch, yaw, thrust, (sat_p, sat_y, sat_t), delta_s, delta_r, thrust_n)


def _clip(x: float) -> tuple[float, bool]:
    if x > 1.0:
        return 1.0, True
    if x < -1.0:
        return -1.0, True
    if x != x:  # NaN from a degenerate input: command nothing rather than propagate it
        return 0.0, True
    return x, False

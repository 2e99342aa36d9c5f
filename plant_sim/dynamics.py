"""6-DOF rigid-body + hydrodynamics of a fleet of REMUS-class AUVs, compiled with numba.

Model (Prestero 2001, see plant_sim.remus100 for the coefficients):

* kinematics, full ZYX Euler angles (Prestero eqs. 3.1-3.5; the paper's 5-DOF (3.3) is the
  phi = 0 case):  p_dot = R(phi, theta, psi) [u v w]^T and
  phi_dot = p + (q sin(phi) + r cos(phi)) tan(theta), theta_dot = q cos(phi) - r sin(phi),
  psi_dot = (q sin(phi) + r cos(phi)) / cos(theta);
* rigid body with the CG z_g below the origin at the CB (Prestero eq. 3.9, x_g = y_g = 0);
* external forces (Prestero eq. 4.49): hydrostatics (4.3), quadratic axial and crossflow drag,
  rolling resistance, added mass and its Coriolis cross-terms (4.22)-(4.26), body lift and Munk
  moment, fin lift, propeller thrust T and torque K_prop * T / X_prop. As in Prestero, the roll
  equation carries no added-mass Coriolis terms (Table C.7 lists them all as zero);
* constant ocean current v_c (NED): every hydrodynamic term uses the water-relative velocity
  nu_r = nu - [R^T v_c; 0]; the rigid-body terms use nu over ground (the relative-velocity
  formulation of Fossen, Handbook of Marine Craft Hydrodynamics and Motion Control, 2011).
  The added-mass inertia acts on nu_r_dot = nu_dot + [omega x R^T v_c; 0], and the extra
  omega x R^T v_c part is moved to the right-hand side;
* actuators: first-order lags of the actual thrust T and fin angles delta_s, delta_r toward
  the commanded physical values, which are first clipped to +-T_max, +-delta_max.

Deviation from Prestero: the fin lift uses u_r|u_r| instead of u^2 (identical for u >= 0; it keeps
the sign of the lift right when the vehicle moves backwards).

State per vehicle (STATE_SIZE = 15 floats):
    [x, y, z, phi, theta, psi, u, v, w, p, q, r, T, delta_s, delta_r]
NED position (m), ZYX Euler angles (rad), body velocities over ground (m/s), body rates (rad/s),
actual thrust (N), actual stern-plane and rudder angles (rad).
Command per vehicle (CMD_SIZE = 3): commanded physical [T, delta_s, delta_r] (N, rad, rad).

Integration: classic fixed-step RK4 with the command held over the step (zero-order hold). The
step h = dt / substeps must stay below the RK4 stability limit 2.78 tau for the fastest actuator
(0.139 s for tau_delta = 0.05 s); step_fleet refuses h > 2 tau_delta.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from plant_sim.remus100 import (
    N_PARAMS,
    P_B,
    P_DELTA_MAX,
    P_G,
    P_INV_TAU_DELTA,
    P_INV_TAU_T,
    P_IXX,
    P_IYY,
    P_IZZ,
    P_K_PP,
    P_K_PROP_PER_N,
    P_LAYOUT,
    P_M,
    P_M_QQ,
    P_M_RP,
    P_M_UQ,
    P_M_UUDS,
    P_M_UW,
    P_M_VP,
    P_M_WDOT,
    P_M_WW,
    P_MINV_UWQ,
    P_MINV_VPR,
    P_N_PQ,
    P_N_RR,
    P_N_UR,
    P_N_UUDR,
    P_N_UV,
    P_N_VDOT,
    P_N_VV,
    P_N_WP,
    P_T_MAX,
    P_W,
    P_X_QQ,
    P_X_RR,
    P_X_UDOT,
    P_X_UU,
    P_X_VR,
    P_X_WQ,
    P_Y_PQ,
    P_Y_RR,
    P_Y_UR,
    P_Y_UUDR,
    P_Y_UV,
    P_Y_VDOT,
    P_Y_VV,
    P_Y_WP,
    P_Z_QQ,
    P_Z_RP,
    P_Z_UQ,
    P_Z_UUDS,
    P_Z_UW,
    P_Z_VP,
    P_Z_WDOT,
    P_Z_WW,
    P_ZG,
    PARAM_LAYOUT_VERSION,
)
from plant_sim.sensors import euler_to_quaternion

STATE_SIZE = 15
(
    IX, IY, IZ, IPHI, ITHETA, IPSI, IU, IV, IW, IP, IQ, IR, IT, IDELTA_S, IDELTA_R,
) = range(STATE_SIZE)

CMD_SIZE = 3
CMD_T, CMD_DELTA_S, CMD_DELTA_R = range(CMD_SIZE)


@njit(cache=True)
def _check_params(params: np.ndarray) -> None:
    # Guards against a numba cache compiled with another parameter layout (see remus100.py).
    if params.shape[0] != N_PARAMS or params[P_LAYOUT] != PARAM_LAYOUT_VERSION:
        raise ValueError("params: wrong layout; build it with remus100.params_to_array "
                         "(or clear stale numba caches in plant_sim/__pycache__)")


@njit(cache=True)
def _clip(value: float, limit: float) -> float:
    return min(max(value, -limit), limit)


@njit(cache=True)
def _deriv(x: np.ndarray, cmd_T: float, cmd_ds: float, cmd_dr: float, P: np.ndarray,
           vc_n: float, vc_e: float, vc_d: float, out: np.ndarray) -> None:
    """Time derivative of one vehicle's state ``x`` into ``out`` (both length STATE_SIZE)."""
    phi, theta, psi = x[IPHI], x[ITHETA], x[IPSI]
    u, v, w = x[IU], x[IV], x[IW]
    p, q, r = x[IP], x[IQ], x[IR]
    thrust, delta_s, delta_r = x[IT], x[IDELTA_S], x[IDELTA_R]

    cphi, sphi = math.cos(phi), math.sin(phi)
    cth, sth = math.cos(theta), math.sin(theta)
    cpsi, spsi = math.cos(psi), math.sin(psi)

    # Rotation body -> NED, ZYX (Prestero eq. 3.2).
    r00 = cpsi * cth
    r01 = cpsi * sth * sphi - spsi * cphi
    r02 = cpsi * sth * cphi + spsi * sphi
    r10 = spsi * cth
    r11 = spsi * sth * sphi + cpsi * cphi
    r12 = spsi * sth * cphi - cpsi * sphi
    r20 = -sth
    r21 = cth * sphi
    r22 = cth * cphi

    out[IX] = r00 * u + r01 * v + r02 * w
    out[IY] = r10 * u + r11 * v + r12 * w
    out[IZ] = r20 * u + r21 * v + r22 * w
    qs_rc = q * sphi + r * cphi
    out[IPHI] = p + qs_rc * sth / cth
    out[ITHETA] = q * cphi - r * sphi
    out[IPSI] = qs_rc / cth

    # Current in body axes and its rate of change seen from the rotating body frame.
    uc = r00 * vc_n + r10 * vc_e + r20 * vc_d
    vc = r01 * vc_n + r11 * vc_e + r21 * vc_d
    wc = r02 * vc_n + r12 * vc_e + r22 * vc_d
    acx = q * wc - r * vc
    acy = r * uc - p * wc
    acz = p * vc - q * uc
    ur = u - uc
    vr = v - vc
    wr = w - wc
    uur = ur * abs(ur)

    m = P[P_M]
    mzg = m * P[P_ZG]
    w_minus_b = P[P_W] - P[P_B]
    zg_w = P[P_ZG] * P[P_W]

    # Right-hand sides of eq. (3.9) after moving the acceleration terms of (3.9) and (4.49) to
    # the left: external forces (4.49) minus the rigid-body Coriolis/centripetal terms of (3.9).
    f_x = (-w_minus_b * sth
           + P[P_X_UU] * uur + P[P_X_WQ] * wr * q + P[P_X_QQ] * q * q
           + P[P_X_VR] * vr * r + P[P_X_RR] * r * r + thrust
           + P[P_X_UDOT] * acx
           + m * (v * r - w * q) - mzg * p * r)
    f_y = (w_minus_b * cth * sphi
           + P[P_Y_VV] * vr * abs(vr) + P[P_Y_RR] * r * abs(r) + P[P_Y_UV] * ur * vr
           + P[P_Y_UR] * ur * r + P[P_Y_WP] * wr * p + P[P_Y_PQ] * p * q
           + P[P_Y_UUDR] * uur * delta_r
           + P[P_Y_VDOT] * acy
           + m * (w * p - u * r) - mzg * q * r)
    f_z = (w_minus_b * cth * cphi
           + P[P_Z_WW] * wr * abs(wr) + P[P_Z_QQ] * q * abs(q) + P[P_Z_UW] * ur * wr
           + P[P_Z_UQ] * ur * q + P[P_Z_VP] * vr * p + P[P_Z_RP] * r * p
           + P[P_Z_UUDS] * uur * delta_s
           + P[P_Z_WDOT] * acz
           + m * (u * q - v * p) + mzg * (p * p + q * q))
    f_k = (-zg_w * cth * sphi
           + P[P_K_PP] * p * abs(p) + P[P_K_PROP_PER_N] * thrust
           - (P[P_IZZ] - P[P_IYY]) * q * r + mzg * (u * r - w * p))
    f_m = (-zg_w * sth
           + P[P_M_WW] * wr * abs(wr) + P[P_M_QQ] * q * abs(q) + P[P_M_UW] * ur * wr
           + P[P_M_UQ] * ur * q + P[P_M_VP] * vr * p + P[P_M_RP] * r * p
           + P[P_M_UUDS] * uur * delta_s
           + P[P_M_WDOT] * acz
           - (P[P_IXX] - P[P_IZZ]) * r * p - mzg * (w * q - v * r))
    f_n = (P[P_N_VV] * vr * abs(vr) + P[P_N_RR] * r * abs(r) + P[P_N_UV] * ur * vr
           + P[P_N_UR] * ur * r + P[P_N_WP] * wr * p + P[P_N_PQ] * p * q
           + P[P_N_UUDR] * uur * delta_r
           + P[P_N_VDOT] * acy
           - (P[P_IYY] - P[P_IXX]) * p * q)

    a = P_MINV_UWQ
    out[IU] = P[a] * f_x + P[a + 1] * f_z + P[a + 2] * f_m
    out[IW] = P[a + 3] * f_x + P[a + 4] * f_z + P[a + 5] * f_m
    out[IQ] = P[a + 6] * f_x + P[a + 7] * f_z + P[a + 8] * f_m
    b = P_MINV_VPR
    out[IV] = P[b] * f_y + P[b + 1] * f_k + P[b + 2] * f_n
    out[IP] = P[b + 3] * f_y + P[b + 4] * f_k + P[b + 5] * f_n
    out[IR] = P[b + 6] * f_y + P[b + 7] * f_k + P[b + 8] * f_n

    delta_max = P[P_DELTA_MAX]
    out[IT] = (_clip(cmd_T, P[P_T_MAX]) - thrust) * P[P_INV_TAU_T]
    out[IDELTA_S] = (_clip(cmd_ds, delta_max) - delta_s) * P[P_INV_TAU_DELTA]
    out[IDELTA_R] = (_clip(cmd_dr, delta_max) - delta_r) * P[P_INV_TAU_DELTA]


@njit(cache=True)
def _check_fleet(states: np.ndarray, cmd: np.ndarray, params: np.ndarray,
                 current_ned: np.ndarray) -> None:
    _check_params(params)
    if states.ndim != 2 or states.shape[1] != STATE_SIZE:
        raise ValueError("states must have shape (N, 15)")
    if cmd.shape[0] != states.shape[0] or cmd.shape[1] != CMD_SIZE:
        raise ValueError("cmd must have shape (N, 3)")
    if current_ned.shape[0] != 3:
        raise ValueError("current_ned must have shape (3,)")


@njit(cache=True)
def step_fleet(states: np.ndarray, cmd: np.ndarray, dt: float, params: np.ndarray,
               current_ned: np.ndarray, substeps: int = 1) -> None:
    """Advance every vehicle by ``dt`` seconds in place, classic RK4 with ``substeps`` steps.

    states: (N, 15) float64, C-contiguous, modified in place; cmd: (N, 3) float64 commanded
    physical [T, delta_s, delta_r], held constant over dt (clipped to the limits inside);
    params: remus100.params_to_array(...); current_ned: (3,) constant current, NED m/s.
    """
    _check_fleet(states, cmd, params, current_ned)
    if substeps < 1 or not dt > 0.0:
        raise ValueError("dt must be > 0 and substeps >= 1")
    h = dt / substeps
    if h > 2.0 / params[P_INV_TAU_DELTA] or h > 2.0 / params[P_INV_TAU_T]:
        raise ValueError("RK4 step dt/substeps too long for the actuator time constants")
    vc_n, vc_e, vc_d = current_ned[0], current_ned[1], current_ned[2]
    k1 = np.empty(STATE_SIZE)
    k2 = np.empty(STATE_SIZE)
    k3 = np.empty(STATE_SIZE)
    k4 = np.empty(STATE_SIZE)
    tmp = np.empty(STATE_SIZE)
    half = 0.5 * h
    sixth = h / 6.0
    for i in range(states.shape[0]):
        x = states[i]
        c_t, c_ds, c_dr = cmd[i, 0], cmd[i, 1], cmd[i, 2]
        for _ in range(substeps):
            _deriv(x, c_t, c_ds, c_dr, params, vc_n, vc_e, vc_d, k1)
            for j in range(STATE_SIZE):
                tmp[j] = x[j] + half * k1[j]
            _deriv(tmp, c_t, c_ds, c_dr, params, vc_n, vc_e, vc_d, k2)
            for j in range(STATE_SIZE):
                tmp[j] = x[j] + half * k2[j]
            _deriv(tmp, c_t, c_ds, c_dr, params, vc_n, vc_e, vc_d, k3)
            for j in range(STATE_SIZE):
                tmp[j] = x[j] + h * k3[j]
            _deriv(tmp, c_t, c_ds, c_dr, params, vc_n, vc_e, vc_d, k4)
            for j in range(STATE_SIZE):
                x[j] += sixth * (k1[j] + 2.0 * (k2[j] + k3[j]) + k4[j])


@njit(cache=True)
def specific_force(states: np.ndarray, cmd: np.ndarray, params: np.ndarray,
                   current_ned: np.ndarray) -> np.ndarray:
    """Accelerometer reading at the origin (CB) in body axes, (N, 3) m/s^2.

    f = v_dot + omega x v - R^T [0, 0, g], with v = [u, v, w] over ground and v_dot from the same
    derivative the integrator uses. The accelerations depend on the actual actuator states held
    in ``states``, not on ``cmd`` (the lags sit between them); cmd is taken for symmetry with
    step_fleet and only validated. At rest and level this reads (0, 0, -g).
    """
    _check_fleet(states, cmd, params, current_ned)
    n = states.shape[0]
    f = np.empty((n, 3))
    d = np.empty(STATE_SIZE)
    g = params[P_G]
    for i in range(n):
        x = states[i]
        _deriv(x, cmd[i, 0], cmd[i, 1], cmd[i, 2], params,
               current_ned[0], current_ned[1], current_ned[2], d)
        u, v, w = x[IU], x[IV], x[IW]
        p, q, r = x[IP], x[IQ], x[IR]
        cphi, sphi = math.cos(x[IPHI]), math.sin(x[IPHI])
        cth, sth = math.cos(x[ITHETA]), math.sin(x[ITHETA])
        f[i, 0] = d[IU] + (q * w - r * v) + g * sth
        f[i, 1] = d[IV] + (r * u - p * w) - g * cth * sphi
        f[i, 2] = d[IW] + (p * v - q * u) - g * cth * cphi
    return f


NAV_SIZE = 16
"""navigation_rows columns, comms.hil.SensorSample.from_row's order: x y z | q_w q_x q_y q_z |
u v w | p q r | f_x f_y f_z."""


@njit(cache=True)
def navigation_rows(states: np.ndarray, cmd: np.ndarray, params: np.ndarray,
                    current_ned: np.ndarray) -> np.ndarray:
    """The ideal navigation solution of every vehicle, (N, NAV_SIZE): NED position, the
    body->NED attitude quaternion of the ZYX Euler angles (plant_sim.sensors.euler_to_quaternion:
    the convention of MAVLink ODOMETRY.q), body velocity over ground, body rates and the
    specific force of :func:`specific_force`.

    One compiled call for the whole fleet: the plant sends these every control period, and
    building them in Python from (N, 3) slices cost more than the integration.
    """
    f = specific_force(states, cmd, params, current_ned)
    n = states.shape[0]
    out = np.empty((n, NAV_SIZE))
    for i in range(n):
        x = states[i]
        qw, qx, qy, qz = euler_to_quaternion(x[IPHI], x[ITHETA], x[IPSI])
        out[i, 0], out[i, 1], out[i, 2] = x[IX], x[IY], x[IZ]
        out[i, 3], out[i, 4], out[i, 5], out[i, 6] = qw, qx, qy, qz
        out[i, 7], out[i, 8], out[i, 9] = x[IU], x[IV], x[IW]
        out[i, 10], out[i, 11], out[i, 12] = x[IP], x[IQ], x[IR]
        out[i, 13], out[i, 14], out[i, 15] = f[i, 0], f[i, 1], f[i, 2]
    return out


@njit(cache=True)
def derivative(state: np.ndarray, cmd: np.ndarray, params: np.ndarray,
               current_ned: np.ndarray) -> np.ndarray:
    """State derivative of a single vehicle (state (15,), cmd (3,)) -> new (15,) array."""
    _check_params(params)
    if state.shape[0] != STATE_SIZE or cmd.shape[0] != CMD_SIZE or current_ned.shape[0] != 3:
        raise ValueError("state must be (15,), cmd (3,), current_ned (3,)")
    out = np.empty(STATE_SIZE)
    _deriv(state, cmd[0], cmd[1], cmd[2], params,
           current_ned[0], current_ned[1], current_ned[2], out)
    return out

"""Cross-track control laws of one AUV (paper Section 3.4): surge (3.17), pitch (3.19)/(3.22),
yaw (3.37)/(3.40), with LOS guidance (3.16).

All angles and errors are relative to the active path frame (geometry.path); ``theta_ned`` is the
pitch relative to NED, used only for the restoring terms inside f of (3.4). The laws output the
control accelerations tau_bar = (tau_bar_u, tau_bar_q, tau_bar_r); autopilot.allocation maps them
to actuator commands.

The time derivatives q_d_dot and r_d_dot of the virtual controls are computed analytically by the
chain rule of (3.19) and (3.37) with the kinematics (3.3d), (3.3e), the measured body-axis
accelerations (u_dot, v_dot, w_dot) and the rates (q, r), as the paper prescribes after (3.23)
("requires the measurement of u_dot and w_dot"). With them, the closed loop of the design model
is exactly (3.17)'s u_tilde' = -k_u u_tilde, (3.20), (3.23), (3.38), (3.41).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from geometry.rotations import wrap_pi
from laws.guidance import los_pitch, los_yaw
from laws.nominal_model import NominalModel, Vec5


@dataclass(frozen=True, slots=True)
class CrossTrackGains:
    """Gains of (3.17), (3.19), (3.22), (3.37), (3.40) and the LOS lookahead Delta of (3.16).

    No defaults here: the autopilot builds them from its parameters
    (autopilot.params.cross_track_gains), whose defaults are scenario.defaults'.
    """

    k_u: float
    k_theta: float
    k_q: float
    k_psi: float
    k_r: float
    delta: float

    def __post_init__(self) -> None:
        for name in ("k_u", "k_theta", "k_q", "k_psi", "k_r", "delta"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"CrossTrackGains.{name} must be finite and > 0, got {value!r}")


@dataclass(slots=True)
class PathRelative:
    """Vehicle state as the laws see it.

    e_y, e_z: cross-track errors (3.14) (m); theta, psi: attitude relative to the path frame
    (rad); u, v, w (m/s), q, r (rad/s): body velocities and rates; u_dot, v_dot, w_dot: measured
    body-axis accelerations (m/s^2); theta_ned: pitch relative to NED (rad).
    """

    e_y: float
    e_z: float
    theta: float
    psi: float
    u: float
    v: float
    w: float
    q: float
    r: float
    u_dot: float
    v_dot: float
    w_dot: float
    theta_ned: float


@dataclass(slots=True)  # built every control step (a slots dataclass: cheaper than a NamedTuple)
class PitchReference:
    """LOS pitch reference and virtual pitch-rate control (3.16), (3.19) with its derivative.

    theta_los (rad), theta_los_dot (rad/s), theta_tilde = theta - theta_los (rad), q_d (rad/s),
    q_d_dot (rad/s^2), e_z_dot (m/s)."""

    theta_los: float
    theta_los_dot: float
    theta_tilde: float
    q_d: float
    q_d_dot: float
    e_z_dot: float


@dataclass(slots=True)  # built every control step (a slots dataclass: cheaper than a NamedTuple)
class YawReference:
    """LOS yaw reference and virtual yaw-rate control (3.16), (3.37) with its derivative.

    psi_los (rad), psi_los_dot (rad/s), psi_tilde = psi - psi_los wrapped (rad), r_d (rad/s),
    r_d_dot (rad/s^2), e_y_dot (m/s)."""

    psi_los: float
    psi_los_dot: float
    psi_tilde: float
    r_d: float
    r_d_dot: float
    e_y_dot: float


@dataclass(slots=True)
class CrossTrackOutput:
    """Control accelerations and the internal signals of the laws (diagnostics, tests).

    tau_bar_u (m/s^2), tau_bar_q and tau_bar_r (rad/s^2); angles in rad, rates in rad/s, their
    derivatives in rad/s^2; u_tilde (m/s); e_y_dot, e_z_dot (m/s); f: f of (3.4) (surge, sway,
    heave in m/s^2; pitch, yaw in rad/s^2)."""

    tau_bar_u: float
    tau_bar_q: float
    tau_bar_r: float
    theta_los: float
    psi_los: float
    q_d: float
    r_d: float
    theta_tilde: float
    psi_tilde: float
    u_tilde: float
    q_tilde: float
    r_tilde: float
    q_d_dot: float
    r_d_dot: float
    theta_los_dot: float
    psi_los_dot: float
    e_y_dot: float
    e_z_dot: float
    f: Vec5


def surge_law(f_u: float, u: float, u_c: float, u_c_dot: float, k_u: float) -> float:
    """Surge control (3.17): tau_bar_u = -f_u + u_c_dot - k_u (u - u_c), in m/s^2.

    ``f_u`` (m/s^2): the surge entry of f of (3.4); ``u``, ``u_c`` (m/s): surge speed and its
    command; ``u_c_dot`` (m/s^2); ``k_u`` (1/s). Gives u_tilde' = -k_u u_tilde, u_tilde = u - u_c.
    """
    return -f_u + u_c_dot - k_u * (u - u_c)


def pitch_reference(
    e_z: float,
    theta: float,
    u: float,
    w: float,
    q: float,
    u_dot: float,
    w_dot: float,
    k_theta: float,
    delta: float,
    sigma: float = 0.0,
    c: float = 0.0,
) -> PitchReference:
    """theta_los (3.16), q_d (3.19) and q_d_dot by the chain rule; with ``sigma`` > 0 the
    integral LOS angle theta_d = atan((e_z + c) / Delta) of laws.ilos (ILOS-3),
    c = sigma z_int.

    With s = e_z + c, a = Delta / (s^2 + Delta^2), e_z_dot = -u sin(theta) + w cos(theta) (3.15):
        q_d     = a s_dot - k_theta theta_tilde                                     (3.19)
        q_d_dot = a_dot s_dot + a s_ddot - k_theta (q - a s_dot)
        a_dot   = -2 s s_dot a / (s^2 + Delta^2)
        e_z_ddot = -u_dot sin(theta) + w_dot cos(theta) - q (u cos(theta) + w sin(theta))
        s_dot = e_z_dot + c_dot, c_dot = sigma a e_z (ILOS-4),
        c_ddot = sigma (a_dot e_z + a e_z_dot)
    using theta_dot = q (3.3d). sigma = c = 0 is the paper's law, bit for bit.

    Units: ``e_z`` (m, (3.14)); ``theta`` (rad, relative to the path frame); ``u``, ``w`` (m/s);
    ``q`` (rad/s); ``u_dot``, ``w_dot`` (m/s^2, measured body-axis accelerations); ``k_theta``
    (1/s); ``delta`` (m); ``sigma`` (m/s); ``c`` (m).
    """
    st = math.sin(theta)
    ct = math.cos(theta)
    e_z_dot = -u * st + w * ct
    s = e_z + c
    den = s * s + delta * delta
    a = delta / den
    s_dot = e_z_dot + sigma * a * e_z
    theta_los = los_pitch(s, delta)
    theta_los_dot = a * s_dot
    theta_tilde = theta - theta_los
    q_d = theta_los_dot - k_theta * theta_tilde
    e_z_ddot = -u_dot * st + w_dot * ct - q * (u * ct + w * st)
    a_dot = -2.0 * s * s_dot * a / den
    s_ddot = e_z_ddot + sigma * (a_dot * e_z + a * e_z_dot)
    theta_los_ddot = a_dot * s_dot + a * s_ddot
    q_d_dot = theta_los_ddot - k_theta * (q - theta_los_dot)
    return PitchReference(theta_los, theta_los_dot, theta_tilde, q_d, q_d_dot, e_z_dot)


def pitch_law(f_q: float, q: float, q_d: float, q_d_dot: float, k_q: float) -> float:
    """Pitch control (3.22): tau_bar_q = q_d_dot - f_q - k_q (q - q_d); gives (3.23).

    ``f_q`` (rad/s^2); ``q``, ``q_d`` (rad/s); ``q_d_dot`` (rad/s^2); ``k_q`` (1/s); -> rad/s^2.
    """
    return q_d_dot - f_q - k_q * (q - q_d)


def yaw_reference(
    e_y: float,
    theta: float,
    psi: float,
    u: float,
    v: float,
    w: float,
    q: float,
    r: float,
    u_dot: float,
    v_dot: float,
    w_dot: float,
    k_psi: float,
    delta: float,
    sigma: float = 0.0,
    c: float = 0.0,
) -> YawReference:
    """psi_los (3.16), r_d (3.37) and r_d_dot by the chain rule; with ``sigma`` > 0 the
    integral LOS angle psi_d = -atan((e_y + c) / Delta) of laws.ilos (ILOS-1), c = sigma y_int.

    With s = e_y + c, b = Delta / (s^2 + Delta^2), e_y_dot from (3.15), s_dot = e_y_dot + c_dot
    (c_dot = sigma b e_y, (ILOS-2)) and E = b s_dot + k_psi psi_tilde:
        r_d     = -cos(theta) E                                                     (3.37)
        r_d_dot = sin(theta) q E - cos(theta) E_dot
        cos(theta) E_dot = cos(theta) b_dot s_dot + b cos(theta) s_ddot
                           + k_psi (r + cos(theta) b s_dot)
    using psi_dot = r / cos(theta) (3.3e), psi_los_dot = -b s_dot, c_ddot = sigma (b_dot e_y +
    b e_y_dot) and
        cos(theta) e_y_ddot = cos(theta) (u_dot s_psi c_theta + v_dot c_psi + w_dot s_theta s_psi)
                              + cos(theta) q s_psi (w c_theta - u s_theta)
                              + r (u c_psi c_theta - v s_psi + w s_theta c_psi),
    so no 1/cos(theta) appears. psi_tilde is wrapped to (-pi, pi] (shortest turn). sigma = c = 0
    is the paper's law, bit for bit.

    Units: ``e_y`` (m, (3.14)); ``theta``, ``psi`` (rad, relative to the path frame); ``u``,
    ``v``, ``w`` (m/s); ``q``, ``r`` (rad/s); ``u_dot``, ``v_dot``, ``w_dot`` (m/s^2, measured
    body-axis accelerations); ``k_psi`` (1/s); ``delta`` (m); ``sigma`` (m/s); ``c`` (m).
    """
    st = math.sin(theta)
    ct = math.cos(theta)
    sp = math.sin(psi)
    cp = math.cos(psi)
    e_y_dot = u * sp * ct + v * cp + w * st * sp
    s = e_y + c
    den = s * s + delta * delta
    b = delta / den
    s_dot = e_y_dot + sigma * b * e_y
    psi_los = los_yaw(s, delta)
    psi_los_dot = -b * s_dot
    psi_tilde = wrap_pi(psi - psi_los)
    big_e = b * s_dot + k_psi * psi_tilde
    r_d = -ct * big_e
    x_dot = u * cp * ct - v * sp + w * st * cp  # (3.3a)
    ct_e_y_ddot = (
        ct * (u_dot * sp * ct + v_dot * cp + w_dot * st * sp)
        + ct * q * sp * (w * ct - u * st)
        + r * x_dot
    )
    b_dot = -2.0 * s * s_dot * b / den
    ct_s_ddot = ct_e_y_ddot + ct * sigma * (b_dot * e_y + b * e_y_dot)
    ct_big_e_dot = ct * b_dot * s_dot + b * ct_s_ddot + k_psi * (r + ct * b * s_dot)
    r_d_dot = st * q * big_e - ct_big_e_dot
    return YawReference(psi_los, psi_los_dot, psi_tilde, r_d, r_d_dot, e_y_dot)


def yaw_law(f_r: float, r: float, r_d: float, r_d_dot: float, k_r: float) -> float:
    """Yaw control (3.40): tau_bar_r = r_d_dot - f_r - k_r (r - r_d); gives (3.41).

    ``f_r`` (rad/s^2); ``r``, ``r_d`` (rad/s); ``r_d_dot`` (rad/s^2); ``k_r`` (1/s); -> rad/s^2.
    """
    return r_d_dot - f_r - k_r * (r - r_d)


@dataclass(frozen=True, slots=True)
class IntegralLos:
    """The integral LOS terms of one step (laws.ilos): gains sigma_y, sigma_z (m/s) and the
    integral terms c_y = sigma_y y_int, c_z = sigma_z z_int (m)."""

    sigma_y: float = 0.0
    c_y: float = 0.0
    sigma_z: float = 0.0
    c_z: float = 0.0


def cross_track_control(
    s: PathRelative,
    u_c: float,
    u_c_dot: float,
    gains: CrossTrackGains,
    model: NominalModel,
    f: Vec5 | None = None,
    ilos: IntegralLos | None = None,
    u_r: float | None = None,
    omega_p: float = 0.0,
) -> CrossTrackOutput:
    """All three laws for one control step.

    ``u_c``, ``u_c_dot``: commanded surge speed and its derivative from the coordination law
    (3.51). ``f`` may be passed if already computed as ``model.f(u, v, w, q, r, theta_ned)``;
    in a current it is f of the water-relative velocity nu_r (Fossen 2011, Property 8.1: the
    model in nu_r), and ``u_r`` is the surge speed through the water that (3.17) then tracks.
    ``ilos``: integral LOS terms (None: the paper's (3.16)). ``omega_p``: turn rate of the path
    frame (rad/s, positive to starboard; 0 on a straight line): on a turn arc (3.37) is applied
    in the turning frame, i.e. with the yaw rate relative to it, r - cos(theta) omega_p, and
    r_d = r_d' + cos(theta) omega_p (the path rate's own derivative is neglected; it is zero
    along an arc flown at constant speed).
    """
    if f is None:
        f = model.f(s.u, s.v, s.w, s.q, s.r, s.theta_ned)
    f_u, _, _, f_q, f_r = f
    u_w = s.u if u_r is None else u_r
    tau_bar_u = surge_law(f_u, u_w, u_c, u_c_dot, gains.k_u)
    il = ilos if ilos is not None else _NO_ILOS
    pitch = pitch_reference(
        s.e_z, s.theta, s.u, s.w, s.q, s.u_dot, s.w_dot, gains.k_theta, gains.delta,
        il.sigma_z, il.c_z,
    )
    r_rel = s.r
    if omega_p != 0.0:
        ct = math.cos(s.theta)
        r_rel = s.r - ct * omega_p
    yaw = yaw_reference(
        s.e_y,
        s.theta,
        s.psi,
        s.u,
        s.v,
        s.w,
        s.q,
        r_rel,
        s.u_dot,
        s.v_dot,
        s.w_dot,
        gains.k_psi,
        gains.delta,
        il.sigma_y,
        il.c_y,
    )
    r_d, r_d_dot = yaw.r_d, yaw.r_d_dot
    if omega_p != 0.0:
        r_d += ct * omega_p
        r_d_dot -= math.sin(s.theta) * s.q * omega_p
    tau_bar_q = pitch_law(f_q, s.q, pitch.q_d, pitch.q_d_dot, gains.k_q)
    tau_bar_r = yaw_law(f_r, s.r, r_d, r_d_dot, gains.k_r)
    # Positional, in field order (cheaper than keywords on the control step's hot path).
    return CrossTrackOutput(
        tau_bar_u, tau_bar_q, tau_bar_r,
        pitch.theta_los, yaw.psi_los, pitch.q_d, r_d,  # theta_los, psi_los, q_d, r_d
        pitch.theta_tilde, yaw.psi_tilde, u_w - u_c, s.q - pitch.q_d, s.r - r_d,  # tildes
        pitch.q_d_dot, r_d_dot,  # q_d_dot, r_d_dot
        pitch.theta_los_dot, yaw.psi_los_dot, yaw.e_y_dot, pitch.e_z_dot,
        f,
    )


_NO_ILOS = IntegralLos()

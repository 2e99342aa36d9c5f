"""The cross-track laws against the paper's closed-loop error dynamics, in the design model itself.

The 5-DOF NominalModel (its own f of (3.4)) is integrated with RK4 together with the laws, with
ideal actuators (tau_bar applied directly, nu_dot = f + (tau_bar_u, 0, 0, tau_bar_q, tau_bar_r)),
so the paper's claims hold exactly up to integration error:
(3.17) u_tilde' = -k_u u_tilde, (3.20) theta_tilde' = -k_theta theta_tilde + q_tilde,
(3.23) q_tilde' = -k_q q_tilde, (3.38) psi_tilde' = -k_psi psi_tilde + r_tilde / cos(theta),
(3.41) r_tilde' = -k_r r_tilde. Also: allocation, navigation, nominal model.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
import pytest
from scipy.integrate import cumulative_simpson

from autopilot.allocation import U_FLOOR, allocate
from autopilot.navigation import G, nav_from_sensors
from autopilot.params import ParamStore, cross_track_gains
from autopilot.path import PathTracker, path_relative
from geometry.path import Path
from geometry.rotations import Vec3, euler_to_rotation, quat_to_rotation, rotation_to_euler
from laws.cross_track import (
    CrossTrackGains,
    CrossTrackOutput,
    PathRelative,
    cross_track_control,
    pitch_reference,
    surge_law,
    yaw_reference,
)
from laws.guidance import los_pitch, los_yaw
from laws.nominal_model import NominalModel
from plant_sim.sensors import euler_to_quaternion as euler_to_quat  # what the plant sends

MODEL = NominalModel()
GAINS = cross_track_gains(ParamStore().values)  # the defaults (scenario.defaults)
D_Y, D_Z = 3.0, -2.0  # the vehicle's own line: offset from the reference line (north, depth 0)

UcFn = Callable[[float], tuple[float, float]]
State = np.ndarray  # [n, e, d, theta, psi, u, v, w, q, r], theta/psi w.r.t. NED = path frame


def specific_force(
    vel_body: Sequence[float],
    rates: Sequence[float],
    vel_body_dot: Sequence[float],
    rot: Sequence[Sequence[float]],
    g: float = G,
) -> Vec3:
    """Accelerometer model f = dv/dt + omega x v - R^T [0, 0, g]: the inverse of the recovery in
    nav_from_sensors (the plant has its own, vectorized: plant_sim.dynamics.specific_force)."""
    u, v, w = vel_body
    p, q, r = rates
    ud, vd, wd = vel_body_dot
    return (
        ud + (q * w - r * v) - g * rot[2][0],
        vd + (r * u - p * w) - g * rot[2][1],
        wd + (p * v - q * u) - g * rot[2][2],
    )


def constant_uc(value: float) -> UcFn:
    return lambda t: (value, 0.0)


@dataclass
class ClosedLoop:
    """The design model in closed loop with the laws, actuators ideal (no limits, no lag).

    ``full_b=False``: tau_bar is applied directly, nu_dot = f + (tau_bar_u, 0, 0, tau_bar_q,
    tau_bar_r), the paper's tau_bar_v = tau_bar_w = 0 (3.4). ``full_b=True``: tau_bar goes
    through the allocation (unclipped physical values) and nu_dot = f + M^-1 B(u) tau, so the
    fins also push in sway/heave as they do on REMUS. Either way the laws get the accelerations
    the model produces (in the full-B case resolved by fixed-point iteration, since w_dot
    depends on delta_s, which depends on q_d_dot, which depends on w_dot).

    Without a tracker the reference line is the north axis at depth 0 and the vehicle's own line
    is offset by (D_Y, D_Z), so the path frame is NED.
    """

    u_c_fn: UcFn = field(default_factory=lambda: constant_uc(2.0))
    tracker: PathTracker | None = None
    full_b: bool = False
    drop_q_d_dot: bool = False  # sabotage for the sensitivity test

    def rhs(self, x: State, t: float) -> tuple[State, CrossTrackOutput]:
        n, e, d, th, ps, u, v, w, q, r = x.tolist()
        if self.tracker is None:
            e_y, e_z, th_p, ps_p = e - D_Y, d - D_Z, th, ps
        else:
            st = self.tracker.update((n, e, d), euler_to_rotation(0.0, th, ps))
            e_y, e_z, th_p, ps_p = st.e_y, st.e_z, st.theta, st.psi
        f = MODEL.f(u, v, w, q, r, th)
        u_c, u_c_dot = self.u_c_fn(t)
        tau_u = surge_law(f[0], u, u_c, u_c_dot, GAINS.k_u)
        acc = (f[0] + tau_u, f[1], f[2])
        for _ in range(3 if self.full_b else 1):
            s = PathRelative(e_y, e_z, th_p, ps_p, u, v, w, q, r, *acc, th)
            out = cross_track_control(s, u_c, u_c_dot, GAINS, MODEL, f=f)
            if self.full_b:
                cmd = allocate(out.tau_bar_u, out.tau_bar_q, out.tau_bar_r, u, v, w, q, r, MODEL)
                tb = MODEL.tau_bar(u, cmd.thrust_n, cmd.delta_s, cmd.delta_r)
                acc = (f[0] + tb[0], f[1] + tb[1], f[2] + tb[2])
            else:
                tau_q = out.tau_bar_q - out.q_d_dot if self.drop_q_d_dot else out.tau_bar_q
                tb = (out.tau_bar_u, 0.0, 0.0, tau_q, out.tau_bar_r)
        ct, st, cp, sp = math.cos(th), math.sin(th), math.cos(ps), math.sin(ps)
        xdot = np.array(
            [
                u * cp * ct - v * sp + w * cp * st,  # (3.3a)
                u * sp * ct + v * cp + w * sp * st,  # (3.3b)
                -u * st + w * ct,  # (3.3c)
                q,  # (3.3d)
                r / ct,  # (3.3e)
                f[0] + tb[0],  # (3.4)
                f[1] + tb[1],
                f[2] + tb[2],
                f[3] + tb[3],
                f[4] + tb[4],
            ]
        )
        return xdot, out

    def simulate(
        self, x0: State, t_end: float, h: float
    ) -> tuple[np.ndarray, np.ndarray, list[CrossTrackOutput]]:
        """RK4; returns times, states and the laws' outputs at every step."""
        n = int(round(t_end / h))
        ts = np.linspace(0.0, n * h, n + 1)
        xs = np.empty((n + 1, x0.size))
        outs: list[CrossTrackOutput] = []
        x = x0.astype(float)
        for i in range(n + 1):
            t = ts[i]
            k1, out = self.rhs(x, t)
            xs[i] = x
            outs.append(out)
            if i == n:
                break
            k2, _ = self.rhs(x + 0.5 * h * k1, t + 0.5 * h)
            k3, _ = self.rhs(x + 0.5 * h * k2, t + 0.5 * h)
            k4, _ = self.rhs(x + h * k3, t + h)
            x = x + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        return ts, xs, outs


# Off the path: e_y = e_z = 5 m, pitch and yaw away from LOS, rates away from q_d, r_d.
X0 = np.array([0.0, D_Y + 5.0, D_Z + 5.0, -0.2, 0.3, 1.0, 0.1, -0.1, 0.3, -0.2])
H = 1e-3
T_END = 2.0
# RK4 at H reproduces the closed forms to ~2e-8 of the initial error (the fixed-point
# iteration of the full-B loop to ~3e-7); dropping q_d_dot gives 6e-2, dropping the
# 1/cos(theta) of (3.38) 9e-4.
TOL = 1e-6


@pytest.fixture(scope="module")
def transient() -> tuple[np.ndarray, np.ndarray, list[CrossTrackOutput]]:
    return ClosedLoop().simulate(X0, T_END, H)


def _series(outs: list[CrossTrackOutput], name: str) -> np.ndarray:
    return np.array([getattr(o, name) for o in outs])


def test_initial_condition_is_off_every_manifold(transient) -> None:
    _, _, outs = transient
    o = outs[0]
    assert abs(o.theta_tilde) > 0.3 and abs(o.psi_tilde) > 0.3
    assert abs(o.q_tilde) > 0.3 and abs(o.r_tilde) > 0.3
    assert abs(o.q_d_dot) > 0.5 and abs(o.r_d_dot) > 0.3  # (dropping them must matter)


def test_pitch_error_dynamics_3_20_3_23(transient) -> None:
    ts, _, outs = transient
    k_t, k_q = GAINS.k_theta, GAINS.k_q
    q_t = _series(outs, "q_tilde")
    th_t = _series(outs, "theta_tilde")
    q0, th0 = q_t[0], th_t[0]
    q_exact = q0 * np.exp(-k_q * ts)  # (3.23)
    # (3.20) driven by (3.23): closed form of theta~' = -k_theta theta~ + q0 e^{-k_q t}.
    th_exact = th0 * np.exp(-k_t * ts) + q0 * (np.exp(-k_t * ts) - np.exp(-k_q * ts)) / (k_q - k_t)
    assert np.max(np.abs(q_t - q_exact)) < TOL * abs(q0)
    assert np.max(np.abs(th_t - th_exact)) < TOL * abs(th0)
    assert abs(th_t[-1]) < 0.01 * abs(th0)  # it did move: e^{-6}


def test_yaw_error_dynamics_3_38_3_41(transient) -> None:
    ts, xs, outs = transient
    k_p, k_r = GAINS.k_psi, GAINS.k_r
    r_t = _series(outs, "r_tilde")
    ps_t = _series(outs, "psi_tilde")
    r0, ps0 = r_t[0], ps_t[0]
    assert np.max(np.abs(r_t - r0 * np.exp(-k_r * ts))) < TOL * abs(r0)  # (3.41)
    # (3.38) along the recorded theta(t): psi~(t) = e^{-k_psi t} (psi~0 + int e^{k_psi s} r~/cos).
    theta = xs[:, 3]
    assert np.ptp(theta) > 0.2  # theta varies, so 1/cos(theta) is not a constant factor
    integrand = np.exp(k_p * ts) * r0 * np.exp(-k_r * ts) / np.cos(theta)
    integral = cumulative_simpson(integrand, x=ts, initial=0.0)
    ps_exact = np.exp(-k_p * ts) * (ps0 + integral)
    assert np.max(np.abs(ps_t - ps_exact)) < TOL * abs(ps0)
    # Without the 1/cos(theta) factor the prediction is measurably worse.
    ps_no_cos = np.exp(-k_p * ts) * (
        ps0 + cumulative_simpson(np.exp(k_p * ts) * r0 * np.exp(-k_r * ts), x=ts, initial=0.0)
    )
    assert np.max(np.abs(ps_t - ps_no_cos)) > 10 * np.max(np.abs(ps_t - ps_exact))


def test_surge_error_dynamics_3_17_constant(transient) -> None:
    ts, _, outs = transient
    u_t = _series(outs, "u_tilde")
    assert u_t[0] == pytest.approx(-1.0)
    assert np.max(np.abs(u_t - u_t[0] * np.exp(-GAINS.k_u * ts))) < TOL


def test_surge_error_dynamics_3_17_time_varying_uc() -> None:
    def u_c_fn(t: float) -> tuple[float, float]:
        return 1.75 + 0.75 * math.sin(2.0 * t), 1.5 * math.cos(2.0 * t)

    ts, xs, outs = ClosedLoop(u_c_fn).simulate(X0, 1.0, H)
    u_t = _series(outs, "u_tilde")
    u_c = np.array([u_c_fn(t)[0] for t in ts])
    assert np.allclose(u_t, xs[:, 5] - u_c)
    assert np.max(np.abs(u_t - u_t[0] * np.exp(-GAINS.k_u * ts))) < TOL
    # Had u_c_dot been ignored, u would lag u_c by about u_c_dot / k_u = 0.15 m/s.
    assert np.ptp(u_c) > 0.5


def test_dropping_q_d_dot_breaks_3_23() -> None:
    """The check of (3.23) is sensitive to the feed-forward term q_d_dot."""
    ts, _, outs = ClosedLoop(drop_q_d_dot=True).simulate(X0, 0.5, H)
    q_t = _series(outs, "q_tilde")
    err = np.max(np.abs(q_t - q_t[0] * np.exp(-GAINS.k_q * ts)))
    assert err > 1e-2 * abs(q_t[0])


def test_derivatives_match_finite_differences() -> None:
    """q_d_dot, r_d_dot (chain rule) against central differences along the design model."""
    loop = ClosedLoop()
    x = X0.copy()
    h = 1e-5
    xdot, out = loop.rhs(x, 0.0)
    _, out_p = loop.rhs(x + h * xdot, 0.0)
    _, out_m = loop.rhs(x - h * xdot, 0.0)
    for name, deriv in (
        ("q_d", "q_d_dot"),
        ("r_d", "r_d_dot"),
        ("theta_los", "theta_los_dot"),
        ("psi_los", "psi_los_dot"),
    ):
        fd = (getattr(out_p, name) - getattr(out_m, name)) / (2 * h)
        assert getattr(out, deriv) == pytest.approx(fd, rel=1e-5, abs=1e-8), name


def test_full_b_closed_loop_keeps_3_20_3_23_3_41() -> None:
    """Through the allocation and the full M^-1 B(u) (fins push in heave/sway too)."""
    ts, _, outs = ClosedLoop(full_b=True).simulate(X0, 0.5, H)
    for err, gain in (("q_tilde", GAINS.k_q), ("r_tilde", GAINS.k_r), ("u_tilde", GAINS.k_u)):
        e = _series(outs, err)
        assert np.max(np.abs(e - e[0] * np.exp(-gain * ts))) < 10 * TOL * abs(e[0]), err
    k_t, k_q = GAINS.k_theta, GAINS.k_q
    q0, th0 = outs[0].q_tilde, outs[0].theta_tilde
    th_exact = th0 * np.exp(-k_t * ts) + q0 * (np.exp(-k_t * ts) - np.exp(-k_q * ts)) / (k_q - k_t)
    assert np.max(np.abs(_series(outs, "theta_tilde") - th_exact)) < 10 * TOL * abs(th0)


@pytest.mark.parametrize("full_b", [True, False])
def test_long_run_converges_to_the_line_through_the_path_tracker(full_b: bool) -> None:
    """120 s at u_c = 2 m/s on a level line heading 30 deg: e_y, e_z, theta, psi -> 0 (3.7, 3.8).

    With tau_bar applied directly (full_b=False) the heave row keeps the f_w that the thrust
    cancelling the drag would remove through M^-1 (surge-pitch-heave coupling via m z_g, Z_qdot),
    about -4e-4 m/s^2 at 2 m/s. The vehicle settles where -u theta + w balances it: a steady
    e_z of a few millimetres, w ~ 1e-3 m/s. Through B (full_b=True) the equilibrium is exact.
    """
    chi = math.radians(30.0)
    start = (10.0, -5.0, 40.0)
    end = (start[0] + 1000 * math.cos(chi), start[1] + 1000 * math.sin(chi), start[2])
    tracker = PathTracker(Path([start, end]), offset=(0.0, 10.0, 5.0))
    loop = ClosedLoop(tracker=tracker, full_b=full_b)
    # e_y = e_z = 20 m and u = 0.5 m/s as in the paper's Section 3.6; heading north, level.
    y_axis = np.array([-math.sin(chi), math.cos(chi), 0.0])
    pos0 = np.array(start) + (20.0 + 10.0) * y_axis + np.array([0.0, 0.0, 20.0 + 5.0])
    first = tracker.update(tuple(pos0), euler_to_rotation(0.0, 0.0, 0.0))
    assert first.e_y == pytest.approx(20.0) and first.e_z == pytest.approx(20.0)
    assert first.psi == pytest.approx(-chi)
    x = np.array([*pos0, 0.0, 0.0, 0.5, 0.0, 0.0, 0.0, 0.0])
    h = 0.01
    for _ in range(12000):
        k1, _ = loop.rhs(x, 0.0)
        k2, _ = loop.rhs(x + 0.5 * h * k1, 0.0)
        k3, _ = loop.rhs(x + 0.5 * h * k2, 0.0)
        k4, _ = loop.rhs(x + h * k3, 0.0)
        x = x + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    n, e, d, th, ps, u, v, w, _, _ = x.tolist()
    final = tracker.update((n, e, d), euler_to_rotation(0.0, th, ps))
    tol_z, tol_th, tol_w = (1e-3, 1e-4, 1e-4) if full_b else (1e-2, 1e-3, 2e-3)
    assert abs(final.e_y) < 1e-3 and abs(final.e_z) < tol_z
    assert abs(final.theta) < tol_th and abs(final.psi) < 1e-4
    assert abs(u - 2.0) < 1e-6 and abs(v) < 1e-4 and abs(w) < tol_w
    assert final.path_rates(u, v, w)[0] == pytest.approx(2.0, abs=1e-4)  # x_dot (3.3a)
    assert final.x > 200.0


# --- LOS guidance -----------------------------------------------------------------------------


def test_los_angles_3_16() -> None:
    assert los_pitch(0.0, 20.0) == 0.0 and los_yaw(0.0, 20.0) == 0.0
    th, ps = los_pitch(20.0, 20.0), los_yaw(20.0, 20.0)
    assert th == pytest.approx(math.pi / 4) and ps == pytest.approx(-math.pi / 4)
    # Below the line (e_z > 0): pitch up; to starboard (e_y > 0): turn to port.
    assert los_pitch(7.0, 10.0) == pytest.approx(math.atan(0.7))
    assert los_yaw(3.0, 10.0) == pytest.approx(math.atan(-0.3))
    for los in (los_pitch, los_yaw):
        with pytest.raises(ValueError):
            los(1.0, 0.0)


def test_gains_validated() -> None:
    assert GAINS == CrossTrackGains(10.0, 3.0, 50.0, 3.5, 50.0, 20.0)  # the paper's, Delta 20
    with pytest.raises(ValueError, match="k_q"):
        CrossTrackGains(10.0, 3.0, 0.0, 3.5, 50.0, 20.0)
    with pytest.raises(ValueError, match="delta"):
        CrossTrackGains(10.0, 3.0, 50.0, 3.5, 50.0, float("nan"))


def test_references_on_the_line_are_zero() -> None:
    pr = pitch_reference(0.0, 0.0, 2.0, 0.0, 0.0, 0.0, 0.0, 3.0, 20.0)
    yr = yaw_reference(0.0, 0.0, 0.0, 2.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 3.5, 20.0)
    assert pr.q_d == 0.0 and pr.q_d_dot == 0.0 and pr.theta_tilde == 0.0
    assert yr.r_d == 0.0 and yr.r_d_dot == 0.0 and yr.psi_tilde == 0.0


def test_psi_tilde_is_wrapped() -> None:
    yr = yaw_reference(0.0, 0.0, math.radians(170.0), 2.0, 0, 0, 0, 0, 0, 0, 0, 3.5, 20.0)
    assert yr.psi_tilde == pytest.approx(math.radians(170.0))
    yr = yaw_reference(-20.0, 0.0, math.radians(-170.0), 2.0, 0, 0, 0, 0, 0, 0, 0, 3.5, 20.0)
    # psi - psi_los = -170 - 45 = -215 deg -> +145 deg (turn the short way).
    assert yr.psi_tilde == pytest.approx(math.radians(145.0))


def test_path_relative_from_nav_and_tracker() -> None:
    """The pieces wire together: sensors -> NavState, tracker -> PathState -> PathRelative."""
    tracker = PathTracker(Path([(0, 0, 30), (0, 500, 30)]), offset=(0.0, 5.0, 0.0))
    quat = euler_to_quat(0.0, 0.1, math.pi / 2 - 0.2)
    rot = quat_to_rotation(*quat)
    acc = (0.1, -0.05, 0.02)
    f_meas = specific_force((1.8, 0.1, -0.05), (0.0, 0.02, -0.03), acc, rot)
    nav = nav_from_sensors(
        3.0, (-8.0, 40.0, 32.0), quat, (1.8, 0.1, -0.05), (0, 0.02, -0.03), f_meas
    )
    s = path_relative(nav, tracker.update(nav.pos, nav.R_nb))
    assert (s.e_y, s.e_z) == pytest.approx((3.0, 2.0))  # 8 m south = starboard of east; 2 m deep
    assert (s.theta, s.psi, s.theta_ned) == pytest.approx((0.1, -0.2, 0.1))
    assert (s.u_dot, s.v_dot, s.w_dot) == pytest.approx(acc)
    assert (s.u, s.q, s.r) == pytest.approx((1.8, 0.02, -0.03))


# --- allocation -------------------------------------------------------------------------------


def _minv_b(u: float) -> np.ndarray:
    return np.linalg.inv(np.array(MODEL.M)) @ np.array(MODEL.control_matrix(u))


@pytest.mark.parametrize("u", [0.5, 1.0, 2.0, 3.0])
def test_allocation_reproduces_tau_bar_rows_u_q_r(u: float) -> None:
    tau_bar = np.array([0.05, -0.1, 0.1]) * u * u
    cmd = allocate(*tau_bar, u, 0.1, -0.1, 0.02, 0.01, MODEL)
    assert cmd.saturated == (False, False, False)
    thrust, delta_s, delta_r = cmd.thrust_n, cmd.delta_s, cmd.delta_r  # unsaturated: as sent
    assert (cmd.pitch, cmd.yaw, cmd.thrust) == pytest.approx(
        (-delta_s / MODEL.DELTA_MAX, -delta_r / MODEL.DELTA_MAX, thrust / MODEL.T_MAX))
    achieved = _minv_b(u) @ np.array([thrust, delta_s, delta_r])
    assert achieved[[0, 3, 4]] == pytest.approx(tau_bar, rel=1e-12, abs=1e-12)
    # The fins also push sideways/vertically (the paper's tau_bar_v = tau_bar_w = 0 is not exact).
    assert abs(achieved[2]) > 0.0 and abs(achieved[1]) > 0.0
    # Same through the model's own tau_bar().
    assert np.array(MODEL.tau_bar(u, thrust, delta_s, delta_r))[[0, 3, 4]] == pytest.approx(
        tau_bar, rel=1e-12, abs=1e-12
    )


def test_allocation_signs_follow_the_design_notes_table() -> None:
    up = allocate(0.0, 0.5, 0.0, 2.0, 0, 0, 0, 0, MODEL)
    assert up.pitch > 0.0 and up.delta_s < 0.0  # nose-up = +1 = delta_s < 0
    right = allocate(0.0, 0.0, 0.5, 2.0, 0, 0, 0, 0, MODEL)
    assert right.yaw > 0.0 and right.delta_r < 0.0  # nose-right = +1 = delta_r < 0
    assert right.pitch == 0.0 and right.thrust == 0.0
    ahead = allocate(0.1, 0.0, 0.0, 2.0, 0, 0, 0, 0, MODEL)
    assert ahead.thrust > 0.0 and ahead.yaw == 0.0
    assert ahead.thrust_n == pytest.approx(0.1 * (MODEL.m - MODEL.X_udot), rel=0.05)


def test_allocation_saturation_flags() -> None:
    cmd = allocate(0.0, 2.0, 0.0, 2.0, 0, 0, 0, 0, MODEL)
    assert cmd.pitch == 1.0 and cmd.saturated == (True, False, False)
    cmd = allocate(0.0, 0.0, -2.0, 2.0, 0, 0, 0, 0, MODEL)
    assert cmd.yaw == -1.0 and cmd.saturated == (False, True, False)
    cmd = allocate(-5.0, 0.0, 0.0, 2.0, 0, 0, 0, 0, MODEL)
    assert cmd.thrust == -1.0 and cmd.saturated == (False, False, True)
    assert cmd.thrust_n < -MODEL.T_MAX  # the unclipped request is reported
    cmd = allocate(float("nan"), 0.0, 0.0, 2.0, 0, 0, 0, 0, MODEL)
    assert cmd.thrust == 0.0 and cmd.saturated[2]


def test_allocation_speed_floor() -> None:
    slow = allocate(0.0, 0.01, 0.01, 0.05, 0, 0, 0, 0, MODEL)
    at_floor = allocate(0.0, 0.01, 0.01, U_FLOOR, 0, 0, 0, 0, MODEL)
    backwards = allocate(0.0, 0.01, 0.01, -1.0, 0, 0, 0, 0, MODEL)
    assert (slow.pitch, slow.yaw) == (at_floor.pitch, at_floor.yaw)
    assert math.isfinite(slow.delta_s) and abs(slow.delta_s) < 1.0
    # Fin forces go with u^2: backing at 1 m/s has the authority of 1 m/s forward.
    fwd = allocate(0.0, 0.01, 0.01, 1.0, 0, 0, 0, 0, MODEL)
    assert (backwards.pitch, backwards.yaw) == pytest.approx((fwd.pitch, fwd.yaw))


# --- navigation -------------------------------------------------------------------------------


def test_nav_from_sensors_recovers_accelerations() -> None:
    rng = np.random.default_rng(3)
    for _ in range(20):
        phi, theta, psi = rng.uniform(-0.5, 0.5), rng.uniform(-1.2, 1.2), rng.uniform(-3, 3)
        vel = rng.uniform(-2, 2, 3)
        rates = rng.uniform(-0.5, 0.5, 3)
        acc = rng.uniform(-1, 1, 3)
        rot = np.array(euler_to_rotation(phi, theta, psi))
        # Independent construction of the accelerometer reading (numpy cross product).
        f = acc + np.cross(rates, vel) - rot.T @ np.array([0.0, 0.0, 9.81])
        assert specific_force(vel, rates, acc, rot) == pytest.approx(tuple(f), abs=1e-12)
        nav = nav_from_sensors(1.5, (1, 2, 3), euler_to_quat(phi, theta, psi), vel, rates, f)
        assert (nav.u_dot, nav.v_dot, nav.w_dot) == pytest.approx(tuple(acc), abs=1e-12)
        assert (nav.phi, nav.theta, nav.psi) == pytest.approx((phi, theta, psi), abs=1e-12)
        assert np.array(nav.R_nb) == pytest.approx(rot, abs=1e-12)
        assert (nav.u, nav.q, nav.t, nav.pos) == (vel[0], rates[1], 1.5, (1.0, 2.0, 3.0))


def test_nav_at_rest_reads_minus_g() -> None:
    nav = nav_from_sensors(0.0, (0, 0, 0), (1, 0, 0, 0), (0, 0, 0), (0, 0, 0), (0, 0, -9.81))
    assert (nav.u_dot, nav.v_dot, nav.w_dot) == (0.0, 0.0, 0.0)
    # A non-unit quaternion (float32 transport, scaled) is normalized.
    q = euler_to_quat(0.1, 0.2, 0.3)
    nav = nav_from_sensors(0.0, (0, 0, 0), [2 * c for c in q], (0, 0, 0), (0, 0, 0), (0, 0, 0))
    assert nav.quat == pytest.approx(q)


@pytest.mark.parametrize(
    "args",
    [
        (float("nan"), (0, 0, 0), (1, 0, 0, 0), (0, 0, 0), (0, 0, 0), (0, 0, 0)),
        (0.0, (0, float("inf"), 0), (1, 0, 0, 0), (0, 0, 0), (0, 0, 0), (0, 0, 0)),
        (0.0, (0, 0, 0), (1, 0, float("nan"), 0), (0, 0, 0), (0, 0, 0), (0, 0, 0)),
        (0.0, (0, 0, 0), (1, 0, 0, 0), (0, 0, 0), (0, float("nan"), 0), (0, 0, 0)),
        (0.0, (0, 0, 0), (1, 0, 0, 0), (0, 0, 0), (0, 0, 0), (0, 0, float("-inf"))),
        (0.0, (0, 0, 0), (0, 0, 0, 0), (0, 0, 0), (0, 0, 0), (0, 0, 0)),
        (0.0, (0, 0), (1, 0, 0, 0), (0, 0, 0), (0, 0, 0), (0, 0, 0)),
    ],
)
def test_nav_rejects_bad_samples(args) -> None:
    with pytest.raises(ValueError):
        nav_from_sensors(*args)


def test_rotation_helpers_agree() -> None:
    for angles in [(0.0, 0.0, 0.0), (0.3, -0.7, 2.5), (-0.2, 1.3, -3.0)]:
        r1 = np.array(euler_to_rotation(*angles))
        r2 = np.array(quat_to_rotation(*euler_to_quat(*angles)))
        assert r1 == pytest.approx(r2, abs=1e-12)
        assert r1 @ r1.T == pytest.approx(np.eye(3), abs=1e-12)
        assert rotation_to_euler(r1) == pytest.approx(angles, abs=1e-12)
    assert rotation_to_euler(euler_to_rotation(0, 0, -math.pi))[2] == pytest.approx(math.pi)


# --- nominal model ----------------------------------------------------------------------------


def test_mass_matrix_and_inverse() -> None:
    m = np.array(MODEL.M)
    assert m == pytest.approx(m.T)  # M = M^T > 0 (3.2)
    assert np.all(np.linalg.eigvalsh(m) > 0)
    assert m @ np.array(MODEL.M_inv) == pytest.approx(np.eye(5), abs=1e-12)
    assert m[0, 0] == pytest.approx(306.0 / 9.81 + 0.93) and m[3, 3] == pytest.approx(3.45 + 4.88)


def test_f_is_m_inverse_of_forces_and_trim() -> None:
    args = (1.7, 0.2, -0.15, 0.05, -0.08, 0.3)
    f = np.array(MODEL.f(*args))
    assert f == pytest.approx(np.linalg.solve(np.array(MODEL.M), MODEL.forces(*args)))
    # Neutrally buoyant, level, straight: only surge drag, no restoring.
    f0 = MODEL.f(2.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    assert f0[0] < 0.0
    trim = MODEL.tau_bar(2.0, -MODEL.X_uu * 4.0, 0.0, 0.0)  # thrust = drag
    assert np.array(f0) + np.array(trim) == pytest.approx(np.zeros(5), abs=1e-15)
    # Nose up: the low centre of gravity pitches it back down.
    assert MODEL.f(0.0, 0.0, 0.0, 0.0, 0.0, 0.3)[3] < 0.0
    heavy = dataclasses.replace(MODEL, W=299.0 + 10.0, B=299.0)
    assert heavy.f(0.0, 0.0, 0.0, 0.0, 0.0, 0.0)[2] > 0.0  # sinks


def test_model_is_configurable() -> None:
    other = dataclasses.replace(MODEL, m=40.0, X_uu=-3.0)
    assert other.M[0][0] == pytest.approx(40.93) and other != MODEL
    assert other.f(2.0, 0, 0, 0, 0, 0)[0] != MODEL.f(2.0, 0, 0, 0, 0, 0)[0]
    assert np.array(other.M) @ np.array(other.M_inv) == pytest.approx(np.eye(5), abs=1e-12)
    assert (MODEL.U_MIN, MODEL.U_MAX, MODEL.T_MAX) == (0.5, 3.0, 20.0)
    assert MODEL.DELTA_MAX == pytest.approx(math.radians(13.6))
    with pytest.raises(ValueError):
        dataclasses.replace(MODEL, U_MIN=4.0)
    with pytest.raises(ValueError):
        dataclasses.replace(MODEL, X_uu=float("nan"))


def test_c_w_c_v_estimates_and_los_condition() -> None:
    neutral = abs((MODEL.m + MODEL.Z_uq) / MODEL.Z_uw)
    assert MODEL.c_w_u_max() >= neutral
    assert MODEL.c_w_u_max() == pytest.approx(0.908, abs=1e-3)  # (m + Z_uq)/Z_uw, m = W/g
    assert MODEL.c_v_u_max() == pytest.approx(abs((MODEL.Y_ur - MODEL.m) / MODEL.Y_uv))
    # In a steady turn of the design model (constant fins, no control law) |w/q| is near it.
    u, w, q = 2.0, 0.0, 0.0
    for _ in range(20000):  # Euler, 1 ms, 20 s: fixed stern plane -> steady pitch rate
        f = MODEL.f(u, 0.0, w, q, 0.0, 0.0)
        tb = MODEL.tau_bar(u, -MODEL.X_uu * u * u, 0.02, 0.0)
        w, q = w + 1e-3 * (f[2] + tb[2]), q + 1e-3 * (f[3] + tb[3])
    assert abs(w / q) <= MODEL.c_w_u_max()
    assert MODEL.satisfies_los_condition(20.0)
    assert not MODEL.satisfies_los_condition(0.5)

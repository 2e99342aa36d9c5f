"""Tests of the pure plant core: REMUS 100 parameters, 6-DOF dynamics, actuators, sensors.

Note on open-loop stability: Prestero's REMUS model is not open-loop stable at speed (the Munk
moments dominate; at 1.54 m/s the linearization has eigenvalues ~0.44 +- 0.15j in the depth plane
and ~+1.0 in the horizontal plane; Prestero's own linearized depth-plane model, thesis eq. 9.36,
has poles 0.29 +- 0.53j). Tests that fly at speed therefore close a minimal 25 Hz rate damper
through the fins (as any autopilot does); tests at rest use zero fins.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from plant_sim import dynamics as dyn
from plant_sim.remus100 import (
    DELTA_MAX,
    N_PARAMS,
    T_MAX,
    VehicleParams,
    mass_matrix_blocks,
    params_to_array,
    remus100,
)
from plant_sim.sensors import SensorNoise, euler_to_quaternion
from plant_sim.world import World
from scenario.loader import parse_scenario

HOLD = 0.04  # s, command period of the test "autopilots"; a multiple of every dt tested
NO_CURRENT = np.zeros(3)
PARAMS = remus100()
P = params_to_array(PARAMS)
P_NO_TORQUE = params_to_array(dataclasses.replace(PARAMS, K_prop=0.0))

CmdFn = Callable[[int, np.ndarray], np.ndarray]


def _rotation(phi: float, theta: float, psi: float) -> np.ndarray:
    """Body -> NED, ZYX (independent numpy implementation for checks)."""
    cf, sf, ct, st, cp, sp = (math.cos(phi), math.sin(phi), math.cos(theta), math.sin(theta),
                              math.cos(psi), math.sin(psi))
    rz = np.array([[cp, -sp, 0.0], [sp, cp, 0.0], [0.0, 0.0, 1.0]])
    ry = np.array([[ct, 0.0, st], [0.0, 1.0, 0.0], [-st, 0.0, ct]])
    rx = np.array([[1.0, 0.0, 0.0], [0.0, cf, -sf], [0.0, sf, cf]])
    return rz @ ry @ rx


def _state(u: float = 0.0, thrust: float = 0.0, **kw: float) -> np.ndarray:
    s = np.zeros(dyn.STATE_SIZE)
    s[dyn.IU], s[dyn.IT] = u, thrust
    names = {"phi": dyn.IPHI, "theta": dyn.ITHETA, "psi": dyn.IPSI, "z": dyn.IZ}
    for k, v in kw.items():
        s[names[k]] = v
    return s


def _fly(x0: np.ndarray, cmd_fn: CmdFn, duration: float, params: np.ndarray = P,
         current: np.ndarray = NO_CURRENT, dt: float = 0.01, hold: float = HOLD) -> np.ndarray:
    """Simulate one vehicle; cmd_fn(j, state) gives the physical command for hold period j.

    Returns the state at the end of every hold period, shape (n_holds, 15).
    """
    substeps = int(round(hold / dt))
    assert abs(substeps * dt - hold) < 1e-12
    s = x0.reshape(1, dyn.STATE_SIZE).copy()
    out = np.empty((int(round(duration / hold)), dyn.STATE_SIZE))
    for j in range(out.shape[0]):
        cmd = np.asarray(cmd_fn(j, s[0]), dtype=np.float64).reshape(1, dyn.CMD_SIZE)
        dyn.step_fleet(s, cmd, hold, params, current, substeps)
        out[j] = s[0]
    return out


def _damped(thrust: float, delta_s: float = 0.0, delta_r: float = 0.0,
            gain: float = 1.0) -> CmdFn:
    """Constant command plus a pitch/yaw rate damper (positive delta_s pitches nose-down,
    positive delta_r yaws to port, so both feedbacks have a positive sign)."""
    def cmd(_: int, s: np.ndarray) -> np.ndarray:
        return np.array([thrust, delta_s + gain * (s[dyn.IQ] + s[dyn.ITHETA]),
                         delta_r + gain * s[dyn.IR]])
    return cmd


def _schedule(steps: list[tuple[int, float, float, float]], damper: float = 0.0) -> CmdFn:
    """Piecewise-constant [T, delta_s, delta_r] switching at hold periods j0 (+ optional damper)."""
    def cmd(j: int, s: np.ndarray) -> np.ndarray:
        c = next(np.array(v) for j0, *v in reversed(steps) if j >= j0)
        c[1] += damper * (s[dyn.IQ] + s[dyn.ITHETA])
        c[2] += damper * s[dyn.IR]
        return c
    return cmd


def _position_errors(x0: np.ndarray, cmd_fn: CmdFn, duration: float, params: np.ndarray,
                     current: np.ndarray) -> list[float]:
    """Max position error over the run (sampled every hold) for dt = 0.04 .. 0.005 against a
    dt = 0.00125 reference. Commands only change at hold boundaries, so the right-hand side is
    smooth inside every step and all runs see the same command sequence."""
    ref = _fly(x0, cmd_fn, duration, params, current, dt=0.00125)[:, :3]
    return [float(np.max(np.linalg.norm(
        _fly(x0, cmd_fn, duration, params, current, dt=dt)[:, :3] - ref, axis=1)))
        for dt in (0.04, 0.02, 0.01, 0.005)]


# --- integration accuracy ------------------------------------------------------------------------

def test_rk4_is_fourth_order_on_a_smooth_manoeuvre() -> None:
    # A 10 s climb with steps in thrust and stern planes. Without propeller torque the motion stays
    # exactly in the vertical plane and no drag argument crosses zero, so every x|x| term is smooth
    # along the trajectory and RK4 must show its full order (error / 16 per halving of dt).
    x0 = _state(u=1.5, thrust=4.0)
    steps = [(0, 4.0, -0.03, 0.0), (50, 8.0, -0.03, 0.0), (125, 8.0, -0.06, 0.0),
             (200, 6.0, -0.06, 0.0)]
    errs = _position_errors(x0, _schedule(steps), 10.0, P_NO_TORQUE, NO_CURRENT)
    ratios = [errs[i] / errs[i + 1] for i in range(3)]
    assert all(r > 10.0 for r in ratios), (errs, ratios)
    assert errs[2] < 1e-4
    lateral = _fly(x0, _schedule(steps), 10.0, P_NO_TORQUE)[:, [dyn.IY, dyn.IPHI, dyn.IPSI,
                                                                 dyn.IV, dyn.IP, dyn.IR]]
    assert np.all(lateral == 0.0)


def test_default_step_is_accurate_in_a_full_6dof_manoeuvre() -> None:
    # 20 s with steps in thrust, stern planes and rudder, propeller torque, a current and a rate
    # damper. The quadratic drag terms x|x| are only C^1: each zero crossing of their argument
    # inside a step leaves an O(h^3) local error, so at the 1e-8 m level the observed order becomes
    # erratic; we require convergence, > 3rd order on average over two halvings, and < 1e-4 m at
    # the default 100 Hz step.
    x0 = _state(u=2.0, thrust=6.5)
    steps = [(0, 6.5, 0.0, 0.0), (50, 7.5, 0.0, 0.0), (100, 7.5, 0.0, 0.15),
             (200, 7.5, -0.1, 0.15), (300, 6.0, -0.1, -0.1)]
    errs = _position_errors(x0, _schedule(steps, damper=0.5), 20.0, P,
                            np.array([0.2, -0.1, 0.05]))
    assert all(errs[i + 1] < errs[i] for i in range(3)), errs
    assert errs[0] / errs[2] > 100.0, errs
    assert errs[2] < 1e-4, errs


def test_step_fleet_agrees_with_an_independent_high_order_integrator() -> None:
    # Self-convergence cannot see an error every step size shares (e.g. wrong RK4 weights), so
    # compare against scipy's adaptive DOP853 on the same derivative, hold period by hold period.
    current = np.array([0.2, -0.1, 0.05])
    cmd_fn = _schedule([(0, 6.5, 0.0, 0.0), (12, 6.5, 0.0, 0.12), (25, 6.5, -0.08, 0.12),
                        (50, 9.0, -0.08, 0.12)], damper=0.5)
    x0 = _state(u=2.0, thrust=6.5)
    ours = _fly(x0, cmd_fn, 5.0, current=current)
    x = x0.copy()
    for j in range(ours.shape[0]):
        c = cmd_fn(j, x)
        sol = solve_ivp(lambda _, y, c=c: dyn.derivative(y, c, P, current), (0.0, HOLD), x,
                        method="DOP853", rtol=1e-12, atol=1e-12)
        x = sol.y[:, -1]
        assert ours[j, :3] == pytest.approx(x[:3], abs=1e-6)
        assert ours[j] == pytest.approx(x, abs=1e-5)


# --- steady states and passive stability ---------------------------------------------------------

def test_straight_run_reaches_the_speed_where_thrust_balances_axial_drag() -> None:
    thrust = 6.48
    u_expected = math.sqrt(thrust / -PARAMS.X_uu)  # X_uu u|u| + T = 0  ->  2.0 m/s
    traj = _fly(_state(u=0.5), _damped(thrust), 60.0)
    assert traj[-1, dyn.IU] == pytest.approx(u_expected, rel=0.01)
    assert traj[-1, dyn.IT] == pytest.approx(thrust, rel=1e-9)
    assert np.max(np.abs(traj[:, dyn.IZ])) < 0.2


def test_roll_settles_to_the_propeller_torque_angle_and_depth_holds() -> None:
    thrust = 6.48
    # Roll equilibrium: z_g W sin(phi) = K_prop T / X_prop (propeller torque vs. CG-CB couple).
    phi_eq = math.asin(PARAMS.K_prop * thrust / PARAMS.X_prop / (PARAMS.z_g * PARAMS.W))
    assert -0.2 < phi_eq < -0.1
    traj = _fly(_state(u=2.0, thrust=thrust, phi=0.3, z=10.0), _damped(thrust), 60.0)
    last = traj[-250:]  # last 10 s
    assert np.mean(last[:, dyn.IPHI]) == pytest.approx(phi_eq, abs=3e-3)
    assert np.max(np.abs(last[:, dyn.IPHI] - phi_eq)) < 0.03  # from 0.45 initially
    assert np.max(np.abs(traj[:, dyn.IZ] - 10.0)) < 0.05


def test_roll_and_pitch_are_passively_stable_at_rest_and_depth_holds() -> None:
    # Zero thrust, zero fins, neutral: only the CG-below-CB couple restores roll and pitch.
    traj = _fly(_state(phi=0.3, theta=0.2, z=5.0), lambda j, s: np.zeros(3), 30.0)
    last = traj[-50:]  # last 2 s, more than one roll period (1.3 s)
    assert np.max(np.abs(last[:, dyn.IPHI])) < 0.05
    assert np.max(np.abs(last[:, dyn.ITHETA])) < 0.01
    assert np.max(np.abs(traj[:, dyn.IZ] - 5.0)) < 0.02
    assert np.max(np.abs(traj[:, [dyn.IX, dyn.IY]])) < 0.02


def test_prestero_weight_and_buoyancy_make_the_vehicle_rise() -> None:
    positive = params_to_array(remus100(neutrally_buoyant=False))
    traj = _fly(_state(z=5.0), lambda j, s: np.zeros(3), 10.0, params=positive)
    assert traj[-1, dyn.IZ] < 5.0 - 0.1
    neutral = _fly(_state(z=5.0), lambda j, s: np.zeros(3), 10.0)
    assert np.all(neutral == _state(z=5.0))


# --- signs ----------------------------------------------------------------------------------------

@pytest.mark.parametrize(("channel", "index"), [(1, dyn.IQ), (2, dyn.IR)])
def test_positive_pitch_and_yaw_commands_give_positive_rates(channel: int, index: int) -> None:
    trim = -PARAMS.X_uu * 1.5**2
    controls = np.zeros((1, 4))
    controls[0, channel] = 0.5
    controls[0, 3] = trim / T_MAX
    cmd, bad = _physical(*controls[0, 1:])
    assert not bad
    traj = _fly(_state(u=1.5, thrust=trim), lambda j, s: cmd, 0.6)
    assert traj[-1, index] > 0.05
    angle = dyn.ITHETA if index == dyn.IQ else dyn.IPSI
    assert traj[-1, angle] > 0.01


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_thrust_command_accelerates_along_its_sign(sign: float) -> None:
    cmd, _ = _physical(0.0, 0.0, 0.5 * sign)
    traj = _fly(_state(), lambda j, s: cmd, 1.0)
    assert sign * traj[-1, dyn.IU] > 0.05
    assert sign * traj[-1, dyn.IX] > 0.0


# --- actuator dynamics ----------------------------------------------------------------------------

def test_actuators_follow_first_order_lags_toward_clipped_commands() -> None:
    traj = _fly(_state(), lambda j, s: np.array([10.0, 1.0, -1.0]), PARAMS.tau_T,
                hold=PARAMS.tau_T / 5, dt=PARAMS.tau_T / 20)
    assert traj[-1, dyn.IT] == pytest.approx(10.0 * (1.0 - math.exp(-1.0)), rel=1e-5)
    settled = _fly(_state(), lambda j, s: np.array([100.0, 1.0, -1.0]), 4.0)
    assert settled[-1, dyn.IT] == pytest.approx(T_MAX, rel=1e-6)
    assert settled[-1, dyn.IDELTA_S] == pytest.approx(DELTA_MAX, rel=1e-6)
    assert settled[-1, dyn.IDELTA_R] == pytest.approx(-DELTA_MAX, rel=1e-6)
    assert np.max(np.abs(settled[:, dyn.IDELTA_S])) <= DELTA_MAX * (1.0 + 1e-12)


# --- accelerometer --------------------------------------------------------------------------------

def test_specific_force_at_rest_and_level_is_minus_g_down() -> None:
    f = dyn.specific_force(np.zeros((2, dyn.STATE_SIZE)), np.zeros((2, 3)), P, NO_CURRENT)
    assert f == pytest.approx(np.tile([0.0, 0.0, -PARAMS.g], (2, 1)), abs=1e-12)


def test_specific_force_uses_the_integrated_derivative() -> None:
    rng = np.random.default_rng(4)
    states = rng.normal(0.0, 0.3, (5, dyn.STATE_SIZE))
    states[:, dyn.IU] += 1.5
    cmd = rng.normal(0.0, 0.1, (5, 3))
    current = np.array([0.3, -0.2, 0.05])
    f = dyn.specific_force(states, cmd, P, current)
    for i in range(5):
        s = states[i]
        d = dyn.derivative(s, cmd[i], P, current)
        v, omega = s[dyn.IU:dyn.IW + 1], s[dyn.IP:dyn.IR + 1]
        r = _rotation(s[dyn.IPHI], s[dyn.ITHETA], s[dyn.IPSI])
        expected = d[dyn.IU:dyn.IW + 1] + np.cross(omega, v) - r.T @ [0.0, 0.0, PARAMS.g]
        assert f[i] == pytest.approx(expected, abs=1e-12)
        # Kinematics use the same ZYX rotation: p_dot = R v.
        assert d[:3] == pytest.approx(r @ v, abs=1e-12)


# --- ocean current --------------------------------------------------------------------------------

def test_current_is_galilean_relative_to_the_water() -> None:
    # In a constant irrotational current the motion relative to the water must be the motion in
    # still water (this fails without the omega x R^T v_c added-mass term).
    current = np.array([0.4, -0.3, 0.1])
    x0 = _state(u=1.5, thrust=5.0, phi=0.1, psi=0.5)
    x0_drift = x0.copy()
    x0_drift[dyn.IU:dyn.IW + 1] += _rotation(0.1, 0.0, 0.5).T @ current

    def cmd(j: int, _: np.ndarray) -> np.ndarray:
        return np.array([8.0, 0.05 * math.sin(j / 20), -0.1 * math.cos(j / 30)])

    still = _fly(x0, cmd, 10.0)[-1]
    drift = _fly(x0_drift, cmd, 10.0, current=current)[-1]
    r = _rotation(drift[dyn.IPHI], drift[dyn.ITHETA], drift[dyn.IPSI])
    assert drift[:3] - 10.0 * current == pytest.approx(still[:3], abs=1e-6)
    assert drift[3:6] == pytest.approx(still[3:6], abs=1e-6)
    assert drift[dyn.IU:dyn.IW + 1] - r.T @ current == pytest.approx(
        still[dyn.IU:dyn.IW + 1], abs=1e-6)
    assert drift[dyn.IP:] == pytest.approx(still[dyn.IP:], abs=1e-6)


def test_vehicle_without_thrust_drifts_with_the_current() -> None:
    current = np.array([0.2, 0.3, 0.0])
    traj = _fly(_state(z=20.0), lambda j, s: np.zeros(3), 1000.0, current=current,
                dt=0.05, hold=1.0)

    def ground_velocity_error(s: np.ndarray) -> float:
        r = _rotation(s[dyn.IPHI], s[dyn.ITHETA], s[dyn.IPSI])
        return float(np.linalg.norm(r @ s[dyn.IU:dyn.IW + 1] - current))

    assert ground_velocity_error(traj[-1]) < 0.05 * np.linalg.norm(current)
    assert ground_velocity_error(traj[-1]) < ground_velocity_error(traj[99])


# --- normalized -> physical mapping (World.set_command) -------------------------------------------

_WORLD = World(parse_scenario({"path": [[0, 0, 10], [100, 0, 10]], "speed": 1.5,
                               "vehicles": [{"id": 1}]}))


def _physical(pitch: float, yaw: float, thrust: float) -> tuple[np.ndarray, bool]:
    """The plant's physical command [T, delta_s, delta_r] for a normalized one, and whether
    it held a non-finite value."""
    bad = _WORLD.set_command(0, pitch, yaw, thrust)
    return _WORLD.cmd[0].copy(), bad


def test_normalized_to_physical_mapping_and_clipping() -> None:
    for (pitch, yaw, thrust), expected in (
        ((1.0, -1.0, 1.0), [T_MAX, -DELTA_MAX, DELTA_MAX]),
        ((-0.5, 0.25, -0.5), [-0.5 * T_MAX, 0.5 * DELTA_MAX, -0.25 * DELTA_MAX]),
        ((3.0, -7.0, 2.0), [T_MAX, -DELTA_MAX, DELTA_MAX]),  # clipped to +-1
    ):
        phys, bad = _physical(pitch, yaw, thrust)
        assert not bad
        assert phys == pytest.approx(np.array(expected))


def test_normalized_to_physical_replaces_non_finite_values() -> None:
    phys, bad = _physical(np.nan, 0.5, np.inf)
    assert bad and phys == pytest.approx(np.array([0.0, 0.0, -0.5 * DELTA_MAX]))
    phys, bad = _physical(-np.inf, np.nan, 0.5)
    assert bad and phys == pytest.approx(np.array([0.5 * T_MAX, 0.0, 0.0]))


# --- parameters, validation -----------------------------------------------------------------------

def test_factory_and_derived_parameters() -> None:
    neutral, prestero = remus100(), remus100(neutrally_buoyant=False)
    assert neutral.W == neutral.B == 306.0
    assert (prestero.W, prestero.B) == (299.0, 306.0)
    assert prestero.m == pytest.approx(30.48, abs=0.01)
    assert neutral.m * neutral.g == pytest.approx(neutral.W)
    m_uwq, m_vpr = mass_matrix_blocks(neutral)
    for block in (m_uwq, m_vpr):
        assert block == pytest.approx(block.T)  # Z_qdot = M_wdot, Y_rdot = N_vdot
        assert np.all(np.linalg.eigvalsh(block) > 0.0)
    assert len(P) == N_PARAMS
    with pytest.raises(ValueError):
        VehicleParams(W=-1.0)


def test_added_mass_cross_terms_follow_prestero_relations() -> None:
    # Prestero eqs. 4.22-4.26 (the "a" parts of the combined terms are not separable here).
    p = PARAMS
    assert (p.X_wq, p.X_qq, p.X_vr, p.X_rr) == (p.Z_wdot, p.Z_qdot, -p.Y_vdot, -p.Y_rdot)
    assert (p.Y_wp, p.Y_pq, p.Z_vp, p.Z_rp) == (-p.Z_wdot, -p.Z_qdot, p.Y_vdot, p.Y_rdot)
    assert (p.M_vp, p.N_wp) == (-p.Y_rdot, p.Z_qdot)
    assert p.M_rp == -p.N_pq


def test_kernels_reject_bad_inputs() -> None:
    states, cmd = np.zeros((2, dyn.STATE_SIZE)), np.zeros((2, 3))
    with pytest.raises(ValueError):
        dyn.step_fleet(states, cmd, 0.01, P[:-1].copy(), NO_CURRENT, 1)
    with pytest.raises(ValueError):
        dyn.step_fleet(states, np.zeros((3, 3)), 0.01, P, NO_CURRENT, 1)
    with pytest.raises(ValueError):
        dyn.step_fleet(states, cmd, 0.5, P, NO_CURRENT, 1)  # h > 2 tau_delta
    dyn.step_fleet(states, cmd, 0.5, P, NO_CURRENT, 10)
    assert np.all(states == 0.0)  # at rest, neutral, level: an exact equilibrium


# --- sensors --------------------------------------------------------------------------------------

def test_quaternion_matches_the_dynamics_rotation() -> None:
    rng = np.random.default_rng(1)
    for phi, theta, psi in rng.uniform(-1.5, 1.5, (20, 3)):
        w, x, y, z = euler_to_quaternion(phi, theta, psi)
        assert w * w + x * x + y * y + z * z == pytest.approx(1.0)
        r_q = np.array([
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ])
        # Columns of the kinematic rotation, read from the dynamics: p_dot for v = e_k.
        for k in range(3):
            s = _state(phi=phi, theta=theta, psi=psi)
            s[dyn.IU + k] = 1.0
            col = dyn.derivative(s, np.zeros(3), P, NO_CURRENT)[:3]
            assert col == pytest.approx(r_q[:, k], abs=1e-12)
    assert euler_to_quaternion(0.0, 0.0, math.pi / 2) == pytest.approx(
        (math.sqrt(0.5), 0.0, 0.0, math.sqrt(0.5)))


def test_sensor_noise_is_off_by_default_and_reproducible_when_on() -> None:
    readings = tuple(np.zeros((4000, 3)) for _ in range(5))
    off = SensorNoise().apply(*readings)
    assert all(a is b for a, b in zip(off, readings, strict=True))
    first = SensorNoise(enabled=True, seed=7).apply(*readings)
    second = SensorNoise(enabled=True, seed=7).apply(*readings)
    other = SensorNoise(enabled=True, seed=8).apply(*readings)
    for a, b, c in zip(first, second, other, strict=True):
        assert np.array_equal(a, b)
        assert not np.array_equal(a, c)
    noise = SensorNoise(enabled=True, seed=7)
    stds = (noise.std_pos, noise.std_vel, noise.std_att, noise.std_rate, noise.std_acc)
    for sample, std in zip(first, stds, strict=True):
        assert np.std(sample) == pytest.approx(std, rel=0.05)
        assert abs(np.mean(sample)) < 4.0 * std / math.sqrt(sample.size)


def test_the_noise_is_drawn_once_per_instant_however_often_a_state_is_sent() -> None:
    """The plant sends the held t = 0 state as often as the arming takes (wall time) and
    sends a state again when an answer is late: the noisy navigation of an instant is the same
    every time, and what comes after does not depend on how often it was sent."""
    def world() -> World:
        return World(parse_scenario({"path": [[0, 0, 10], [100, 0, 10]], "speed": 1.5,
                                     "vehicles": [{"id": 1}, {"id": 2, "offset": [0, 10, 0]}],
                                     "sensors": {"noise": True, "seed": 5}}))

    held_long, held_short = world(), world()
    first = held_long.navigation(0)
    for _ in range(5):  # the held clock, resends
        assert held_long.navigation(0) == first
    assert held_short.navigation(0) == first
    for w in (held_long, held_short):
        w.set_command(0, 0.1, -0.2, 0.8)
        w.advance(0.01)
    after = held_long.navigation(10_000)
    assert after == held_short.navigation(10_000)
    ideal = dyn.navigation_rows(held_long.states, held_long.cmd, held_long.params,
                                held_long.current).tolist()
    assert after != ideal and after[0][0] == pytest.approx(ideal[0][0], abs=1.0)  # noisy

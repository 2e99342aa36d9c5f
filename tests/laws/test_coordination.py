"""Coordination law (3.51), neighbour estimate, linkage graph and speed conditions, and a
point-mass formation over the simulated lossy, delayed acoustic link."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pytest

from autopilot.neighbours import NeighbourEstimator
from comms.config import parse_comms
from comms.medium import Medium
from comms.memory_network import MemoryNetwork
from comms.modem import Modem
from laws.coordination import (
    commanded_speed_and_rate,
    coordination_sum,
    g,
    g_prime,
)
from laws.linkage import (
    connected_components,
    gamma_matrix,
    validate_gamma,
    validate_speed,
)


# -- g ---------------------------------------------------------------------------------------
def test_g_properties():
    a = 1.0
    assert g(0.0, a) == 0.0
    assert g_prime(0.0, a) == pytest.approx(2 * a / math.pi)
    xs = np.linspace(-50, 50, 1001)
    values = [g(x, a) for x in xs]
    assert all(np.diff(values) > 0)  # increasing
    assert all(g(-x, a) == -g(x, a) for x in xs)  # odd
    assert g(1.0, 2.0) == pytest.approx(1.0)  # 2*2/pi * pi/4
    for x in (1e3, 1e16, 1e300, math.inf):
        assert 0 < g(x, 1.5) <= 1.5 and g(-x, 1.5) >= -1.5  # |g| <= a, even where atan saturates
    for x in (-3.0, -0.2, 0.0, 0.7, 4.0):
        h = 1e-6
        assert g_prime(x, 1.3) == pytest.approx((g(x + h, 1.3) - g(x - h, 1.3)) / (2 * h), rel=1e-6)


# -- law (3.51) --------------------------------------------------------------------------------
def _u_c(u_d: float, a: float, xi_own: float, neighbours) -> float:
    return commanded_speed_and_rate(u_d, a, xi_own, 0.0, [(n[0], n[1], 0.0) for n in neighbours])[0]


def test_commanded_speed_by_hand():
    # S = 4 (10 - 9.5) + 4 (10 - 10.25) = 1; g(1) = 2/pi * pi/4 = 0.5
    neighbours = [(4.0, 9.5, 2.0), (4.0, 10.25, 2.0)]
    assert coordination_sum(10.0, neighbours) == pytest.approx(1.0)
    # rate: -g'(1) * sum gamma (2.1 - 2.0) = -(1/pi) * 0.8
    u_c, u_c_dot = commanded_speed_and_rate(2.0, 1.0, 10.0, 2.1, neighbours)
    assert u_c == pytest.approx(1.5) and u_c_dot == pytest.approx(-0.8 / math.pi)
    assert commanded_speed_and_rate(2.0, 1.0, 10.0, 2.1, neighbours, u_d_dot=0.1)[1] == \
        pytest.approx(0.1 - 0.8 / math.pi)
    assert commanded_speed_and_rate(2.0, 1.0, 3.0, 2.0, [], 0.1) == (2.0, 0.1)  # no neighbour
    # behind its neighbours a vehicle speeds up, ahead it slows down, within (u_d - a, u_d + a)
    assert 2.0 < _u_c(2.0, 1.0, 0.0, [(4.0, 100.0)]) < 3.0
    assert 1.0 < _u_c(2.0, 1.0, 100.0, [(4.0, 0.0)]) < 2.0
    assert _u_c(2.0, 1.0, 1e300, [(4.0, 0.0)]) >= 1.0
    with pytest.raises(ValueError, match="not finite"):
        _u_c(2.0, 1.0, math.nan, [(4.0, 0.0)])


@dataclass(frozen=True)
class S:
    sender: int
    seq: int
    t: float
    xi: float


def test_estimator_dead_reckons_at_u_d_and_matches_the_pure_law():
    est = NeighbourEstimator({2: 4.0, 3: 4.0, 4: 0.0}, timeout=5.0)
    assert est.neighbours == (2, 3)
    events = est.update(10.0, [S(2, 0, 9.5, 100.0), S(3, 0, 9.0, 90.0)])
    assert [(e.sender, e.kind) for e in events] == [(2, "live"), (3, "live")]
    u_d = 2.0
    assert est.estimate(2, 10.0, u_d) == pytest.approx(101.0)  # 100 + 2 * 0.5
    assert est.estimate(3, 10.0, u_d) == pytest.approx(92.0)
    terms = est.terms(10.0, u_d)
    u_c, u_c_dot = est.command(10.0, u_d, 1.0, 95.0, 2.3)
    # By hand: S = 4 (95 - 101) + 4 (95 - 92) = -12, u_c = u_d - g(S),
    # u_c_dot = -g'(S) sum gamma (2.3 - u_d)
    assert [t[:2] for t in terms] == [(4.0, pytest.approx(101.0)), (4.0, pytest.approx(92.0))]
    assert u_c == pytest.approx(u_d - g(-12.0, 1.0))
    assert u_c_dot == pytest.approx(-g_prime(-12.0, 1.0) * 4.0 * 2.0 * (2.3 - u_d))
    naive = NeighbourEstimator({2: 4.0}, timeout=5.0, dead_reckoning=False)
    naive.update(10.0, [S(2, 0, 9.5, 100.0)])
    assert naive.estimate(2, 10.0, u_d) == 100.0


def test_estimator_equilibrium_is_exact_with_old_samples():
    # Formation at u_d with zero formation error: whatever the sample ages, u_c = u_d.
    u_d, t = 2.0, 50.0
    est = NeighbourEstimator({2: 4.0, 3: 1.0}, timeout=10.0)
    est.update(t, [S(2, 0, t - 3.7, u_d * (t - 3.7)), S(3, 0, t - 0.4, u_d * (t - 0.4))])
    u_c, u_c_dot = est.command(t, u_d, 1.0, u_d * t, u_d)
    assert u_c == pytest.approx(u_d, abs=1e-12) and u_c_dot == pytest.approx(0.0, abs=1e-12)


def test_estimator_rejects_replays_unknown_and_times_out():
    est = NeighbourEstimator({2: 4.0}, timeout=2.0)
    est.update(1.0, [S(2, 5, 1.0, 1.0)])
    est.update(1.1, [S(2, 5, 1.0, 1.0), S(2, 4, 0.9, 0.0), S(7, 0, 1.0, 0.0), S(1, 0, 1.0, 0.0)])
    assert est.rejected_stale == {2: 2}
    assert est.rejected_unknown == {7: 1, 1: 1}
    assert est.estimate(2, 1.0, 0.0) == 1.0  # the replay did not overwrite the newest sample
    assert est.update(3.0, []) == []  # 2.0 s of silence: not yet more than the timeout
    (ev,) = est.update(3.01, [])
    assert (ev.t, ev.sender, ev.kind, ev.last_sample_t) == (3.01, 2, "timeout", 1.0)
    assert est.live == () and est.command(3.01, 2.0, 1.0, 50.0, 2.0) == (2.0, 0.0)
    # a restarted sender (seq from 0 again, newer time) is taken back after the timeout
    (ev,) = est.update(4.0, [S(2, 0, 4.0, 8.0)])
    assert ev.kind == "live" and est.live == (2,)
    est.update(4.1, [S(2, 0, 4.1, 8.2)])  # ... but while live, seq must grow
    assert est.rejected_stale == {2: 3}


def test_estimator_gamma_changes_at_run_time():
    est = NeighbourEstimator({2: 4.0}, timeout=5.0)
    est.update(1.0, [S(2, 0, 1.0, 0.0)])
    est.set_gamma(2, 1.0)  # S = 1 * (1 - 0) = 1, g(1) = 0.5
    assert est.command(1.0, 2.0, 1.0, 1.0, 2.0)[0] == pytest.approx(1.5)
    est.set_gamma(3, 2.0)
    assert est.neighbours == (2, 3) and est.live == (2,)
    est.set_gamma(2, 0.0)
    assert est.neighbours == (3,) and est.command(1.0, 2.0, 1.0, 1.0, 2.0) == (2.0, 0.0)
    with pytest.raises(ValueError, match="finite and >= 0"):
        est.set_gamma(3, -1.0)


# -- graph -----------------------------------------------------------------------------------
def laplacian(gamma: np.ndarray) -> np.ndarray:
    """Gamma of (3.54): row sums of gamma on the diagonal, -gamma_ij off it (the condition of
    Theorem 3.5 that laws.linkage checks as connectivity)."""
    return np.diag(gamma.sum(axis=1)) - gamma


def test_gamma_matrix_and_laplacian():
    gamma = gamma_matrix([1, 2, 3], [(1, 2, 4.0), (3, 1, 2.0)])
    assert np.array_equal(gamma, [[0, 4, 2], [4, 0, 0], [2, 0, 0]])
    lap = laplacian(gamma)
    assert np.array_equal(lap, [[6, -4, -2], [-4, 4, 0], [-2, 0, 2]])
    assert np.allclose(lap @ np.ones(3), 0.0)  # Gamma v_1 = 0 (Section 3.5)
    validate_gamma(gamma, [1, 2, 3])  # connected: no error
    validate_gamma(np.zeros((1, 1)))  # a single vehicle
    with pytest.raises(ValueError, match="vehicle 9"):
        gamma_matrix([1, 2], [(1, 9, 1.0)])
    with pytest.raises(ValueError, match="listed twice"):
        gamma_matrix([1, 2], [(1, 2, 1.0), (2, 1, 3.0)])
    with pytest.raises(ValueError, match="duplicate"):
        gamma_matrix([1, 1], [])


def test_validate_gamma_disconnected_names_components():
    ids = [1, 2, 3, 4, 5]
    gamma = gamma_matrix(ids, [(1, 2, 4.0), (2, 3, 4.0), (4, 5, 1.0)])
    with pytest.raises(ValueError, match=r"disconnected.*multiplicity 2.*\{1, 2, 3\} and \{4, 5\}"):
        validate_gamma(gamma, ids)
    # the multiplicity named is the one of the Laplacian's zero eigenvalue
    eig = np.linalg.eigvalsh(laplacian(gamma))
    assert np.sum(np.abs(eig) < 1e-9) == len(connected_components(gamma)) == 2


@pytest.mark.parametrize(
    "gamma, pattern",
    [
        (np.zeros((2, 3)), "square"),
        (np.array([[0, math.nan], [math.nan, 0]]), "not finite"),
        (np.array([[0, -1.0], [-1.0, 0]]), r"gamma\[1,2\] = -1 is negative"),
        (np.array([[1.0, 1.0], [1.0, 0]]), r"gamma\[1,1\] = 1.*linked to itself"),
        (np.array([[0, 4.0], [3.0, 0]]), r"not symmetric: gamma\[1,2\] = 4 but gamma\[2,1\] = 3"),
    ],
)
def test_validate_gamma_failures(gamma, pattern):
    with pytest.raises(ValueError, match=pattern):
        validate_gamma(gamma, [1, 2])


def test_validate_speed():
    validate_speed(2.0, 1.0, 0.5, 3.0)
    validate_speed(1.5, 1.0, 0.5, 3.0)  # the bounds of (3.50) are closed
    with pytest.raises(ValueError, match=r"below U_min \+ a = 0.5 \+ 1 = 1.5"):
        validate_speed(1.4, 1.0, 0.5, 3.0)
    with pytest.raises(ValueError, match=r"above U_max - a = 3 - 1 = 2"):
        validate_speed(2.5, 1.0, 0.5, 3.0)
    with pytest.raises(ValueError, match="a > 0"):
        validate_speed(2.0, 0.0, 0.5, 3.0)
    with pytest.raises(ValueError, match="finite"):
        validate_speed(math.nan, 1.0, 0.5, 3.0)


# -- point-mass formation over the acoustic link ------------------------------------------------
ACOUSTIC = {"period": 1.0, "latency": 0.5, "loss": {"model": "bernoulli", "p": 0.3}, "seed": 7}
U_D, A, DT = 2.0, 1.0, 0.05


def simulate(
    xi0: dict[int, float],
    links,
    *,
    duration=300.0,
    dead_reckoning=True,
    kill: tuple[int, float] | None = None,
):
    """x_j' = u_cj of (3.51): each vehicle has its own modem and NeighbourEstimator, over one
    medium (comms.medium) that sees the vehicles' true positions (xi, 0, 50).

    kill = (id, t): that vehicle stops (no broadcast, no motion) from time t.
    Returns (times, xi history [steps, n], events per vehicle, channels).
    """
    ids = sorted(xi0)
    gamma = gamma_matrix(ids, links)
    validate_gamma(gamma, ids)
    cfg = parse_comms(ACOUSTIC)
    net = MemoryNetwork(Medium(cfg, ids, DT))
    channels, estimators = {}, {}
    for r, j in enumerate(ids):
        weights = {i: gamma[r, c] for c, i in enumerate(ids) if gamma[r, c] > 0}
        channels[j] = Modem(cfg, j, ids, weights, net.bus(j), step=DT)
        estimators[j] = NeighbourEstimator(weights, cfg.timeout, dead_reckoning)
    xi = dict(xi0)
    u = dict.fromkeys(ids, U_D)
    events: dict[int, list] = {j: [] for j in ids}
    steps = round(duration / DT)
    history = np.empty((steps, len(ids)))
    for k in range(steps):
        t = k * DT
        positions = {j: (xi[j], 0.0, 50.0) for j in ids}
        net.deliver(t, positions)
        for j in ids:
            if kill and j == kill[0] and t >= kill[1]:
                u[j] = 0.0
                continue
            channels[j].ingest()
            events[j] += estimators[j].update(t, channels[j].take(t))
            u[j], _ = estimators[j].command(t, U_D, A, xi[j], u[j])
            data = channels[j].prepare(t, xi[j])
            if data is not None:
                channels[j].transmit(data)
        net.settle(t, positions)
        for c, j in enumerate(ids):
            history[k, c] = xi[j]
            xi[j] += u[j] * DT
    return np.arange(steps) * DT, history, events, channels


def speed_over_last(history: np.ndarray, seconds: float, cols=slice(None)) -> float:
    n = round(seconds / DT)
    return float(np.mean((history[-1, cols] - history[-1 - n, cols]) / (n * DT)))


FORMATIONS = {
    3: ({1: 0.0, 2: -20.0, 3: -20.0}, [(1, 2, 4.0), (1, 3, 4.0), (2, 3, 4.0)]),  # paper, Fig 3.4
    5: (
        {1: 0.0, 2: -20.0, 3: -20.0, 4: 15.0, 5: -5.0},
        [(1, 2, 4.0), (2, 3, 4.0), (3, 4, 4.0), (4, 5, 4.0), (5, 1, 4.0)],
    ),  # a ring
}


@pytest.mark.parametrize("n", sorted(FORMATIONS))
def test_formation_converges_at_u_d_over_lossy_delayed_link(n):
    xi0, links = FORMATIONS[n]
    _t, history, _events, channels = simulate(xi0, links)
    spread = history[-1].max() - history[-1].min()
    assert spread < 0.5, spread
    speed = speed_over_last(history, 60.0)
    assert abs(speed - U_D) < 0.02 * U_D, speed
    # the link really was lossy (30 %) and late by design, never late beyond its latency
    links_stats = [s for ch in channels.values() for s in ch.stats(300.0).links.values()]
    lost = sum(s["lost"] for s in links_stats)
    total = lost + sum(s["delivered"] for s in links_stats)
    assert 0.25 < lost / total < 0.35 and all(s["late"] == 0 for s in links_stats)


@pytest.mark.parametrize("n", sorted(FORMATIONS))
def test_naive_estimate_fails_the_speed_criterion(n):
    # The same run with xi_i_hat = xi_i(t_s): each vehicle believes it is ahead by u_d * age.
    xi0, links = FORMATIONS[n]
    _t, history, _events, _channels = simulate(xi0, links, dead_reckoning=False)
    speed = speed_over_last(history, 60.0)
    assert speed < 0.9 * U_D, speed  # far outside the 2 % of the dead-reckoning estimate


def test_dead_neighbour_is_dropped_and_the_others_go_on_at_u_d():
    xi0, links = FORMATIONS[3]
    t_kill = 100.0
    _t, history, events, _channels = simulate(xi0, links, kill=(3, t_kill))
    timeout = parse_comms(ACOUSTIC).timeout
    for j in (1, 2):
        # (five losses in a row, 0.3^5 per window, may also time a live neighbour out briefly)
        after_kill = [e for e in events[j] if e.sender == 3 and e.t >= t_kill]
        assert [e.kind for e in after_kill] == ["timeout"]  # dropped once, never back
        ev = after_kill[0]
        assert ev.last_sample_t < t_kill
        # dropped `timeout` s after the last reception (sample time + latency 0.5 s)
        assert timeout + 0.5 < ev.t - ev.last_sample_t <= timeout + 0.5 + 2 * DT
    survivors = slice(0, 2)
    assert abs(speed_over_last(history, 60.0, survivors) - U_D) < 0.02 * U_D
    assert abs(history[-1, 0] - history[-1, 1]) < 0.5

"""The analytic rates of ALOHA: the figures the tests check the simulated medium against
(comms.acoustic.mac runs the schedule and the receiver; nothing here is used by it).

Collision rate of ALOHA (the figure the tests check; README "Acoustic channel"). Frames of
airtime T, n vehicles, one frame each per period P starting at a phase uniform on [0, L),
L = P - T, independent across vehicles and periods, ranges constant over a few periods. A frame
of i sent at phase a reaches j during [a + d_ij/c, a + d_ij/c + T]; a frame of k sent at phase b
of period m overlaps it iff |m P + b - a - delta| < T with delta = (d_ij - d_kj)/c. Given a, k's
periods are independent, so

    q(delta) = E_a[ 1 - prod_m (1 - p_m(a)) ],  p_m(a) = |[0, L) & (a + delta - T - m P,
                                                          a + delta + T - m P)| / L,

the probability that k's frames overlap a given frame at j. Two closed forms:

- delta = 0 (equal delays, or all delays small against T: the paper's spacing): only k's frame
  of the same period can overlap (k's other frames start at
  least T away from that window's reach), and
  b - a has the triangular density (L - |x|)/L^2, so q0 = P(|b - a| < T) = 1 - (1 - T/L)^2;
- delta uniform over the period (delays spread over P): the window (a - T, a + T) is uniform
  relative to k's periods; k's starts have mean density 1/P, so E[N] = 2T/P; two of them fit only
  when the window covers the end of one period's start range and the next one's beginning,
  x = c - (P - 2T) uniform on (0, T), probability (T - x) x / L^2, so
  q_u = 2T/P - (1/P) int_0^T (T - x) x dx / L^2 = 2T/P - T^3 / (6 P L^2).

The receiver's own frames obey the same law with delta = d_ij / c, so a frame is lost to
half-duplex with probability q_hd = q(d_ij/c) and, not so, to a collision with probability
1 - prod_k (1 - q(delta_k)) over the n - 2 other vehicles (independent): with equal ranges
P_hd = q_hd, P_col = (1 - q_hd)(1 - (1 - q0)^(n-2)). :func:`aloha_overlap_probability`
evaluates q(delta), continuous (a quadrature over a) or on the control-step grid h (frames leave
at the first step at or after their time: exact sums). With TDMA slots sized by
:func:`comms.acoustic.mac.check_tdma`, frames never overlap: P_hd = P_col = 0.
"""

from __future__ import annotations

import math

import numpy as np


def _grid_phase_pmf(period: float, spread: float, step: float) -> dict[float, float]:
    """Where a frame scheduled uniformly on [0, spread) of its period leaves, on a step grid:
    {offset from the period start: probability} (it leaves at the first step at or after)."""
    pmf: dict[float, float] = {}
    k = 0
    while k * step < spread + step:
        lo, hi = max((k - 1) * step, 0.0), min(k * step, spread)
        if hi > lo:
            pmf[round(k * step, 12)] = (hi - lo) / spread
        k += 1
    return pmf


def aloha_overlap_probability(airtime: float, period: float, step: float = 0.0,
                              shift: float = 0.0) -> float:
    """q(delta): probability that one vehicle's ALOHA frames overlap a given frame at a receiver
    (module docstring), the given frame arriving ``shift`` s later than the interferer's would
    for the same send time (the difference of their delays; for half-duplex, the frame's
    delay). step 0: continuous phases (a quadrature over the given frame's phase); step > 0:
    send times on that grid (exact sums)."""
    t, p = airtime, period
    spread = p - t
    if step > 0.0:
        pmf = _grid_phase_pmf(p, spread, step)
        offsets = np.array(list(pmf))
        probs = np.array(list(pmf.values()))
        phases, weights = offsets, probs
    else:
        n = 4000
        phases = (np.arange(n) + 0.5) * spread / n
        weights = np.full(n, 1.0 / n)
    none = np.ones_like(phases)
    centre = phases + shift
    for m in range(math.floor((shift - t) / p) - 1, math.floor((spread + shift + t) / p) + 2):
        if step > 0.0:
            dist = np.abs(m * p + offsets[None, :] - centre[:, None])
            inside = ((dist < t - 1e-12) * probs[None, :]).sum(axis=1)
        else:
            lo = np.clip(centre - t - m * p, 0.0, spread)
            hi = np.clip(centre + t - m * p, 0.0, spread)
            inside = (hi - lo) / spread
        none *= 1.0 - inside
    return float(np.sum(weights * (1.0 - none)))


def aloha_loss_rates(airtime: float, period: float, n_vehicles: int, step: float = 0.0,
                     delay: float = 0.0) -> tuple[float, float]:
    """(P_half_duplex, P_collision) of one frame at one receiver under ALOHA (no capture) when
    every sender is at the same range (propagation ``delay`` s): q(delay) and
    (1 - q(delay)) (1 - (1 - q(0))^(n-2))."""
    q_hd = aloha_overlap_probability(airtime, period, step, delay)
    q = aloha_overlap_probability(airtime, period, step, 0.0)
    return q_hd, (1.0 - q_hd) * (1.0 - (1.0 - q) ** max(n_vehicles - 2, 0))

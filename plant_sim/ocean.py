"""The ocean current the plant applies: constant, or a first-order Gauss-Markov process.

Fossen, Handbook of Marine Craft Hydrodynamics and Motion Control (2nd ed., Wiley 2021), ch. 8
(ocean currents) models the current speed V_c
as a first-order Gauss-Markov process, V_c' + mu V_c = w with w Gaussian white noise and V_c kept
within [V_min, V_max], and the current's direction likewise. Here each of the three quantities
(horizontal speed V, horizontal direction alpha, vertical velocity w_c) is such a process around
its mean m with time constant T = 1/mu and stationary standard deviation s:

    x' = -(x - m) / T + sqrt(2 s^2 / T) n(t)                                       (GM-1)

integrated exactly over each plant step h (an Ornstein-Uhlenbeck step, so the statistics do not
depend on the control rate):

    x_{k+1} = m + e^{-h/T} (x_k - m) + s sqrt(1 - e^{-2h/T}) n_k,  n_k ~ N(0, 1)       (GM-2)

then V is clipped to [0, speed_max] (Fossen's saturation). The current in NED is
V_c = (V cos(alpha), V sin(alpha), w_c), alpha the direction the water flows towards, clockwise
from north. The draws come from numpy's PCG64 seeded by ``ocean.gauss_markov.seed`` in a fixed
order (three a step), so a run is a function of its scenario. The plant holds the current over
each step, as it holds the actuator commands; the added-mass reaction to the current's own
acceleration (|V_c'| ~ s / sqrt(T), ~1e-3 m/s^2 for the defaults) is neglected (the dynamics
use the relative-velocity form of a constant current, plant_sim.dynamics).
"""

from __future__ import annotations

import math

import numpy as np

from scenario.model import GaussMarkov


class OceanCurrent:
    """The current the plant applies, advanced once per plant step (:meth:`step`)."""

    def __init__(self, constant: tuple[float, float, float] = (0.0, 0.0, 0.0),
                 gauss_markov: GaussMarkov | None = None) -> None:
        self.gm = gauss_markov
        if gauss_markov is None:
            self.ned = np.asarray(constant, dtype=float)
            return
        g = gauss_markov
        self._rng = np.random.default_rng(g.seed)
        self._state = [g.speed, math.radians(g.direction), g.vertical]
        self._mean = (g.speed, math.radians(g.direction), g.vertical)
        self._sigma = (g.speed_sigma, math.radians(g.direction_sigma), g.vertical_sigma)
        self.ned = np.zeros(3)
        self._update_ned()

    @property
    def varying(self) -> bool:
        return self.gm is not None

    def step(self, h: float) -> np.ndarray:
        """Advance the process by ``h`` s of simulated time by (GM-2); the NED current (3,)."""
        g = self.gm
        if g is None:
            return self.ned
        decay = math.exp(-h / g.time_constant)
        spread = math.sqrt(max(0.0, 1.0 - decay * decay))
        n = self._rng.standard_normal(3)
        for i in range(3):
            m = self._mean[i]
            self._state[i] = m + decay * (self._state[i] - m) + self._sigma[i] * spread * n[i]
        self._state[0] = min(max(self._state[0], 0.0), g.speed_max)
        self._update_ned()
        return self.ned

    def _update_ned(self) -> None:
        speed, alpha, vertical = self._state
        self.ned[0] = speed * math.cos(alpha)
        self.ned[1] = speed * math.sin(alpha)
        self.ned[2] = vertical

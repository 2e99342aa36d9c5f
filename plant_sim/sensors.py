"""Sensor side of the plant: attitude quaternion and an optional white-noise model.

The plant reports an ideal navigation solution (docs/INTERFACES.md); SensorNoise lets a scenario add
zero-mean white Gaussian noise to it, reproducibly from a seed. It is off by default.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numba import njit
from numpy.typing import ArrayLike


@njit(cache=True)  # also called per vehicle inside plant_sim.dynamics.navigation_rows
def euler_to_quaternion(phi: ArrayLike, theta: ArrayLike,
                        psi: ArrayLike) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Unit quaternion (w, x, y, z) of the body -> NED rotation R = Rz(psi) Ry(theta) Rx(phi).

    This is the ZYX convention of plant_sim.dynamics and of MAVLink ODOMETRY.q
    (ATTITUDE_QUATERNION likewise).
    Works elementwise on scalars or arrays (compiled per argument type on first use). No sign
    normalization is applied (q and -q are the same rotation).
    """
    hp, ht, hs = np.multiply(phi, 0.5), np.multiply(theta, 0.5), np.multiply(psi, 0.5)
    cp, sp = np.cos(hp), np.sin(hp)
    ct, st = np.cos(ht), np.sin(ht)
    cs, ss = np.cos(hs), np.sin(hs)
    w = cp * ct * cs + sp * st * ss
    x = sp * ct * cs - cp * st * ss
    y = cp * st * cs + sp * ct * ss
    z = cp * ct * ss - sp * st * cs
    return w, x, y, z


@dataclass
class SensorNoise:
    """Zero-mean white Gaussian noise on the navigation outputs, off unless ``enabled``.

    Standard deviations (per axis, per sample): position std_pos (m), body velocity std_vel (m/s),
    Euler angles std_att (rad), body rates std_rate (rad/s), specific force std_acc (m/s^2).
    Samples come from numpy.random.Generator(PCG64(seed)), so a run is reproducible; the stream
    depends on the order and shapes of apply() calls. The defaults are loosely those of a
    DVL-aided INS; they are not from the paper (which assumes perfect measurements).
    """

    enabled: bool = False
    seed: int = 0
    std_pos: float = 0.1
    std_vel: float = 0.01
    std_att: float = 0.002
    std_rate: float = 0.001
    std_acc: float = 0.01
    _rng: np.random.Generator = field(init=False, repr=False)

    def __post_init__(self) -> None:
        for name in ("std_pos", "std_vel", "std_att", "std_rate", "std_acc"):
            if not getattr(self, name) >= 0.0:
                raise ValueError(f"SensorNoise.{name} must be >= 0")
        self._rng = np.random.default_rng(self.seed)

    def apply(self, pos: np.ndarray, vel: np.ndarray, att: np.ndarray, rate: np.ndarray,
              acc: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray,
                                        np.ndarray]:
        """Noisy copies of (pos, vel, att, rate, acc), each any shape (typically (N, 3)).

        Disabled: returns the inputs themselves, unchanged and uncopied.
        """
        if not self.enabled:
            return pos, vel, att, rate, acc
        rng = self._rng
        return (pos + rng.normal(0.0, self.std_pos, np.shape(pos)),
                vel + rng.normal(0.0, self.std_vel, np.shape(vel)),
                att + rng.normal(0.0, self.std_att, np.shape(att)),
                rate + rng.normal(0.0, self.std_rate, np.shape(rate)),
                acc + rng.normal(0.0, self.std_acc, np.shape(acc)))

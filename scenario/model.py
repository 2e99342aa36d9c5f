"""The resolved scenario: plain frozen dataclasses, every default filled in.

:func:`scenario.loader.load_scenario` builds one from a YAML file; the defaults are
:mod:`scenario.defaults`. The geodetic origin is :class:`geometry.geodesy.Origin`, the same
class the autopilot converts global waypoints with.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from comms.config import LinkConfig
from geometry.geodesy import Origin
from laws.linkage import gamma_matrix
from scenario.defaults import MIN_SEPARATION, START_U, default
from scenario.sensors import Sensors

__all__ = ["GUIDANCE", "Controller", "FormationSpec", "GaussMarkov", "Link", "Origin", "Point",
           "Scenario", "Sensors", "Start", "VehicleSpec"]

Point = tuple[float, float, float]
Link = tuple[int, int, float]


@dataclass(frozen=True)
class FormationSpec:
    """The formation of (3.51): bound ``a`` of g and the linkage weights gamma_ij = gamma_ji."""

    a: float
    links: tuple[Link, ...]

    def gamma(self, ids: Sequence[int]) -> np.ndarray:
        """The symmetric weight matrix [gamma_ij] in the order of ``ids``."""
        return gamma_matrix(list(ids), list(self.links))

    def weight(self, j: int, i: int) -> float:
        """gamma_ji (0 when the pair is not linked)."""
        for a, b, w in self.links:
            if {a, b} == {i, j}:
                return w
        return 0.0

    def neighbours(self, j: int) -> frozenset[int]:
        """The vehicles i with gamma_ji > 0: those whose along-path positions (3.51) j uses."""
        return frozenset(b if a == j else a for a, b, w in self.links if w > 0 and j in (a, b))


@dataclass(frozen=True)
class Controller:
    """Cross-track controller gains, LOS lookahead Delta (3.16) and speed envelope (3.49)."""

    k_u: float = default("controller.k_u")
    k_theta: float = default("controller.k_theta")
    k_q: float = default("controller.k_q")
    k_psi: float = default("controller.k_psi")
    k_r: float = default("controller.k_r")
    lookahead: float = default("controller.lookahead")
    u_min: float = default("controller.u_min")
    u_max: float = default("controller.u_max")
    guidance: str = "los"
    sigma_y: float = default("controller.sigma_y")
    sigma_z: float = default("controller.sigma_z")


GUIDANCE = ("los", "ilos")
"""``controller.guidance``: the paper's LOS (3.16), or integral LOS (laws.ilos); the parameter
LOS_GUIDE holds the index."""


@dataclass(frozen=True)
class GaussMarkov:
    """``ocean.gauss_markov``: a first-order Gauss-Markov current (plant_sim.ocean; SI units,
    degrees). speed, speed_sigma, speed_max: mean, stationary std and upper clip of the
    horizontal speed (m/s); direction, direction_sigma: mean and std of the direction the water
    flows towards (deg clockwise from north); vertical, vertical_sigma: mean and std of the
    vertical velocity (m/s, down positive); time_constant T = 1/mu (s); seed of the draws."""

    speed: float = 0.3
    speed_sigma: float = 0.05
    speed_max: float = 0.4
    direction: float = 90.0
    direction_sigma: float = 10.0
    vertical: float = 0.0
    vertical_sigma: float = 0.0
    time_constant: float = 300.0
    seed: int = 1

    def max_speed(self) -> float:
        """Largest current speed the process reaches (m/s): the horizontal clip and a
        four-sigma vertical excursion."""
        return math.hypot(self.speed_max, abs(self.vertical) + 4.0 * self.vertical_sigma)


@dataclass(frozen=True)
class Start:
    """Initial along-path position x(0), cross-track errors (e_y(0), e_z(0)) and surge u(0)."""

    along: float = 0.0
    cross_track: tuple[float, float] = (0.0, 0.0)
    u: float = START_U


@dataclass(frozen=True)
class VehicleSpec:
    """One vehicle: system id, formation offset (D_x, D_y, D_z) in the path frame, start."""

    id: int
    offset: Point = (0.0, 0.0, 0.0)
    start: Start = Start()


@dataclass(frozen=True)
class Scenario:
    """A resolved scenario: every key of the file, every default filled in."""

    name: str
    duration: float
    vehicle: str
    control_rate: float
    origin: Origin
    path: tuple[Point, ...]
    speed: float
    formation: FormationSpec
    controller: Controller
    vehicles: tuple[VehicleSpec, ...]
    comms: LinkConfig
    ocean_current: Point
    sensors: Sensors
    nominal: tuple[tuple[str, float], ...] = ()
    """Overrides of the autopilots' nominal design model (a configured model mismatch)."""
    ocean_gauss_markov: GaussMarkov | None = None
    """The varying current (``ocean.gauss_markov``); None: the constant ``ocean_current``."""
    turn_radius: float = 0.0
    """Radius R (m) of the reference path's turn arcs at level corners (geometry.turn_path);
    0: sharp corners."""
    min_separation: float = MIN_SEPARATION
    """``safety.min_separation`` (m): the closest two vehicles may come, planned (the loader,
    scenario.separation) and true (the plant's watch, plant_sim.separation)."""
    notes: tuple[str, ...] = field(default=(), compare=False)
    """What the loader chose that a user should know (e.g. sharp corners as a fallback):
    printed on stderr and written as comments into the resolved scenario.yaml."""
    navigation: str = "ideal"
    """``navigation``: ``ideal`` (the plant's true state) or ``ins`` (scenario.sensors)."""
    seabed_depth: float | None = None
    """``seabed.depth`` (m): a flat seabed at this down; None: no seabed (bottomless)."""

    def max_current(self) -> float:
        """The fastest the current gets (m/s)."""
        if self.ocean_gauss_markov is not None:
            return self.ocean_gauss_markov.max_speed()
        return math.sqrt(sum(c * c for c in self.ocean_current))

    @property
    def ids(self) -> tuple[int, ...]:
        return tuple(v.id for v in self.vehicles)

    def vehicle_spec(self, sysid: int) -> VehicleSpec:
        for v in self.vehicles:
            if v.id == sysid:
                return v
        raise KeyError(sysid)

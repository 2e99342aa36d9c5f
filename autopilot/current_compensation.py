"""Guidance in a current, one vehicle: integral LOS (laws.ilos) and the current estimate
(autopilot.current_observer) wired into the control step; no I/O.

With ``LOS_GUIDE`` = 1 each step (:meth:`CurrentCompensation.prepare`) advances the current
observer with the previous step's actuator command, carries the integrals into the path frame of
this step, advances them, and hands the laws the integral terms and the velocity through the water
nu_r = nu - R^T V_c_hat. Carrying: the integral terms hold the crab the current needs in the
path frame, so when the frame turns (at a sharp corner, or continuously on a turn arc) each term
moves by the change of its equilibrium value (laws.ilos.seed_from_current) for the current
estimate seen from the new frame instead of the old one; what the integral learnt beyond the
estimate (model error) is kept. On a straight line the frame does not turn and the integrals are
pure ILOS. With
``LOS_GUIDE`` = 0 (the paper's LOS) it does nothing: the laws run exactly as the paper states
them, without a current estimate.
"""

from __future__ import annotations

from autopilot.current_observer import CurrentObserver, relative_velocity
from autopilot.navigation import NavState
from autopilot.path import PathState
from geometry.rotations import Rot, Vec3
from laws.cross_track import IntegralLos
from laws.ilos import IlosState, seed_from_current
from laws.nominal_model import NominalModel


class CurrentCompensation:
    """ILOS state and current observer of one vehicle."""

    def __init__(self, model: NominalModel) -> None:
        self.enabled = False
        self.sigma_y = self.sigma_z = 0.0
        self.delta = 20.0
        self.observer = CurrentObserver(model)
        self.ilos = IlosState()
        self._t: float | None = None
        self._frame: Rot | None = None  # R_p^T of the previous step (rows: path axes in NED)
        self._physical: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def configure(self, enabled: bool, sigma_y: float, sigma_z: float, delta: float,
                  model: NominalModel) -> None:
        self.enabled, self.sigma_y, self.sigma_z, self.delta = enabled, sigma_y, sigma_z, delta
        self.observer.model = model

    def start(self) -> None:
        """A mission (re)starts: integrals and estimate from zero."""
        self.observer.reset()
        self.ilos = IlosState()
        self._t = None
        self._frame: Rot | None = None
        self._physical = (0.0, 0.0, 0.0)

    def prepare(self, nav: NavState, ps: PathState,
                speed: float) -> tuple[IntegralLos | None, Vec3 | None]:
        """(integral LOS terms, nu_r) for this step's laws, or (None, None) when disabled.

        ``speed``: the speed through the water the vehicle is commanded (for the crab angles).
        """
        if not self.enabled:
            return None, None
        current = self.observer.update(nav, self._physical)
        frame = _path_axes(ps.R_pb, nav.R_nb)
        if self._frame is not None and frame != self._frame:
            new = seed_from_current(_apply(frame, current), speed, self.delta)
            old = seed_from_current(_apply(self._frame, current), speed, self.delta)
            self.ilos.c_y += new[0] - old[0]
            self.ilos.c_z += new[1] - old[1]
        self._frame = frame
        if self._t is not None:
            self.ilos.step(ps.e_y, ps.e_z, self.sigma_y, self.sigma_z, self.delta,
                           nav.t - self._t)
        self._t = nav.t
        il = IntegralLos(self.sigma_y, self.ilos.c_y, self.sigma_z, self.ilos.c_z)
        return il, relative_velocity(nav, current)

    def commanded(self, physical: tuple[float, float, float]) -> None:
        """The actuator command (T, delta_s, delta_r) sent this step (held until the next)."""
        self._physical = physical

    def telemetry(self) -> list[tuple[bytes, float]]:
        """NAMED_VALUE_FLOAT values: the current estimate (NED m/s) and the integral terms (m)."""
        if not self.enabled:
            return []
        n, e, d = self.observer.current
        return [(b"cur_n", n), (b"cur_e", e), (b"cur_d", d),
                (b"ilos_y", self.ilos.c_y), (b"ilos_z", self.ilos.c_z)]


def _path_axes(r_pb: Rot, r_nb: Rot) -> Rot:
    """R_p^T = R_pb R_nb^T: its rows are the path frame's axes in NED, rounded so that the
    frame of a straight line compares equal from step to step."""
    return tuple(tuple(round(sum(r_pb[i][k] * r_nb[j][k] for k in range(3)), 9)  # type: ignore
                       for j in range(3)) for i in range(3))


def _apply(m: Rot, v: Vec3) -> Vec3:
    return (m[0][0] * v[0] + m[0][1] * v[1] + m[0][2] * v[2],
            m[1][0] * v[0] + m[1][1] * v[1] + m[1][2] * v[2],
            m[2][0] * v[0] + m[2][1] * v[1] + m[2][2] * v[2])

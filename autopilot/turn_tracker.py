"""The path tracker of a vehicle on a path with turn arcs (geometry.turn_path).

Same interface as :class:`autopilot.path.PathTracker` (``update`` -> a PathState, ``offset``,
``k``, ``reset``), so the control step does not change; its :class:`TurnState` adds what an arc
needs: the speed factor kappa_j = R_j / R of (TURN-2) that scales the commanded speed, and the
turn rate of the path frame per unit of along-curve speed, sign / rho, so that
omega_p = sign x_dot / rho for laws.cross_track. Both states say how their path parameter moves
(``path_rates``) and what the reference's commanded speed is for this vehicle (``own_speed``), so
the control step needs no test for the kind of path. ``k`` is the segment of the waypoint path
(MISSION_CURRENT, NAV_CONTROLLER_OUTPUT): on an arc, the incoming segment until the arc's middle,
where the corner's waypoint counts as reached, then the outgoing one.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from autopilot.path import PathState, PathTracker, attitude_in_frame
from geometry.path import Path
from geometry.rotations import Rot, rotation_to_euler
from geometry.turn_path import Arc, TurnPath, locate, segment_of, speed_factor


@dataclass(slots=True)
class TurnState(PathState):
    """PathState plus kappa (TURN-2) and the frame's turn rate per speed (1/m)."""

    kappa: float = 1.0
    turn_rate_per_speed: float = 0.0

    def path_rates(self, u: float, v: float, w: float) -> tuple[float, float]:
        """(rate of the reference's path parameter, omega_p) for body velocity (u, v, w): on an
        arc the reference's arc is 1 / kappa times this vehicle's (TURN-2), so it moves at
        x_dot / kappa, and the frame turns at sign x_dot / rho."""
        a = self.R_pb[0]
        x_dot = a[0] * u + a[1] * v + a[2] * w
        return x_dot / self.kappa, self.turn_rate_per_speed * x_dot

    def own_speed(self, u_c: float, u_c_dot: float) -> tuple[float, float]:
        """The reference's commanded speed and its rate as this vehicle's: kappa times each
        (TURN-2), an outer arc is flown faster."""
        kappa = self.kappa
        return kappa * u_c, kappa * u_c_dot


class TurnTracker:
    """Active piece of one vehicle on a :class:`TurnPath`; only moves forward."""

    def __init__(self, turn_path: TurnPath, offset: Sequence[float] = (0.0, 0.0, 0.0)) -> None:
        self.turn_path = turn_path
        self.path = turn_path.path
        self.offset = tuple(float(c) for c in offset)
        self._index = 0
        self._k = 0

    @property
    def k(self) -> int:
        return self._k

    def reset(self, k: int = 0) -> None:
        """Make segment ``k``'s line active."""
        for i, p in enumerate(self.turn_path.pieces):
            if not isinstance(p, Arc) and p.k == k:
                self._index, self._k = i, k
                return
        raise ValueError(f"segment index {k} out of range 0..{len(self.path.segments) - 1}")

    def update(self, pos_ned: Sequence[float], R_nb: Rot) -> TurnState:
        loc = locate(self.turn_path, self._index, pos_ned)
        self._index = loc.index
        piece = self.turn_path.pieces[loc.index]
        k_old = self._k
        k = max(segment_of(self.turn_path, loc), k_old)
        self._k = k
        reached = tuple(range(k_old + 1, k + 1))
        dx, dy, dz = self.offset
        r_pb = attitude_in_frame(loc.x_axis, loc.y_axis, loc.z_axis, R_nb)
        phi, theta, psi = rotation_to_euler(r_pb)
        rate = piece.sign / loc.rho if isinstance(piece, Arc) and loc.rho > 0.0 else 0.0
        # Positional, in field order (PathState's, then kappa, turn_rate_per_speed): keyword
        # arguments cost a dataclass this size more per call.
        return TurnState(k, reached, loc.x_p, loc.y_p, loc.z_p, loc.y_p - dy,
                         loc.z_p - dz, loc.x, loc.x - dx, phi, theta, psi, r_pb,
                         speed_factor(piece, dy), rate)


def make_tracker(path: Path, radius: float,
                 offset: Sequence[float]) -> PathTracker | TurnTracker:
    """The tracker for ``path`` with turn arcs of ``radius`` (LOS_TURN_R; 0 or no level corner:
    the plain :class:`PathTracker`, sharp corners). A radius the path cannot take falls back to
    sharp corners; :func:`turn_problem` says why (arming refuses it)."""
    if radius > 0.0 and turn_problem(path, radius) is None:
        tp = TurnPath(path, radius)
        if tp.has_arcs:
            return TurnTracker(tp, offset)
    return PathTracker(path, offset)


def turn_problem(path: Path, radius: float) -> str | None:
    """Why ``path`` cannot take turn arcs of ``radius`` (m), or None."""
    try:
        TurnPath(path, radius)
    except ValueError as e:
        return f"LOS_TURN_R {radius:g} m: {e}"
    return None

"""Turn arcs at the corners of a waypoint path, so that a formation turns as one body.

At a sharp corner each vehicle's line changes at once and a vehicle offset by D_y is suddenly
D_y tan(alpha/2) off its new line (the inner one overshoots, the distances between vehicles jump).
Here every level corner of turn angle alpha gets a circular arc of the reference radius R
(scenario ``turn_radius``), tangent to both lines at L_t = R tan(alpha/2) from the waypoint.
Vehicle j follows the parallel curve of this reference path at its offset: the same lines shifted
by (D_y, D_z), and on an arc the concentric arc of radius

    R_j = R - sign D_y          (sign = +1 for a turn to starboard, -1 to port)       (TURN-1)

The along-path coordinate x of a point is the reference arc length at its projection: on a line
x = S + x_p (as before), on an arc x = S + R (chi - chi_0) with chi the tangent heading at the
projection, whatever the point's radius. So x_j - D_xj = x_i - D_xi keeps vehicles abreast on the
same radius (with D_x = 0 the formation turns as a rigid body about the arc's centre) and (3.51)
needs no change; but to advance x at the formation rate u_c a vehicle on an arc must fly

    u_j = kappa_j u_c,   kappa_j = R_j / R                                             (TURN-2)

(faster outside), which :class:`autopilot.turn_tracker.TurnTracker` feeds forward; scenario.turns
checks that kappa_j u_d stays inside the coordination's band [u_d - a, u_d + a] and the vehicle's
envelope, and that R_j is a radius the vehicle can fly (NominalModel.min_turn_radius).

Each piece is a line (a geometry.path.Segment from tangent point to tangent point) or an
:class:`Arc`. A point's state on a piece (:func:`locate`) is its path frame there (tangent,
starboard normal, down), its position in it and its along-path coordinate, so the LOS laws see a
line tangent to their own curve; on an arc that frame turns (laws.cross_track, ``omega_p``).
A vehicle switches piece by its own progress (past the end of a line, or of the arc's angle).
Corners between segments that are not both level keep their sharp corner.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

from geometry.path import Path, Segment
from geometry.rotations import Vec3, wrap_pi

#: Corners that turn by less than this (rad) get no arc.
MIN_TURN = 1e-6
#: Corners that turn back by more than this (rad) are refused (the arc would be a U-turn).
MAX_TURN = math.radians(175.0)


@dataclass(frozen=True, slots=True)
class Arc:
    """The arc of corner ``corner`` (a waypoint index): centre (NED, m), reference radius R (m),
    sign (+1 to starboard, -1 to port), tangent heading chi_0 at its start (rad), turn angle
    alpha (rad), start arc length S (m), length R alpha, depth of the level corner (m)."""

    corner: int
    center: Vec3
    radius: float
    sign: int
    chi0: float
    angle: float
    s_start: float
    length: float
    depth: float


Piece = Segment | Arc


@dataclass(frozen=True, slots=True)
class Located:
    """A point on piece ``index``: the path frame there (unit axes in NED), the position in it
    (x_p along, y_p to starboard of the reference curve, z_p down), the along-path coordinate x,
    and on an arc the point's distance rho from the centre (0 on a line)."""

    index: int
    x_axis: Vec3
    y_axis: Vec3
    z_axis: Vec3
    x_p: float
    y_p: float
    z_p: float
    x: float
    rho: float


class TurnPath:
    """The reference path with an arc of radius ``radius`` at every level corner (0: none)."""

    def __init__(self, path: Path, radius: float) -> None:
        if not (math.isfinite(radius) and radius >= 0.0):
            raise ValueError(f"turn radius must be finite and >= 0, got {radius!r}")
        self.path = path
        self.radius = radius
        segs = path.segments
        tangent = [0.0] * (len(segs) + 1)  # L_t at each waypoint (0 at the ends)
        turns: dict[int, tuple[float, int]] = {}
        for k in range(1, len(segs)):
            a, b = segs[k - 1], segs[k]
            level = a.x_axis[2] == 0.0 and b.x_axis[2] == 0.0
            cross = a.x_axis[0] * b.x_axis[1] - a.x_axis[1] * b.x_axis[0]
            dot = a.x_axis[0] * b.x_axis[0] + a.x_axis[1] * b.x_axis[1]
            alpha = math.atan2(abs(cross), dot)
            if radius == 0.0 or not level or alpha < MIN_TURN:
                continue
            if alpha > MAX_TURN:
                raise ValueError(f"waypoint {k}: the path turns back by {math.degrees(alpha):.0f}"
                                 " deg; a turn arc needs at most 175 deg (add a waypoint)")
            tangent[k] = radius * math.tan(alpha / 2.0)
            turns[k] = (alpha, 1 if cross > 0.0 else -1)
        for k, seg in enumerate(segs):
            need = tangent[k] + tangent[k + 1]
            if need > seg.length + 1e-9:
                raise ValueError(
                    f"segment {k} ({seg.length:.1f} m) is too short for turn arcs of radius "
                    f"{radius:g} m (they take {need:.1f} m of it): lower the turn radius to "
                    f"<= {radius * seg.length / need:.1f} m or lengthen the segment")
        pieces: list[Piece] = []
        s = 0.0
        for k, seg in enumerate(segs):
            start = _along(seg, tangent[k])
            length = seg.length - tangent[k] - tangent[k + 1]
            pieces.append(Segment(k, start, _along(seg, seg.length - tangent[k + 1]), length, s,
                                  seg.x_axis, seg.y_axis, seg.z_axis))
            s += length
            if k + 1 in turns:
                alpha, sign = turns[k + 1]
                end = _along(seg, seg.length - tangent[k + 1])
                y = seg.y_axis
                center = (end[0] + sign * radius * y[0], end[1] + sign * radius * y[1], end[2])
                chi0 = math.atan2(seg.x_axis[1], seg.x_axis[0])
                pieces.append(Arc(k + 1, center, radius, sign, chi0, alpha, s, radius * alpha,
                                  end[2]))
                s += radius * alpha
        self.pieces: tuple[Piece, ...] = tuple(pieces)
        self.total_length = s

    @property
    def has_arcs(self) -> bool:
        return any(isinstance(p, Arc) for p in self.pieces)

    def corners(self) -> list[tuple[float, float]]:
        """(start, end) along-path coordinates of every arc (the turns)."""
        return [(p.s_start, p.s_start + p.length) for p in self.pieces if isinstance(p, Arc)]


def _along(seg: Segment, d: float) -> Vec3:
    return (seg.start[0] + d * seg.x_axis[0], seg.start[1] + d * seg.x_axis[1],
            seg.start[2] + d * seg.x_axis[2])


def locate_on(piece: Piece, index: int, pos: Sequence[float]) -> Located:
    """The state of NED point ``pos`` on one piece (see :class:`Located`)."""
    if isinstance(piece, Segment):
        x_p, y_p, z_p = piece.to_path(pos)
        return Located(index, piece.x_axis, piece.y_axis, piece.z_axis, x_p, y_p, z_p,
                       piece.s_start + x_p, 0.0)
    dn, de = pos[0] - piece.center[0], pos[1] - piece.center[1]
    rho = math.hypot(dn, de)
    sign = piece.sign
    # The centre is at -sign * rho along the starboard normal y(chi) = (-sin chi, cos chi).
    chi = math.atan2(sign * dn, -sign * de) if rho > 0.0 else piece.chi0
    swept = sign * wrap_pi(chi - piece.chi0)
    c, s = math.cos(chi), math.sin(chi)
    return Located(index, (c, s, 0.0), (-s, c, 0.0), (0.0, 0.0, 1.0), 0.0,
                   sign * (piece.radius - rho), pos[2] - piece.depth,
                   piece.s_start + piece.radius * swept, rho)


def _done(piece: Piece, loc: Located) -> bool:
    if isinstance(piece, Segment):
        return loc.x_p >= piece.length
    return loc.x >= piece.s_start + piece.length


def locate(tp: TurnPath, index: int, pos: Sequence[float]) -> Located:
    """From piece ``index``, advance while the point is past the piece's end (never past the
    last piece; it extends beyond its end)."""
    last = len(tp.pieces) - 1
    loc = locate_on(tp.pieces[index], index, pos)
    while index < last and _done(tp.pieces[index], loc):
        index += 1
        loc = locate_on(tp.pieces[index], index, pos)
    return loc


def locate_series(tp: TurnPath, positions: Iterable[Sequence[float]]) -> list[Located]:
    """:func:`locate` along a time-ordered series of positions, pieces chosen as a vehicle's
    tracker does (monotone)."""
    out: list[Located] = []
    index = 0
    for pos in positions:
        loc = locate(tp, index, pos)
        index = loc.index
        out.append(loc)
    return out


def segment_of(tp: TurnPath, loc: Located) -> int:
    """The waypoint-path segment of a located point (an arc: the incoming segment up to its
    middle, then the outgoing one), as autopilot.turn_tracker reports it."""
    piece = tp.pieces[loc.index]
    if isinstance(piece, Segment):
        return piece.k
    return piece.corner if loc.x >= piece.s_start + 0.5 * piece.length else piece.corner - 1


def speed_factor(piece: Piece, d_y: float) -> float:
    """kappa_j = R_j / R of (TURN-2) on ``piece`` for lateral offset ``d_y`` (1 on a line)."""
    if isinstance(piece, Segment):
        return 1.0
    return (piece.radius - piece.sign * d_y) / piece.radius

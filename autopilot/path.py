"""Path frames of a waypoint mission and the per-vehicle path tracker (design notes, "Path frame").

Segment k runs from waypoint W_k to W_{k+1}. Its path frame: x along the segment (3D, any
heading), y horizontal and perpendicular to starboard, z = x cross y (down for a horizontal
segment). The paper states its laws in an inertial frame whose x axis is the desired line
(Section 3.2.2); path frame k plays that role while segment k is active.

Vehicle j's own line is segment k shifted by (D_y, D_z) in path frame k, so the cross-track errors
of (3.14) are e_y = y_p - D_y, e_z = z_p - D_z with (x_p, y_p, z_p) the vehicle position in path
frame k relative to W_k. The along-path coordinate on the formation reference path is
x = S_k + x_p (S_k: length of the segments before k), and the value a vehicle publishes to its
neighbours is xi = x - D_x (design notes, "Vehicle <-> vehicle"; used by (3.51)).

Limitation: the laws assume zero roll relative to the path frame. For a horizontal segment and a
vehicle with zero roll this holds exactly; on a sloped segment a heading offset from the line
shows up as a small relative roll that the 5-DOF laws ignore.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

from autopilot.navigation import Rot, Vec3, rotation_to_euler

#: Segments shorter than this (m) are rejected as zero-length.
MIN_SEGMENT_LENGTH = 1e-3
#: A segment whose horizontal extent is below this fraction of its length counts as vertical.
VERTICAL_TOLERANCE = 1e-6


@dataclass(frozen=True, slots=True)
class Segment:
    """Segment k: start W_k, unit axes of path frame k in NED, length L_k, start arc length S_k."""

    k: int
    start: Vec3
    end: Vec3
    length: float
    s_start: float
    x_axis: Vec3
    y_axis: Vec3
    z_axis: Vec3

    @property
    def R_p(self) -> Rot:
        """Rotation path frame k -> NED (columns are the path axes)."""
        x, y, z = self.x_axis, self.y_axis, self.z_axis
        return ((x[0], y[0], z[0]), (x[1], y[1], z[1]), (x[2], y[2], z[2]))

    def to_path(self, pos_ned: Sequence[float]) -> Vec3:
        """(x_p, y_p, z_p): position in path frame k relative to W_k."""
        dn = pos_ned[0] - self.start[0]
        de = pos_ned[1] - self.start[1]
        dd = pos_ned[2] - self.start[2]
        x, y, z = self.x_axis, self.y_axis, self.z_axis
        return (
            x[0] * dn + x[1] * de + x[2] * dd,
            y[0] * dn + y[1] * de + y[2] * dd,
            z[0] * dn + z[1] * de + z[2] * dd,
        )


class Path:
    """Straight-line segments between NED waypoints (m) of the formation reference point."""

    def __init__(self, waypoints_ned: Iterable[Sequence[float]]) -> None:
        points: list[Vec3] = []
        for i, wp in enumerate(waypoints_ned):
            if len(wp) != 3:
                raise ValueError(f"waypoint {i} must be (north, east, down), got {wp!r}")
            n, e, d = (float(c) for c in wp)
            if not (math.isfinite(n) and math.isfinite(e) and math.isfinite(d)):
                raise ValueError(f"waypoint {i} is not finite: {wp!r}")
            points.append((n, e, d))
        if len(points) < 2:
            raise ValueError(f"a path needs at least 2 waypoints, got {len(points)}")
        segments: list[Segment] = []
        s = 0.0
        for k in range(len(points) - 1):
            seg = _make_segment(k, points[k], points[k + 1], s)
            segments.append(seg)
            s += seg.length
        self.waypoints: tuple[Vec3, ...] = tuple(points)
        self.segments: tuple[Segment, ...] = tuple(segments)
        self.total_length: float = s

    def __len__(self) -> int:
        return len(self.segments)

    def __repr__(self) -> str:
        return f"Path({list(self.waypoints)!r})"


def _make_segment(k: int, a: Vec3, b: Vec3, s_start: float) -> Segment:
    dn, de, dd = b[0] - a[0], b[1] - a[1], b[2] - a[2]
    length = math.sqrt(dn * dn + de * de + dd * dd)
    if length < MIN_SEGMENT_LENGTH:
        raise ValueError(
            f"waypoints {k} and {k + 1} coincide ({a!r}, {b!r}): zero-length segment {k}"
        )
    horiz = math.hypot(dn, de)
    if horiz < VERTICAL_TOLERANCE * length:
        raise ValueError(
            f"segment {k} from waypoint {k} to {k + 1} is vertical: its path frame "
            "(y horizontal to starboard) is undefined and an AUV cannot follow it"
        )
    x = (dn / length, de / length, dd / length)
    y = (-de / horiz, dn / horiz, 0.0)
    # z = x cross y (y_d = 0), completing a right-handed frame; down for a level segment.
    z = (-x[2] * y[1], x[2] * y[0], x[0] * y[1] - x[1] * y[0])
    return Segment(k, a, b, length, s_start, x, y, z)


@dataclass(slots=True)  # made every control step: not frozen (its __init__ is 2x slower)
class PathState:
    """Output of :meth:`PathTracker.update` (all in path frame k of the active segment).

    ``reached`` lists the waypoint indices (into ``Path.waypoints``) passed in this update;
    ``switched`` is ``bool(reached)``. ``theta``, ``psi`` (and ``phi``) are the ZYX Euler angles
    of ``R_pb`` = R_p^T R_nb (body -> path frame k), psi in (-pi, pi].
    """

    k: int
    switched: bool
    reached: tuple[int, ...]
    x_p: float
    y_p: float
    z_p: float
    e_y: float
    e_z: float
    x: float
    xi: float
    phi: float
    theta: float
    psi: float
    R_pb: Rot

    def velocity_in_path(self, u: float, v: float, w: float) -> Vec3:
        """Body velocity (u, v, w) expressed in path frame k: R_pb (u, v, w)."""
        a, b, c = self.R_pb
        return (
            a[0] * u + a[1] * v + a[2] * w,
            b[0] * u + b[1] * v + b[2] * w,
            c[0] * u + c[1] * v + c[2] * w,
        )

    def x_dot(self, u: float, v: float, w: float) -> float:
        """Along-path speed x_dot (3.3a), the first component of R_pb (u, v, w)."""
        a = self.R_pb[0]
        return a[0] * u + a[1] * v + a[2] * w


class PathTracker:
    """Tracks the active segment of one vehicle and computes its path-relative state.

    ``offset`` = (D_x, D_y, D_z): the vehicle's place in the formation, in the path frame
    (along-track, starboard, down; metres). It may be reassigned (e.g. after PARAM_SET).
    The segment index only moves forward: segment k+1 becomes active when x_p >= L_k; the
    last segment extends beyond its end (and every segment before its start).
    """

    def __init__(self, path: Path, offset: Sequence[float] = (0.0, 0.0, 0.0)) -> None:
        self.path = path
        self.offset = offset  # validated by the setter
        self._k = 0

    @property
    def offset(self) -> Vec3:
        return self._offset

    @offset.setter
    def offset(self, value: Sequence[float]) -> None:
        if len(value) != 3:
            raise ValueError(f"offset must be (D_x, D_y, D_z), got {value!r}")
        dx, dy, dz = (float(c) for c in value)
        if not (math.isfinite(dx) and math.isfinite(dy) and math.isfinite(dz)):
            raise ValueError(f"offset must be finite, got {value!r}")
        self._offset: Vec3 = (dx, dy, dz)

    @property
    def k(self) -> int:
        """Index of the active segment."""
        return self._k

    def reset(self, k: int = 0) -> None:
        """Make segment ``k`` active (mission restart or MISSION_SET_CURRENT)."""
        if not 0 <= k < len(self.path.segments):
            raise ValueError(f"segment index {k} out of range 0..{len(self.path.segments) - 1}")
        self._k = k

    def update(self, pos_ned: Sequence[float], R_nb: Sequence[Sequence[float]]) -> PathState:
        """Path-relative state for NED position ``pos_ned`` and attitude ``R_nb`` (body->NED)."""
        k_old = self._k
        seg, (x_p, y_p, z_p) = _select_segment(self.path.segments, k_old, pos_ned)
        self._k = seg.k
        reached = tuple(range(k_old + 1, seg.k + 1))
        dx, dy, dz = self._offset
        x = seg.s_start + x_p
        # R_pb = R_p^T R_nb: row i is path axis i (in NED) times R_nb.
        r0, r1, r2 = R_nb
        rows = []
        for ax in (seg.x_axis, seg.y_axis, seg.z_axis):
            a0, a1, a2 = ax
            rows.append(
                (
                    a0 * r0[0] + a1 * r1[0] + a2 * r2[0],
                    a0 * r0[1] + a1 * r1[1] + a2 * r2[1],
                    a0 * r0[2] + a1 * r1[2] + a2 * r2[2],
                )
            )
        r_pb: Rot = (rows[0], rows[1], rows[2])
        phi, theta, psi = rotation_to_euler(r_pb)
        return PathState(
            k=seg.k,
            switched=bool(reached),
            reached=reached,
            x_p=x_p,
            y_p=y_p,
            z_p=z_p,
            e_y=y_p - dy,
            e_z=z_p - dz,
            x=x,
            xi=x - dx,
            phi=phi,
            theta=theta,
            psi=psi,
            R_pb=r_pb,
        )


def _select_segment(
    segments: Sequence[Segment], k: int, pos_ned: Sequence[float]
) -> tuple[Segment, Vec3]:
    """Advance from segment k while x_p >= L_k (never past the last one)."""
    seg = segments[k]
    p = seg.to_path(pos_ned)
    last = len(segments) - 1
    while seg.k < last and p[0] >= seg.length:
        seg = segments[seg.k + 1]
        p = seg.to_path(pos_ned)
    return seg, p


@dataclass(slots=True)  # made every control step: not frozen (its __init__ is 2x slower)
class CrossTrackError:
    """(e_y, e_z) of (3.14), along-path x = S_k + x_p, and the segment k it was measured on."""

    e_y: float
    e_z: float
    x: float
    k: int


def cross_track_error(
    path: Path, offset: Sequence[float], pos_ned: Sequence[float], k_min: int = 0
) -> CrossTrackError:
    """Cross-track error of a (logged) position against the vehicle's own line.

    Chooses the segment as :class:`PathTracker` does: starting at ``k_min``, advance while
    x_p >= L_k. A tracker never goes back, so when evaluating a time series pass the previous
    result's ``k`` as ``k_min`` (or use :func:`cross_track_errors`) to get the tracker's choice.
    """
    if not 0 <= k_min < len(path.segments):
        raise ValueError(f"k_min {k_min} out of range 0..{len(path.segments) - 1}")
    seg, (x_p, y_p, z_p) = _select_segment(path.segments, k_min, pos_ned)
    return CrossTrackError(e_y=y_p - offset[1], e_z=z_p - offset[2], x=seg.s_start + x_p, k=seg.k)


def cross_track_errors(
    path: Path, offset: Sequence[float], positions: Iterable[Sequence[float]]
) -> list[CrossTrackError]:
    """:func:`cross_track_error` along a time-ordered series of positions (monotone segments)."""
    out: list[CrossTrackError] = []
    k = 0
    for pos in positions:
        err = cross_track_error(path, offset, pos, k)
        k = err.k
        out.append(err)
    return out

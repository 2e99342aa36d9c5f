"""Path frames of a waypoint mission and cross-track errors against it (design notes, "Path frame").

Segment k runs from waypoint W_k to W_{k+1}. Its path frame: x along the segment (3D, any
heading), y horizontal and perpendicular to starboard, z = x cross y (down for a horizontal
segment). The paper states its laws in an inertial frame whose x axis is the desired line
(Section 3.2.2); path frame k plays that role while segment k is active.

Vehicle j's own line is segment k shifted by (D_y, D_z) in path frame k, so the cross-track errors
of (3.14) are e_y = y_p - D_y, e_z = z_p - D_z with (x_p, y_p, z_p) the vehicle position in path
frame k relative to W_k. The along-path coordinate on the formation reference path is
x = S_k + x_p (S_k: length of the segments before k).

One rule decides which segments have a path frame (:func:`segment_problem`), for the scenario
loader, the autopilot's mission check and every tool. Plain floats: the autopilot's tracker
(autopilot.path) uses these every control step.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Literal

from geometry.rotations import Vec3

#: Segments shorter than this (m) are zero-length; with a horizontal extent below it, vertical.
MIN_SEGMENT_LENGTH = 1e-3


SegmentProblem = Literal["zero-length", "vertical"]


def segment_problem(a: Sequence[float], b: Sequence[float]) -> SegmentProblem | None:
    """Why the segment from ``a`` to ``b`` (NED, m) has no path frame, or None.

    A segment shorter than MIN_SEGMENT_LENGTH is zero-length; one whose horizontal extent is
    below it is vertical: its y axis (horizontal, to starboard) is undefined, and an AUV cannot
    follow a vertical line anyway.
    """
    dn, de, dd = b[0] - a[0], b[1] - a[1], b[2] - a[2]
    if math.sqrt(dn * dn + de * de + dd * dd) < MIN_SEGMENT_LENGTH:
        return "zero-length"
    if math.hypot(dn, de) < MIN_SEGMENT_LENGTH:
        return "vertical"
    return None


def above_surface(points: Iterable[Sequence[float]]) -> int | None:
    """Index of the first point (NED, m) above the sea surface (down < 0), or None: an AUV path
    lies at or below it (the scenario loader and the autopilot's mission check both ask)."""
    for k, p in enumerate(points):
        if p[2] < 0.0:
            return k
    return None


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
    problem = segment_problem(a, b)
    if problem == "zero-length":
        raise ValueError(
            f"waypoints {k} and {k + 1} coincide ({a!r}, {b!r}): zero-length segment {k}"
        )
    if problem == "vertical":
        raise ValueError(
            f"segment {k} from waypoint {k} to {k + 1} is vertical: its path frame "
            "(y horizontal to starboard) is undefined and an AUV cannot follow it"
        )
    dn, de, dd = b[0] - a[0], b[1] - a[1], b[2] - a[2]
    length = math.sqrt(dn * dn + de * de + dd * dd)
    horiz = math.hypot(dn, de)
    x = (dn / length, de / length, dd / length)
    y = (-de / horiz, dn / horiz, 0.0)
    # z = x cross y (y_d = 0), completing a right-handed frame; down for a level segment.
    z = (-x[2] * y[1], x[2] * y[0], x[0] * y[1] - x[1] * y[0])
    return Segment(k, a, b, length, s_start, x, y, z)


def select_segment(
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


@dataclass(slots=True)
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

    Chooses the segment as the autopilot's tracker does: starting at ``k_min``, advance while
    x_p >= L_k. A tracker never goes back, so when evaluating a time series pass the previous
    result's ``k`` as ``k_min`` (or use :func:`cross_track_errors`) to get the tracker's choice.
    """
    if not 0 <= k_min < len(path.segments):
        raise ValueError(f"k_min {k_min} out of range 0..{len(path.segments) - 1}")
    seg, (x_p, y_p, z_p) = select_segment(path.segments, k_min, pos_ned)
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

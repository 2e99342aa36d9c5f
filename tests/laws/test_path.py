"""Path frames, cross-track error signs (3.14), along-path coordinate and segment switching."""

from __future__ import annotations

import math

import numpy as np
import pytest

from autopilot.path import PathTracker
from geometry.path import Path, cross_track_error, cross_track_errors
from geometry.rotations import euler_to_rotation

LEVEL = np.eye(3)


def _frame(path: Path, k: int = 0) -> np.ndarray:
    """R_p of segment k: path frame -> NED, its columns the path axes."""
    seg = path.segments[k]
    return np.array([seg.x_axis, seg.y_axis, seg.z_axis]).T


def test_level_north_segment_is_ned() -> None:
    p = Path([(0, 0, 50), (100, 0, 50)])
    assert _frame(p) == pytest.approx(np.eye(3))
    assert p.segments[0].length == 100.0 and p.total_length == 100.0


def test_level_east_segment() -> None:
    seg = Path([(0, 0, 10), (0, 30, 10)]).segments[0]
    assert seg.x_axis == pytest.approx((0, 1, 0))
    assert seg.y_axis == pytest.approx((-1, 0, 0))  # starboard of heading east is south
    assert seg.z_axis == pytest.approx((0, 0, 1))


@pytest.mark.parametrize(
    "a,b",
    [
        ((0, 0, 0), (100, 0, 30)),  # descending north
        ((0, 0, 0), (-50, -80, -20)),  # climbing south-west
        ((5, 5, 5), (5.5, -100, 5)),  # level, nearly west
        ((0, 0, 0), (1, 1, 50)),  # steep dive
    ],
)
def test_frames_are_right_handed_with_horizontal_y(a, b) -> None:
    path = Path([a, b])
    seg, r = path.segments[0], _frame(path)
    assert r.T @ r == pytest.approx(np.eye(3), abs=1e-12)
    assert np.linalg.det(r) == pytest.approx(1.0)
    d = np.subtract(b, a)
    assert seg.x_axis == pytest.approx(tuple(d / np.linalg.norm(d)))
    assert seg.y_axis[2] == 0.0
    assert seg.z_axis[2] > 0.0  # z points (partly) down
    # y to starboard: heading + 90 deg.
    chi = math.atan2(d[1], d[0])
    assert seg.y_axis[:2] == pytest.approx((-math.sin(chi), math.cos(chi)))


def test_signs_of_cross_track_errors() -> None:
    """To starboard of its line: e_y > 0; below it: e_z > 0 (3.14), any heading/slope."""
    for a, b in [
        ((0, 0, 50), (100, 0, 50)),
        ((0, 0, 50), (-60, 80, 50)),
        ((0, 0, 0), (80, 60, 40)),
    ]:
        path = Path([a, b])
        seg = path.segments[0]
        mid = np.add(a, b) / 2
        tracker = PathTracker(path)
        # Displaced to starboard (along y) and straight down (NED +d).
        s = tracker.update(tuple(mid + 2.0 * np.array(seg.y_axis)), LEVEL)
        assert s.e_y == pytest.approx(2.0) and s.e_z == pytest.approx(0.0, abs=1e-12)
        s = tracker.update(tuple(mid + np.array([0.0, 0.0, 3.0])), LEVEL)
        assert s.e_z > 0.0 and s.e_y == pytest.approx(0.0, abs=1e-12)
        assert s.x_p == pytest.approx(seg.length / 2 + 3.0 * seg.x_axis[2])


def test_offsets_shift_the_own_line() -> None:
    path = Path([(0, 0, 50), (0, 100, 50)])  # heading east, starboard = south
    tracker = PathTracker(path, offset=(20.0, -10.0, 5.0))
    # On its own line: 10 m to port (north), 5 m deeper, 40 m along.
    s = tracker.update((10.0, 40.0, 55.0), LEVEL)
    assert (s.y_p, s.z_p) == pytest.approx((-10.0, 5.0))
    assert (s.e_y, s.e_z) == pytest.approx((0.0, 0.0), abs=1e-12)
    assert (s.x, s.xi) == pytest.approx((40.0, 20.0))
    # A vehicle to starboard of its own line (south of it) has e_y > 0.
    assert tracker.update((7.0, 40.0, 55.0), LEVEL).e_y == pytest.approx(3.0)
    tracker.offset = (0.0, 0.0, 0.0)
    assert tracker.update((7.0, 40.0, 55.0), LEVEL).e_y == pytest.approx(-7.0)
    with pytest.raises(ValueError):
        tracker.offset = (0.0, float("nan"), 0.0)
    with pytest.raises(ValueError):
        tracker.offset = (0.0, 1.0)


def test_attitude_relative_to_the_path() -> None:
    chi = math.radians(120.0)
    gamma = math.atan2(-30.0, 100.0)  # climbing: NED pitch of the segment is positive
    path = Path([(0, 0, 50), (100 * math.cos(chi), 100 * math.sin(chi), 20.0)])
    tracker = PathTracker(path)
    aligned = tracker.update((0, 0, 50), euler_to_rotation(0.0, -gamma, chi))
    assert (aligned.phi, aligned.theta, aligned.psi) == pytest.approx((0, 0, 0), abs=1e-12)
    assert aligned.path_rates(1.5, 0.0, 0.0) == pytest.approx((1.5, 0.0))
    level = PathTracker(Path([(0, 0, 0), (100 * math.cos(chi), 100 * math.sin(chi), 0)]))
    s = level.update((0, 0, 0), euler_to_rotation(0.0, 0.1, chi + math.radians(10)))
    assert (s.theta, s.psi) == pytest.approx((0.1, math.radians(10)))
    # Heading straight back along the line: psi = +pi, never -pi.
    s = level.update((0, 0, 0), euler_to_rotation(0.0, 0.0, chi - math.pi))
    assert s.psi == pytest.approx(math.pi) and s.psi > 0
    assert s.path_rates(2.0, 0.0, 0.0)[0] == pytest.approx(-2.0)
    # x_dot follows (3.3a) for a level line: u cos(psi) cos(theta) - v sin(psi) + w cos(psi) sin(th)
    th, ps, u, v, w = 0.2, -0.4, 1.7, 0.1, -0.2
    s = level.update((0, 0, 0), euler_to_rotation(0.0, th, chi + ps))
    expect = u * math.cos(ps) * math.cos(th) - v * math.sin(ps) + w * math.cos(ps) * math.sin(th)
    assert s.path_rates(u, v, w)[0] == pytest.approx(expect)
    vel = [sum(r * x for r, x in zip(row, (u, v, w), strict=True)) for row in s.R_pb]
    assert vel[0] == pytest.approx(expect)
    assert vel[2] == pytest.approx(-u * math.sin(th) + w * math.cos(th))  # (3.3c)


def test_segment_switching_and_arc_length() -> None:
    path = Path([(0, 0, 50), (100, 0, 50), (100, 50, 60), (200, 50, 60)])
    lengths = [100.0, math.hypot(50, 10), 100.0]
    assert [s.length for s in path.segments] == pytest.approx(lengths)
    assert [s.s_start for s in path.segments] == pytest.approx([0.0, 100.0, 100.0 + lengths[1]])
    tracker = PathTracker(path, offset=(5.0, 0.0, 0.0))
    s = tracker.update((99.9, 3.0, 50), LEVEL)
    assert (s.k, s.reached) == (0, ())
    assert (s.x, s.xi) == pytest.approx((99.9, 94.9))
    s = tracker.update((100.0, 3.0, 50), LEVEL)  # x_p >= L_0
    assert (s.k, s.reached) == (1, (1,))
    assert s.x == pytest.approx(100.0 + s.x_p)
    s = tracker.update((100.5, 4.0, 50), LEVEL)
    assert (s.k, s.reached) == (1, ())
    # Monotone: back behind the corner it stays on segment 1 (x_p < 0 there).
    s = tracker.update((90.0, -5.0, 50), LEVEL)
    assert s.k == 1 and s.x_p < 0.0
    # Jumping past a whole segment reports every waypoint reached.
    s = tracker.update((150.0, 50.0, 60.0), LEVEL)
    assert (s.k, s.reached) == (2, (2,))
    tracker.reset()
    s = tracker.update((150.0, 50.0, 60.0), LEVEL)
    assert (s.k, s.reached) == (2, (1, 2))
    assert s.x == pytest.approx(100.0 + lengths[1] + 50.0)
    # The last segment extends beyond its end.
    s = tracker.update((1000.0, 52.0, 60.0), LEVEL)
    assert (s.k, s.reached) == (2, ())
    assert s.x_p == pytest.approx(900.0) and s.e_y == pytest.approx(2.0)
    with pytest.raises(ValueError):
        tracker.reset(3)


def test_x_is_continuous_across_a_corner_on_the_path() -> None:
    path = Path([(0, 0, 0), (100, 0, 0), (100, 100, 0)])
    tracker = PathTracker(path)
    xs = [tracker.update((n, 0.0, 0.0), LEVEL).x for n in np.linspace(0, 100, 11)]
    xs += [tracker.update((100.0, e, 0.0), LEVEL).x for e in np.linspace(10, 100, 10)]
    assert np.diff(xs) == pytest.approx(np.full(20, 10.0))
    assert tracker.k == 1


def test_cross_track_error_function_matches_the_tracker() -> None:
    # A sharp corner: past it, points on the new segment project onto segment 0 at x_p < L_0.
    path = Path([(0, 0, 20), (100, 0, 20), (20, 60, 20)])
    offset = (3.0, 2.0, -1.0)
    traj = [(n, 2.0, 19.0) for n in np.linspace(0, 99, 12)] + [(100.5, 2.0, 19.0)]
    traj += [(100 - 8 * i, 2.0 + 6 * i, 19.0) for i in range(1, 9)]
    tracker = PathTracker(path, offset)
    tracked = [tracker.update(p, LEVEL) for p in traj]
    series = cross_track_errors(path, offset, traj)
    for s, c in zip(tracked, series, strict=True):
        assert (c.e_y, c.e_z, c.x, c.k) == pytest.approx((s.e_y, s.e_z, s.x, s.k))
    assert tracked[-1].k == 1
    # A single late point without history: the fresh choice may differ, k_min restores it.
    late = traj[-1]
    assert cross_track_error(path, offset, late).k == 0
    assert cross_track_error(path, offset, late, k_min=1).k == 1
    on_line = cross_track_error(path, offset, (50.0, 2.0, 19.0))
    assert (on_line.e_y, on_line.e_z, on_line.x) == pytest.approx((0.0, 0.0, 50.0))
    with pytest.raises(ValueError):
        cross_track_error(path, offset, late, k_min=2)


@pytest.mark.parametrize(
    "waypoints,match",
    [
        ([], "at least 2"),
        ([(0, 0, 0)], "at least 2"),
        ([(0, 0, 0), (0, 0, 0)], "zero-length segment 0"),
        ([(0, 0, 0), (10, 0, 0), (10, 0, 0)], "waypoints 1 and 2 coincide"),
        ([(0, 0, 0), (0, 0, 30)], "vertical"),
        ([(0, 0, 0), (10, 0, 0), (10, 0, -30)], "segment 1 .* vertical"),
        ([(0, 0, 0), (10, float("nan"), 0)], "not finite"),
        ([(0, 0, 0), (10, 0)], r"\(north, east, down\)"),
    ],
)
def test_bad_waypoints(waypoints, match) -> None:
    with pytest.raises(ValueError, match=match):
        Path(waypoints)

"""Turn arcs (geometry.turn_path, autopilot.turn_tracker), the scenario's turn_radius checks and
the formation-shape figures (gcs_tools.results.corner_figures), against their geometry."""

from __future__ import annotations

import math

import numpy as np
import pytest

from autopilot.path import PathTracker
from autopilot.turn_tracker import TurnTracker, make_tracker, turn_problem
from comms.config import ConfigError
from gcs_tools.results.analysis import Track
from gcs_tools.results.corner_figures import corner_figures
from geometry.path import Path
from geometry.rotations import euler_to_rotation
from geometry.turn_path import Arc, TurnPath, locate_series, speed_factor
from laws.nominal_model import NominalModel
from scenario.loader import parse_scenario

R = 40.0
CORNER = Path([(0.0, 0.0, 30.0), (300.0, 0.0, 30.0), (300.0, 300.0, 30.0)])  # north, then east


def _curve(tp: TurnPath, d_y: float, step: float = 0.5) -> np.ndarray:
    """Points of the parallel curve at lateral offset d_y, by reference arc length."""
    pts = []
    for piece in tp.pieces:
        n = max(2, int(piece.length / step))
        for i in range(n):
            f = i / n
            if isinstance(piece, Arc):
                chi = piece.chi0 + piece.sign * f * piece.angle
                rho = piece.radius - piece.sign * d_y
                c, s = math.cos(chi), math.sin(chi)
                # The centre lies at sign * R along the starboard normal (-sin, cos).
                pts.append((piece.center[0] + piece.sign * rho * s,
                            piece.center[1] - piece.sign * rho * c, piece.depth))
            else:
                x, y = piece.x_axis, piece.y_axis
                d = f * piece.length
                pts.append(tuple(piece.start[i] + d * x[i] + d_y * y[i] for i in range(3)))
    return np.array(pts)


def test_a_right_angle_gets_one_tangent_arc() -> None:
    tp = TurnPath(CORNER, R)
    kinds = [type(p).__name__ for p in tp.pieces]
    assert kinds == ["Segment", "Arc", "Segment"]
    line0, arc, line1 = tp.pieces
    assert isinstance(arc, Arc)
    assert arc.sign == 1 and arc.angle == pytest.approx(math.pi / 2)  # north -> east: starboard
    assert line0.length == pytest.approx(300.0 - R)  # tangent length R tan(45 deg) = R
    assert arc.center == pytest.approx((300.0 - R, R, 30.0))
    assert line1.start == pytest.approx((300.0, R, 30.0))
    assert tp.total_length == pytest.approx(600.0 - 2 * R + R * math.pi / 2)
    assert tp.corners() == [pytest.approx((300.0 - R, 300.0 - R + R * math.pi / 2))]
    assert not TurnPath(CORNER, 0.0).has_arcs


@pytest.mark.parametrize("d_y", [-12.0, 0.0, 12.0])
def test_parallel_curve_has_zero_cross_track_and_monotone_x(d_y: float) -> None:
    tp = TurnPath(CORNER, R)
    locs = locate_series(tp, _curve(tp, d_y))
    e_y = np.array([lc.y_p - d_y for lc in locs])
    x = np.array([lc.x for lc in locs])
    assert np.max(np.abs(e_y)) < 1e-9
    assert np.all(np.diff(x) > 0.0) and np.max(np.diff(x)) < 0.6
    assert x[-1] == pytest.approx(tp.total_length, abs=1.0)


def test_same_along_position_means_abreast_on_a_common_normal() -> None:
    """x_j = x_i on concentric arcs puts the vehicles on one radius: their distance is the
    designed |D_yj - D_yi| through the whole turn (the formation turns as a rigid body)."""
    tp = TurnPath(CORNER, R)
    a, b = _curve(tp, -12.0), _curve(tp, 12.0)
    assert np.allclose(np.linalg.norm(a - b, axis=1), 24.0)
    xa = np.array([lc.x for lc in locate_series(tp, a)])
    xb = np.array([lc.x for lc in locate_series(tp, b)])
    assert np.max(np.abs(xa - xb)) < 1e-9


def test_speed_factor_is_radius_ratio_turn_2() -> None:
    arc = TurnPath(CORNER, R).pieces[1]
    assert speed_factor(arc, 12.0) == pytest.approx((R - 12.0) / R)  # inside of a right turn
    assert speed_factor(arc, -12.0) == pytest.approx((R + 12.0) / R)
    assert speed_factor(TurnPath(CORNER, R).pieces[0], 12.0) == 1.0
    left = TurnPath(Path([(0, 0, 5), (100, 0, 5), (100, -100, 5)]), 20.0).pieces[1]
    assert left.sign == -1 and speed_factor(left, 5.0) == pytest.approx(25.0 / 20.0)


def test_bad_turn_geometry_is_refused() -> None:
    with pytest.raises(ValueError, match="segment 1 .* too short"):
        TurnPath(Path([(0, 0, 5), (100, 0, 5), (100, 30, 5), (0, 30, 5)]), 20.0)
    with pytest.raises(ValueError, match="turns back"):
        TurnPath(Path([(0, 0, 5), (100, 0, 5), (0, 1, 5)]), 5.0)
    with pytest.raises(ValueError):
        TurnPath(CORNER, -1.0)
    assert "LOS_TURN_R 500 m" in (turn_problem(CORNER, 500.0) or "")
    assert isinstance(make_tracker(CORNER, 500.0, (0, 0, 0)), PathTracker)  # falls back
    assert isinstance(make_tracker(CORNER, R, (0, 0, 0)), TurnTracker)
    # A sloped corner keeps its sharp corner.
    assert not TurnPath(Path([(0, 0, 5), (100, 0, 15), (100, 100, 15)]), 20.0).has_arcs


def test_min_turn_radius_solves_the_steady_turn() -> None:
    m = NominalModel()
    a = np.array([[m.Y_uv, m.Y_ur - m.m], [m.N_uv, m.N_ur]])
    v, r = np.linalg.solve(a, -np.array([m.Y_uudr, m.N_uudr]) * m.DELTA_MAX)  # u = 1 m/s
    assert m.min_turn_radius(margin=1.0) == pytest.approx(1.0 / abs(r))
    assert m.min_turn_radius() == pytest.approx(2.0 / abs(r))


def test_tracker_switches_by_own_progress_and_reports_the_corner_once() -> None:
    tp = TurnPath(CORNER, R)
    tr = TurnTracker(tp, (0.0, 12.0, 0.0))
    rot = euler_to_rotation(0.0, 0.0, 0.0)
    states = [tr.update(tuple(p), rot) for p in _curve(tp, 12.0)]
    reached = [s.reached for s in states if s.reached]
    assert reached == [(1,)]
    on_arc = [s for s in states if s.turn_rate_per_speed != 0.0]
    assert on_arc and all(s.kappa == pytest.approx((R - 12.0) / R) for s in on_arc)
    assert all(s.turn_rate_per_speed == pytest.approx(1.0 / (R - 12.0)) for s in on_arc)
    assert max(abs(s.e_y) for s in states) < 1e-9
    assert states[-1].k == 1
    tr.reset(0)
    assert tr.k == 0


def test_states_say_how_their_path_parameter_moves() -> None:
    """(TURN-2): on an arc of radius R_j = kappa R the reference moves at x_dot / kappa, the
    frame turns at x_dot / R_j, and the reference's speed command is kappa times as fast for
    this vehicle; on a straight line (either tracker) all of that is the identity."""
    tp = TurnPath(CORNER, R)
    rot = euler_to_rotation(0.0, 0.0, 0.0)
    states = [TurnTracker(tp, (0.0, 12.0, 0.0)).update(tuple(p), rot) for p in _curve(tp, 12.0)]
    arc = next(s for s in states if s.turn_rate_per_speed != 0.0)
    a = arc.R_pb[0]
    kappa, x_dot = (R - 12.0) / R, a[0] * 1.5 + a[1] * 0.1  # (3.3a): R_pb (u, v, w), w = 0
    xi_dot, omega_p = arc.path_rates(1.5, 0.1, 0.0)
    assert xi_dot == pytest.approx(x_dot / kappa) and omega_p == pytest.approx(x_dot / (R - 12.0))
    assert arc.own_speed(1.5, 0.2) == pytest.approx((1.5 * kappa, 0.2 * kappa))
    for line in (states[0], PathTracker(CORNER).update((10.0, 1.0, 0.0), rot)):
        a = line.R_pb[0]
        assert line.path_rates(1.5, 0.1, 0.0) == (a[0] * 1.5 + a[1] * 0.1 + a[2] * 0.0, 0.0)
        assert line.own_speed(1.5, 0.2) == (1.5, 0.2)


# ---- the scenario's turn_radius ----------------------------------------------------------

def _sc(**over: object) -> dict:
    base = {
        "path": [[0, 0, 30], [500, 0, 30], [500, 500, 30]], "speed": 1.5,
        "formation": {"a": 0.5},
        "vehicles": [{"id": 1, "offset": [0, -12, 0]}, {"id": 2, "offset": [0, 12, 0]}],
    }
    base.update(over)
    return base


def test_turn_radius_default_and_checks() -> None:
    sc = parse_scenario(_sc())
    assert sc.turn_radius == math.ceil(1.2 * 12.0 * 1.5 / 0.5)  # the speed band binds: 44 m
    assert parse_scenario(_sc(turn_radius=0)).turn_radius == 0.0
    straight = parse_scenario(_sc(path=[[0, 0, 30], [500, 0, 30]]))
    assert straight.turn_radius == 0.0
    with pytest.raises(ConfigError, match=r"turn_radius.*\[u_d - a, u_d \+ a\].*>= 36\.0 m"):
        parse_scenario(_sc(turn_radius=30.0))
    with pytest.raises(ConfigError, match=r"turn_radius.*tightest turn"):
        parse_scenario(_sc(turn_radius=20.0, formation={"a": 1.0}))
    with pytest.raises(ConfigError, match=r"turn_radius.*too short"):
        parse_scenario(_sc(turn_radius=600.0))
    with pytest.raises(ConfigError, match="turn_radius"):
        parse_scenario(_sc(turn_radius=-5))


# ---- the shape figures -------------------------------------------------------------------

def _track(sysid: int, tp: TurnPath, d_y: float, speed: float, t: np.ndarray) -> Track:
    curve = _curve(tp, d_y, step=0.05)
    locs = locate_series(tp, curve)
    xs = np.array([lc.x for lc in locs])
    pos = np.array([curve[min(len(xs) - 1, np.searchsorted(xs, speed * ti))] for ti in t])
    x = np.array([lc.x for lc in locate_series(tp, pos)])
    zero = np.zeros(len(t))
    return Track(sysid, t, pos, np.zeros_like(pos), zero, zero, x, x)


def test_shape_figures_of_a_rigid_turn() -> None:
    sc = parse_scenario(_sc(turn_radius=40.0))
    tp = TurnPath(Path(sc.path), 40.0)
    t = np.arange(0.0, 600.0, 0.5)
    tracks = {1: _track(1, tp, -12.0, 1.5, t), 2: _track(2, tp, 12.0, 1.5, t)}
    fig = corner_figures(tracks, sc)
    assert fig["turns"]["samples"] > 0 and fig["straight"]["samples"] > 0
    assert fig["turns"]["max_distance_deviation_m"] < 0.1  # sampling of the curve only
    assert fig["turns"]["min_separation_ratio"] > 0.99
    assert fig["straight"]["max_formation_error_m"] < 0.1
    # A vehicle that keeps its old line through the corner breaks the shape.
    lagging = _track(2, TurnPath(Path(sc.path), 0.0), 12.0, 1.5, t)
    bad = corner_figures({1: tracks[1], 2: lagging}, sc)
    assert bad["turns"]["max_distance_deviation_m"] > 3.0

"""Plots: one map convention (east to the right, north up) in plot_xy, the overview and
shape_plot; on a path with corners the reference and each vehicle's own path drawn with the arcs
the vehicles fly; shape_plot's legends rounded; a shape plot by default on corner paths. Checked
on the figure objects of synthetic runs (each vehicle exactly on its planned path)."""

from __future__ import annotations

import math

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from gcs_tools.results.analysis import RunLog, Track  # noqa: E402
from gcs_tools.results.corner_plot import draw_shape  # noqa: E402
from gcs_tools.results.plots import plot_run, trajectory  # noqa: E402
from geometry.path import Path as MissionPath  # noqa: E402
from geometry.turn_path import TurnPath  # noqa: E402
from scenario.loader import parse_scenario  # noqa: E402
from scenario.model import Scenario  # noqa: E402
from scenario.separation import planned_positions  # noqa: E402

CORNER = [[0.0, 0.0, 30.0], [300.0, 0.0, 30.0], [300.0, 300.0, 30.0]]  # north, then east


def _scenario(path, vehicles, radius: float | None = 45.0) -> Scenario:
    data = {"path": path, "speed": 1.5, "formation": {"a": 0.5}, "vehicles": vehicles}
    if radius is not None:
        data["turn_radius"] = radius
    return parse_scenario(data)


def _run(sc: Scenario, duration: float = 300.0) -> RunLog:
    """Every vehicle exactly on its planned path at u_d (no errors), sampled at 2 Hz."""
    tp = TurnPath(MissionPath(sc.path), sc.turn_radius)
    t = np.arange(0.0, duration, 0.5)
    tracks = {}
    starts = np.array([s.s_start for s in MissionPath(sc.path).segments])
    for v in sc.vehicles:
        x = sc.speed * t + v.offset[0]
        pos = planned_positions(tp, v.offset, x, 0.0)
        vel = np.gradient(pos, t, axis=0)
        n = len(t)
        tracks[v.id] = Track(
            sysid=v.id, t=t, pos=pos, vel=vel, e_y=np.zeros(n), e_z=np.zeros(n), x=x,
            xi=x - v.offset[0], k=np.clip(np.searchsorted(starts, x, side="right") - 1, 0,
                                          len(starts) - 1),
            v_path=np.full(n, sc.speed), att=np.zeros((n, 3)),
            reported={"u_c": np.full(n, sc.speed), "form_err": np.zeros(n)},
            wall=t.copy())
    return RunLog(tracks, [], (0.0, duration))


def test_plot_xy_is_a_map_east_right_north_up() -> None:
    """Before: north on the horizontal axis, east vertical (a mirror of shape_plot's map)."""
    sc = _scenario(CORNER, [{"id": 1, "offset": [0.0, -12.0, 0.0]},
                            {"id": 2, "offset": [0.0, 12.0, 0.0]}])
    run = _run(sc)
    fig, ax = plt.subplots()
    trajectory(ax, run, sc)
    assert ax.get_xlabel() == "east (m)" and ax.get_ylabel() == "north (m)"
    assert not ax.xaxis_inverted() and not ax.yaxis_inverted()
    track = next(line for line in ax.get_lines() if line.get_label().startswith("vehicle 1"))
    pos = run.tracks[1].pos
    np.testing.assert_allclose(track.get_xdata(), pos[:, 1])  # x: east
    np.testing.assert_allclose(track.get_ydata(), pos[:, 0])  # y: north
    assert ax.get_aspect() == 1.0
    plt.close(fig)


def test_corner_paths_are_drawn_with_the_arcs_the_vehicles_fly() -> None:
    """Before: the reference and the dotted own lines had sharp corners. The reference now
    passes the corner at R (1/cos(alpha/2) - 1) = 18.6 m from the waypoint (alpha = 90 deg,
    R = 45 m), and each own path is the concentric arc R - sign D_y (to starboard: 33 m and
    57 m from the arc's centre), where the vehicles' tracks are."""
    sc = _scenario(CORNER, [{"id": 1, "offset": [0.0, -12.0, 0.0]},
                            {"id": 2, "offset": [0.0, 12.0, 0.0]}])
    run = _run(sc)
    fig, ax = plt.subplots()
    trajectory(ax, run, sc)
    lines = ax.get_lines()
    ref = next(line for line in lines if line.get_label() == "reference path")
    east, north = np.asarray(ref.get_xdata()), np.asarray(ref.get_ydata())
    gap = np.hypot(north - 300.0, east - 0.0).min()
    assert gap == pytest.approx(45.0 * (1.0 / math.cos(math.pi / 4) - 1.0), abs=0.1)
    centre = (300.0 - 45.0, 45.0)  # north, east: 45 m to starboard of the tangent point
    dotted = [line for line in lines if line.get_linestyle() == ":"]
    assert len(dotted) == 2
    for line, radius in zip(dotted, (57.0, 33.0), strict=True):  # D_y -12 (outer), +12 (inner)
        e, n = np.asarray(line.get_xdata()), np.asarray(line.get_ydata())
        on_arc = (n > centre[0] + 1.0) & (e < centre[1] - 1.0)
        assert on_arc.sum() > 10
        np.testing.assert_allclose(np.hypot(n[on_arc] - centre[0], e[on_arc] - centre[1]),
                                   radius, atol=1e-6)
    plt.close(fig)


def test_shape_plot_legends_are_rounded_and_its_map_matches() -> None:
    """Before: "design 9.43398 m"."""
    sc = _scenario(CORNER, [{"id": 1, "offset": [0.0, 0.0, 0.0]},
                            {"id": 2, "offset": [-5.0, 8.0, 0.0]}])
    fig = draw_shape(_run(sc), sc)
    ax_xy, _ax_e, ax_d = fig.axes
    labels = [t.get_text() for t in ax_d.get_legend().get_texts()]
    assert "1-2 (design 9.43 m)" in labels, labels
    assert ax_xy.get_xlabel() == "east (m)" and ax_xy.get_ylabel() == "north (m)"
    plt.close(fig)


def test_a_corner_path_gets_a_shape_plot_by_default(tmp_path) -> None:
    """Before: only ``python -m gcs_tools.shape_plot`` drew it."""
    vehicles = [{"id": 1, "offset": [0.0, -12.0, 0.0]}, {"id": 2, "offset": [0.0, 12.0, 0.0]}]
    corner = _scenario(CORNER, vehicles)
    (tmp_path / "c").mkdir()
    written = {p.name for p in plot_run(_run(corner), corner, tmp_path / "c")}
    assert "plot_shape.png" in written and (tmp_path / "c" / "plot_shape.png").stat().st_size
    line = _scenario([[0.0, 0.0, 30.0], [600.0, 0.0, 30.0]], vehicles, radius=None)
    (tmp_path / "s").mkdir()
    written = {p.name for p in plot_run(_run(line), line, tmp_path / "s")}
    assert "plot_shape.png" not in written and "plot_xy.png" in written

"""PNG plots of a run like the paper's Fig. 3.4, from the tlog's tracks (matplotlib, Agg).

- ``plot_cross_track.png``: (a) cross-track error norm |(e_y, e_z)| of each vehicle;
- ``plot_velocity.png``: (b) inertial x-velocity dx_j/dt of each vehicle (for a path that is
  not along north: the velocity along the current path segment, labelled so);
- ``plot_xy.png``: (c) the horizontal trajectories as a map (east to the right, north up, equal
  scale: .map_view, as every map view of the tools; the paper's Fig. 3.4(c) puts its x
  axis, north here, horizontal) over the reference path and each vehicle's own path, with the turn
  arcs the vehicles fly on a path with corners;
- ``plot_depth.png``: depth of each vehicle with its own line's depth;
- ``plot_formation.png``: the along-track formation error (spread of x_j - D_xj);
- ``plot_shape.png`` (a path with corners only): gcs_tools.results.corner_plot's figure;
- ``plot_overview.png``: all five on one page.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # files only: no display, and no GUI toolkit needed

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.axes import Axes  # noqa: E402
from PIL import Image  # noqa: E402  (matplotlib's own image library)

from gcs_tools.results.analysis import (  # noqa: E402
    CROSS_TRACK_SETTLED,
    FORMATION_SETTLED,
    RunLog,
    Track,
    formation_spread,
)
from gcs_tools.results.corner_figures import corners  # noqa: E402
from gcs_tools.results.map_view import MAP_XLABEL, MAP_YLABEL, map_xy  # noqa: E402
from geometry.path import Path as MissionPath  # noqa: E402
from scenario.model import Scenario  # noqa: E402
from scenario.separation import planned_path  # noqa: E402

DPI = 110


def _colour(n: int) -> str:
    return f"C{n % 10}"


def _label(sc: Scenario, sysid: int) -> str:
    dx, dy, dz = sc.vehicle_spec(sysid).offset
    return f"vehicle {sysid} (D = {dx:g}, {dy:g}, {dz:g} m)"


def _along_north(path: MissionPath) -> bool:
    return all(abs(s.x_axis[0] - 1.0) < 1e-9 for s in path.segments)


def _tracks(run: RunLog) -> list[tuple[int, Track]]:
    return [(j, tr) for j, tr in run.tracks.items() if len(tr.t)]


def _finish(ax: Axes, title: str, xlabel: str, ylabel: str, legend: bool = True) -> None:
    ax.set_title(title, fontsize=10)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.grid(True, alpha=0.3)
    if legend and ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=7, loc="best")


def cross_track(ax: Axes, run: RunLog, sc: Scenario) -> None:
    for n, (j, tr) in enumerate(_tracks(run)):
        ax.plot(tr.t, tr.e_norm, color=_colour(n), lw=1.2, label=_label(sc, j))
    ax.axhline(CROSS_TRACK_SETTLED, color="k", ls=":", lw=0.8,
               label=f"{CROSS_TRACK_SETTLED:g} m")
    ax.set_ylim(bottom=0.0)
    _finish(ax, "(a) cross-track error norm", "time t (s)", "|(e_y, e_z)| (m)")


def velocity(ax: Axes, run: RunLog, sc: Scenario) -> None:
    north = _along_north(MissionPath(sc.path))
    for n, (j, tr) in enumerate(_tracks(run)):
        v = tr.vel[:, 0] if north else tr.v_path
        ax.plot(tr.t, v, color=_colour(n), lw=1.2, label=_label(sc, j))
    ax.axhline(sc.speed, color="k", ls="--", lw=0.8, label=f"u_d = {sc.speed:g} m/s")
    if north:
        _finish(ax, "(b) inertial x-velocity", "time t (s)", "dx_j/dt, north (m/s)")
    else:
        _finish(ax, "(b) velocity along the path", "time t (s)",
                "velocity along the path segment (m/s)")


def frame_equal(ax: Axes, pos: np.ndarray) -> None:
    """Limits that show the (north, east) points ``pos`` at equal scale filling the axes box
    (the shorter side's range widens about its centre): a long straight run is a thin strip
    in the middle of its panel, and the approach panel beside it shows the start enlarged."""
    lo, hi = pos.min(axis=0), pos.max(axis=0)
    pad = 0.05 * max(hi - lo) + 5.0
    lo, hi = lo - pad, hi + pad
    box = ax.get_position()
    w, h = ax.figure.get_size_inches()
    ratio = (box.height * h) / (box.width * w)  # of the box: height over width
    span_n, span_e = hi[0] - lo[0], hi[1] - lo[1]
    if span_n < ratio * span_e:
        mid, span_n = 0.5 * (lo[0] + hi[0]), ratio * span_e
        lo[0], hi[0] = mid - span_n / 2, mid + span_n / 2
    else:
        mid, span_e = 0.5 * (lo[1] + hi[1]), span_n / ratio
        lo[1], hi[1] = mid - span_e / 2, mid + span_e / 2
    ax.set_xlim(lo[1], hi[1])
    ax.set_ylim(lo[0], hi[0])
    ax.set_aspect("equal", adjustable="box")


def _zoom_time(run: RunLog) -> float:
    """End of the approach: when the last vehicle's cross-track error has settled (or a
    quarter of the run if one never does)."""
    ends, settled = [], []
    for _, tr in _tracks(run):
        ends.append(float(tr.t[-1]))
        settled.append(tr.settle_time(CROSS_TRACK_SETTLED))
    t = max(settled, default=0.0)
    return t * 1.3 if np.isfinite(t) and t > 0 else 0.25 * max(ends, default=0.0)


def trajectory(ax: Axes, run: RunLog, sc: Scenario, until: float | None = None) -> None:
    """xy-trajectories as a map (east right, north up) at equal scale, over the path each
    vehicle follows (its own line, and its turn arcs: scenario.separation.planned_path);
    ``until`` (s): only the part up to that time."""
    tracks = _tracks(run)
    ax.plot(*map_xy(planned_path(sc.path, sc.turn_radius)), color="k", ls="--", lw=0.9,
            label="reference path")
    shown = []
    for n, (j, tr) in enumerate(tracks):
        pos = tr.pos[tr.t <= until] if until is not None else tr.pos
        if not len(pos):
            continue
        shown.append(pos[:, :2])
        _dx, d_y, d_z = sc.vehicle_spec(j).offset
        ax.plot(*map_xy(planned_path(sc.path, sc.turn_radius, d_y, d_z)), color=_colour(n),
                ls=":", lw=0.8)
        ax.plot(*map_xy(pos), color=_colour(n), lw=1.2, label=_label(sc, j))
        ax.plot(pos[0, 1], pos[0, 0], "o", color=_colour(n), ms=4)
    if shown:  # the path may run far beyond where the vehicles got: frame the vehicles
        frame_equal(ax, np.concatenate(shown))
    title = "(c) map: xy-trajectories (dotted: each vehicle's own path, o: start)"
    if until is not None:
        title = f"(c) the approach, t <= {until:.0f} s (map, same scale on both axes)"
    _finish(ax, title, MAP_XLABEL, MAP_YLABEL, legend=until is not None)


def approach(ax: Axes, run: RunLog, sc: Scenario) -> None:
    trajectory(ax, run, sc, until=_zoom_time(run))


def depth(ax: Axes, run: RunLog, sc: Scenario) -> None:
    path = MissionPath(sc.path)
    for n, (j, tr) in enumerate(_tracks(run)):
        d_z = sc.vehicle_spec(j).offset[2]
        seg = [path.segments[k] for k in tr.k]
        own = np.array([s.start[2] + (x - s.s_start) * s.x_axis[2] + d_z * s.z_axis[2]
                        for s, x in zip(seg, tr.x, strict=True)])  # fmt: skip
        ax.plot(tr.t, tr.pos[:, 2], color=_colour(n), lw=1.2, label=_label(sc, j))
        ax.plot(tr.t, own, color=_colour(n), ls=":", lw=0.8)
    ax.invert_yaxis()  # deeper is lower, as on a depth chart
    _finish(ax, "depth (dotted: each vehicle's own line)", "time t (s)", "depth z (m)")


def formation(ax: Axes, run: RunLog, sc: Scenario) -> None:
    ts, spread = formation_spread(run.tracks)
    ax.plot(ts, spread, color="C0", lw=1.2, label="max_j - min_j of x_j - D_xj")
    ax.axhline(FORMATION_SETTLED, color="k", ls=":", lw=0.8, label=f"{FORMATION_SETTLED:g} m")
    ax.set_ylim(bottom=0.0)
    _finish(ax, "along-track formation error", "time t (s)", "spread of x_j - D_xj (m)")


PANELS = (  # file, the overview's axes it shows (row, column), as read left to right
    ("plot_cross_track.png", ((0, 0),)),
    ("plot_velocity.png", ((0, 1),)),
    ("plot_xy.png", ((0, 2), (1, 2))),  # the whole run and the approach enlarged
    ("plot_depth.png", ((1, 0),)),
    ("plot_formation.png", ((1, 1),)),
)
OVERVIEW = ((cross_track, velocity, trajectory), (depth, formation, approach))


def _cells(axes: np.ndarray, width: int, height: int) -> dict[tuple[int, int], tuple]:
    """Pixel box (x0, x1, y0, y1; image rows from the top) of each overview cell: the
    boundaries lie halfway between neighbouring axes, so a cell holds its axes' labels."""
    pos = [[ax.get_position() for ax in row] for row in axes]
    rows, cols = axes.shape
    xs = [0.0] + [(pos[0][c].x1 + pos[0][c + 1].x0) / 2 for c in range(cols - 1)] + [1.0]
    ys = [0.94] + [(pos[r][0].y0 + pos[r + 1][0].y1) / 2 for r in range(rows - 1)] + [0.0]
    return {(r, c): (round(xs[c] * width), round(xs[c + 1] * width),
                     round((1 - ys[r]) * height), round((1 - ys[r + 1]) * height))
            for r in range(rows) for c in range(cols)}


def plot_run(run: RunLog, sc: Scenario, out_dir: Path) -> list[Path]:
    """Write every plot into ``out_dir``; the files written (none without any position).

    The overview is drawn once, on a fixed grid, and each panel file is cut out of its
    pixels: drawing the panels again in figures of their own, with matplotlib's constrained
    layout, took five times as long (layout and tick work dominate, not the data), and a
    report is written after every run."""
    out_dir = Path(out_dir)
    if not _tracks(run):
        return []
    fig, axes = plt.subplots(2, 3, figsize=(20.0, 10.0), dpi=DPI)
    fig.subplots_adjust(left=0.045, right=0.965, bottom=0.065, top=0.91, wspace=0.24,
                        hspace=0.3)
    for row, draws in enumerate(OVERVIEW):
        for col, draw in enumerate(draws):
            draw(axes[row, col], run, sc)
    fig.suptitle(f"{sc.name}: {len(run.tracks)} vehicle(s), u_d = {sc.speed:g} m/s")
    fig.canvas.draw()
    pixels = np.asarray(fig.canvas.buffer_rgba())[:, :, :3]
    plt.close(fig)
    cells = _cells(axes, pixels.shape[1], pixels.shape[0])
    written = []
    for name, shown in PANELS:
        x0 = min(cells[c][0] for c in shown)
        x1 = max(cells[c][1] for c in shown)
        y0 = min(cells[c][2] for c in shown)
        y1 = max(cells[c][3] for c in shown)
        Image.fromarray(np.ascontiguousarray(pixels[y0:y1, x0:x1])).save(out_dir / name)
        written.append(out_dir / name)
    if corners(sc):  # a path with corners: the formation's shape through them
        from gcs_tools.results.corner_plot import save_shape

        written.append(save_shape(run, sc, out_dir / "plot_shape.png"))
    Image.fromarray(np.ascontiguousarray(pixels)).save(out_dir / "plot_overview.png")
    written.append(out_dir / "plot_overview.png")
    return written

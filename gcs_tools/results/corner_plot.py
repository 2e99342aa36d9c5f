"""A figure of a formation on a path with corners, from a run folder's tlog and scenario:
(a) the trajectories as a map (gcs_tools.results.map_view: east to the right, north up, equal
scale) over the reference path and each vehicle's own path, with the turn arcs they fly, (b) the
cross-track error norm of each vehicle, (c) the deviation of every inter-vehicle distance from
its designed value, with the turns shaded (gcs_tools.results.corner_figures).
A run's report draws it as ``plot_shape.png`` when the path has corners (gcs_tools.results.plots).

``python -m gcs_tools.shape_plot RUN_DIR OUT.png``
"""

from __future__ import annotations

import argparse
import itertools
from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from gcs_tools.results.analysis import RunLog, load_run  # noqa: E402
from gcs_tools.results.corner_figures import CORNER_CLEARANCE, corners  # noqa: E402
from gcs_tools.results.map_view import MAP_XLABEL, MAP_YLABEL, map_xy  # noqa: E402
from scenario.loader import load_scenario  # noqa: E402
from scenario.model import Scenario  # noqa: E402
from scenario.separation import planned_path  # noqa: E402


def design_distance(sc: Scenario, a: int, b: int) -> float:
    """d_ab* = |r_pa - r_pb|, the designed distance of vehicles a and b (their offsets)."""
    return float(np.linalg.norm(np.subtract(sc.vehicle_spec(a).offset, sc.vehicle_spec(b).offset)))


def draw_shape(run: RunLog, sc: Scenario) -> Figure:
    """The figure (module docstring) of a run's tracks and its scenario."""
    tracks = [(j, tr) for j, tr in run.tracks.items() if len(tr.t)]
    fig = plt.figure(figsize=(11.0, 7.5))
    ax_xy = fig.add_subplot(1, 2, 1)
    ax_e = fig.add_subplot(2, 2, 2)
    ax_d = fig.add_subplot(2, 2, 4)
    ax_xy.plot(*map_xy(planned_path(sc.path, sc.turn_radius)), "k--", lw=0.8,
               label="reference path")
    for n, (j, tr) in enumerate(tracks):
        _dx, d_y, d_z = sc.vehicle_spec(j).offset
        ax_xy.plot(*map_xy(planned_path(sc.path, sc.turn_radius, d_y, d_z)), f"C{n}", ls=":",
                   lw=0.7)
        ax_xy.plot(*map_xy(tr.pos), f"C{n}", lw=1.0, label=f"vehicle {j} (D_y = {d_y:g} m)")
        ax_e.semilogy(tr.t, np.maximum(tr.e_norm, 1e-3), f"C{n}", lw=0.8, label=f"vehicle {j}")
    ax_xy.set_aspect("equal", adjustable="datalim")
    ax_xy.set_xlabel(MAP_XLABEL)
    ax_xy.set_ylabel(MAP_YLABEL)
    radius = f"turn radius {sc.turn_radius:g} m" if sc.turn_radius > 0 else "sharp corners"
    ax_xy.set_title(f"(a) {sc.name}: map, {radius} (dotted: own paths)", fontsize=9)
    ax_xy.legend(fontsize=7, loc="best")
    # Turns: the reference point within CORNER_CLEARANCE of a corner.
    if tracks:
        t0 = tracks[0][1]
        ref_x = np.mean([np.interp(t0.t, tr.t, tr.xi) for _, tr in tracks], axis=0)
        near = np.zeros(len(t0.t), dtype=bool)
        for a, b in corners(sc):
            near |= (ref_x > a - CORNER_CLEARANCE) & (ref_x < b + CORNER_CLEARANCE)
        for ax in (ax_e, ax_d):
            ax.fill_between(t0.t, 0, 1, where=near, color="0.9", transform=ax.get_xaxis_transform(),
                            label=f"within {CORNER_CLEARANCE:g} m of a corner")
    for (a, ta), (b, tb) in itertools.combinations(tracks, 2):
        design = design_distance(sc, a, b)
        common, ia, ib = np.intersect1d(np.round(ta.t * 1e3), np.round(tb.t * 1e3),
                                        return_indices=True)
        d = np.linalg.norm(ta.pos[ia] - tb.pos[ib], axis=1)
        ax_d.plot(common * 1e-3, d - design, lw=0.8, label=f"{a}-{b} (design {design:.2f} m)")
    ax_e.set_title("(b) cross-track error |(e_y, e_z)|", fontsize=9)
    ax_e.set_ylabel("m")
    ax_d.set_title("(c) distance between vehicles minus its design", fontsize=9)
    ax_d.set_xlabel("simulated time (s)")
    ax_d.set_ylabel("m")
    for ax in (ax_e, ax_d):
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7, loc="best")
    fig.tight_layout()
    return fig


def save_shape(run: RunLog, sc: Scenario, out: Path) -> Path:
    """Draw the figure into the PNG ``out``."""
    fig = draw_shape(run, sc)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=100)
    plt.close(fig)
    return out


def plot_shape(run_dir: Path, out: Path) -> Path:
    sc = load_scenario(run_dir / "scenario.yaml")
    return save_shape(load_run(str(run_dir / "telemetry.tlog"), sc), sc, out)


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m gcs_tools.shape_plot", description=__doc__)
    ap.add_argument("run_dir", type=Path, help="a run folder of mission.py")
    ap.add_argument("out", type=Path, help="the PNG to write")
    args = ap.parse_args(argv)
    print(plot_shape(args.run_dir, args.out))
    return 0

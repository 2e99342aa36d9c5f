"""PNG plots of a run's navigation against the plant's truth (matplotlib, Agg).

- ``plot_nav_error.png``: each vehicle's navigation error |estimate - truth| (horizontal and
  3-D) over the true distance travelled;
- ``plot_nav_track.png``: each vehicle's true and believed horizontal tracks (north up,
  east right, equal aspect).
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from gcs_tools.results.analysis import RunLog  # noqa: E402
from gcs_tools.results.truth import nav_errors  # noqa: E402

DPI = 110


def plot_navigation(run: RunLog, out_dir: Path) -> list[Path]:
    """The two plots in ``out_dir``; their paths."""
    out = []
    fig, ax = plt.subplots(figsize=(8, 4.5))
    for n, (j, believed) in enumerate(sorted(run.believed.items())):
        true = run.truth.get(j)
        if true is None or not len(true.t) or not len(believed.t):
            continue
        err = nav_errors(believed, true)
        steps = np.hypot(*np.diff(true.pos[:, :2], axis=0).T)
        dist = np.concatenate(([0.0], np.cumsum(steps)))
        d_at = np.interp(believed.t, true.t, dist)
        ax.plot(d_at, np.hypot(err[:, 0], err[:, 1]), color=f"C{n % 10}",
                label=f"vehicle {j} horizontal")
        ax.plot(d_at, np.linalg.norm(err, axis=1), color=f"C{n % 10}", ls=":", lw=0.8)
    ax.set(xlabel="true distance travelled (m)", ylabel="navigation error (m)",
           title="Navigation error (estimate - truth); dotted: 3-D")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    out.append(_save(fig, out_dir / "plot_nav_error.png"))

    fig, ax = plt.subplots(figsize=(8, 6))
    for n, (j, believed) in enumerate(sorted(run.believed.items())):
        true = run.truth.get(j)
        if true is None or not len(true.t):
            continue
        ax.plot(true.pos[:, 1], true.pos[:, 0], color=f"C{n % 10}", label=f"vehicle {j} true")
        ax.plot(believed.pos[:, 1], believed.pos[:, 0], color=f"C{n % 10}", ls="--", lw=0.8,
                label=f"vehicle {j} believed")
    ax.set(xlabel="east (m)", ylabel="north (m)", title="True (solid) and believed (dashed) tracks")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    out.append(_save(fig, out_dir / "plot_nav_track.png"))
    return out


def _save(fig: plt.Figure, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return path

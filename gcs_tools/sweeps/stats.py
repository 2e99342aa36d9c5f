"""Monte-Carlo statistics of a sweep: ``sweep_summary.csv``, its plots and ``sweep_report.md``.

Per combination of the swept values (a group of runs that differ only by seed): the median
and the 5th and 95th percentiles (numpy's linear interpolation) of each figure over the runs
that finished, and the success rate over every run of the group (a failed run counts as a
failure): a run succeeds when it exits cleanly and ends with every vehicle's |e| < 1 m
(``final_cross_track_m``) and a formation error below 0.5 m (``formation_error_m``).
"""

from __future__ import annotations

import csv
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from gcs_tools.results.analysis import CROSS_TRACK_SETTLED, FORMATION_SETTLED
from gcs_tools.sweeps.task import FIGURES, NOT_RUN, STOPPED

SUCCESS_CROSS_TRACK_M = CROSS_TRACK_SETTLED
# An axis or colour scale spans at least this fraction of the largest |value| (and at least
# MIN_SPAN_ABS): autoscaling would otherwise draw 1e-4 m of seed noise on a 6 m error as a trend.
MIN_SPAN_REL = 0.2
MIN_SPAN_ABS = 1e-3
SUCCESS_FORMATION_M = FORMATION_SETTLED
STATS = (("median", 50.0), ("p5", 5.0), ("p95", 95.0))

Row = dict[str, Any]


def _number(value: Any) -> float | None:
    if isinstance(value, bool) or not isinstance(value, int | float):
        return None
    return float(value) if math.isfinite(value) else None


def succeeded(row: Row) -> bool:
    """The run exited cleanly and ended inside the success thresholds."""
    e, f = _number(row.get("final_cross_track_m")), _number(row.get("formation_error_m"))
    return (row.get("exit_status") == 0 and e is not None and f is not None
            and e < SUCCESS_CROSS_TRACK_M and f < SUCCESS_FORMATION_M)


def summarize(rows: Sequence[Row], keys: Sequence[str]) -> list[Row]:
    """One row per combination of ``keys``' values, in the order the runs were planned."""
    groups: dict[tuple[Any, ...], list[Row]] = {}
    for row in rows:
        groups.setdefault(tuple(row.get(k) for k in keys), []).append(row)
    out = []
    for combo, members in groups.items():
        ran = [r for r in members if r.get("exit_status") == 0]
        entry: Row = {**dict(zip(keys, combo, strict=True)), "runs": len(members),
                      "finished": len(ran),
                      "success_rate": sum(map(succeeded, members)) / len(members)}
        for fig in FIGURES:
            values = [v for v in (_number(r.get(fig)) for r in ran) if v is not None]
            for name, q in STATS:
                entry[f"{fig}_{name}"] = float(np.percentile(values, q)) if values else None
        out.append(entry)
    return out


def write_summary(summary: Sequence[Row], path: Path) -> None:
    columns = list(summary[0]) if summary else ["runs"]
    with open(path, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=columns)
        writer.writeheader()
        for row in summary:
            writer.writerow({k: "" if row.get(k) is None else row[k] for k in columns})


def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def honest_limits(values: Sequence[float]) -> tuple[float, float]:
    """Limits of an axis for ``values``: their range, widened about its middle to at least
    MIN_SPAN_REL of the largest magnitude (and MIN_SPAN_ABS)."""
    lo, hi = float(min(values)), float(max(values))
    span = max(hi - lo, MIN_SPAN_REL * max(abs(lo), abs(hi)), MIN_SPAN_ABS)
    mid = 0.5 * (lo + hi)
    pad = 0.05 * span
    return mid - 0.5 * span - pad, mid + 0.5 * span + pad


def _axis(values: Sequence[Any]) -> tuple[list[float], list[str] | None]:
    """Positions of the x values: the numbers themselves, or 0, 1, ... with labels."""
    nums = [_number(v) for v in values]
    if all(n is not None for n in nums):
        return [float(n) for n in nums if n is not None], None
    return [float(i) for i in range(len(values))], [str(v) for v in values]


def band_plot(summary: Sequence[Row], keys: Sequence[str], figure: str, path: Path) -> bool:
    """``figure`` against the first key: the median over seeds and the 5-95 % band, one
    line per combination of the other keys.  False (nothing written) without data."""
    if not keys:
        return False
    x_key, others = keys[0], list(keys[1:])
    xs_all = list(dict.fromkeys(r[x_key] for r in summary))
    pos, labels = _axis(xs_all)
    where = dict(zip(xs_all, pos, strict=True))
    groups: dict[tuple[Any, ...], list[Row]] = {}
    for row in summary:
        groups.setdefault(tuple(row.get(k) for k in others), []).append(row)
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    drawn: list[float] = []
    for combo, members in groups.items():
        pts = sorted((where[r[x_key]], r[f"{figure}_median"], r[f"{figure}_p5"],
                      r[f"{figure}_p95"]) for r in members if r[f"{figure}_median"] is not None)
        if not pts:
            continue
        x, med, lo, hi = (list(c) for c in zip(*pts, strict=True))
        label = ", ".join(f"{k}={v}" for k, v in zip(others, combo, strict=True)) or "median"
        line = ax.plot(x, med, marker="o", label=label)[0]
        ax.fill_between(x, lo, hi, color=line.get_color(), alpha=0.2, linewidth=0)
        drawn += lo + hi
    if not drawn:
        plt.close(fig)
        return False
    ax.set_ylim(*honest_limits(drawn))
    ax.ticklabel_format(axis="y", useOffset=False)
    if labels is not None:
        ax.set_xticks(pos, labels)
    runs = sum(int(r["runs"]) for r in summary)
    ax.set_xlabel(x_key)
    ax.set_ylabel(figure)
    ax.set_title(f"{figure} vs {x_key} ({runs} runs): median, 5-95 % band over seeds",
                 fontsize="medium")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize="small")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return True


def heatmap(summary: Sequence[Row], keys: Sequence[str], column: str, path: Path,
            limits: tuple[float, float] | None = None) -> bool:
    """``column`` (e.g. ``formation_error_m_median``, ``success_rate``) over the two swept
    keys, each cell labelled with its value, the colours over ``limits`` (default:
    :func:`honest_limits`).  False unless exactly two keys are swept."""
    if len(keys) != 2:
        return False
    ys, xs = (list(dict.fromkeys(r[k] for r in summary)) for k in keys)
    grid = np.full((len(ys), len(xs)), np.nan)
    for r in summary:
        value = _number(r.get(column))
        if value is not None:
            grid[ys.index(r[keys[0]]), xs.index(r[keys[1]])] = value
    if np.isnan(grid).all():
        return False
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(1.2 * len(xs) + 3.2, 0.8 * len(ys) + 2.4))
    finite = grid[np.isfinite(grid)]
    vmin, vmax = limits or honest_limits(list(finite))
    im = ax.imshow(grid, origin="lower", aspect="auto", cmap="viridis", vmin=vmin, vmax=vmax)
    ax.set_xticks(range(len(xs)), [str(x) for x in xs])
    ax.set_yticks(range(len(ys)), [str(y) for y in ys])
    ax.set_xlabel(keys[1])
    ax.set_ylabel(keys[0])
    for i in range(len(ys)):
        for j in range(len(xs)):
            if np.isfinite(grid[i, j]):
                ax.text(j, i, f"{grid[i, j]:.3g}", ha="center", va="center", fontsize="small",
                        color="black" if im.norm(grid[i, j]) > 0.6 else "white")
    bar = fig.colorbar(im, ax=ax, label=column)
    bar.formatter.set_useOffset(False)
    bar.update_ticks()
    ax.set_title(column, fontsize="medium")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return True


def _cell(value: Any) -> str:
    n = _number(value)
    if n is None:
        return "-" if value is None else str(value)
    return f"{n:.4g}"


def table(rows: Sequence[Row], columns: Sequence[str], header: Sequence[str] | None = None
          ) -> str:
    """A Markdown table of ``columns`` of ``rows``."""
    head = list(header or columns)
    lines = ["| " + " | ".join(head) + " |", "|" + " --- |" * len(head)]
    lines += ["| " + " | ".join(_cell(r.get(c)) for c in columns) + " |" for r in rows]
    return "\n".join(lines)


def figure_table(summary: Sequence[Row], keys: Sequence[str]) -> str:
    """Per combination: the success rate and 'median [p5, p95]' of each figure with data."""
    figs = [f for f in FIGURES if any(r[f"{f}_median"] is not None for r in summary)]
    cells = []
    for r in summary:
        cell = {k: r.get(k) for k in keys}
        cell.update(runs=r["runs"], finished=r["finished"], success=f"{r['success_rate']:.0%}")
        for f in figs:
            m = r[f"{f}_median"]
            cell[f] = "-" if m is None else (f"{m:.4g} [{r[f'{f}_p5']:.4g}, "
                                             f"{r[f'{f}_p95']:.4g}]")
        cells.append(cell)
    columns = [*keys, "runs", "finished", "success", *figs]
    return table(cells, columns)


def write_report(path: Path, *, command: str, where: str, keys: Sequence[str],
                 rows: Sequence[Row], summary: Sequence[Row], window: float,
                 plots: Sequence[str], wall_s: float, ran: int, skipped: int,
                 notes: Sequence[str] = ()) -> None:
    """``sweep_report.md``: what was run, the statistics, the plots and the failed runs."""
    failed = [r for r in rows if r.get("exit_status") not in (0, NOT_RUN, STOPPED)]
    not_run = [r for r in rows if r.get("exit_status") in (NOT_RUN, STOPPED)]
    retried = [r for r in rows if int(r.get("attempts") or 1) > 1]
    workers = sorted({str(r["worker"]) for r in rows if r.get("worker")})
    lines = [
        "# Sweep report", "",
        f"Command: `{command}`", "",
        f"{len(rows)} runs: {len(failed)} failed, {len(not_run)} stopped or not run"
        + (f", {skipped} already complete from an earlier invocation" if skipped else "")
        + f". This invocation ran {ran} in {wall_s:.0f} s"
        + (f" ({3600.0 * ran / wall_s:.0f} runs per hour)" if wall_s > 0 and ran else "")
        + f"; {len(workers)} worker(s) ran the sweep's runs. Where: {where}.", "",
        *[f"{n}" for n in notes],
        "## Figures", "",
        f"Each figure is measured from the run's tlog; the end window is the run's last "
        f"{window:g} s.", "",
        "* `final_cross_track_m`: the largest |(e_y, e_z)| over the vehicles at their last "
        "sample;",
        "* `formation_error_m`: the largest along-track formation spread over the end window;",
        "* `formation_speed_m_s`: the formation's mean along-path speed over the end window;",
        "* `loss_ratio`, `real_time_factor`: from the run's summary.json.", "",
        f"A run succeeds when it exits cleanly with every |e| < {SUCCESS_CROSS_TRACK_M:g} m "
        f"and a formation error < {SUCCESS_FORMATION_M:g} m; the success rate counts every "
        "run of a combination (a failed run is a failure). Statistics are over the seeds of "
        "each combination: median [5th, 95th percentile], over the runs that finished.", "",
        "## Statistics per combination", "",
        figure_table(summary, keys), "",
        "The same numbers, one column per statistic: `sweep_summary.csv`; every run: "
        "`sweep.csv`; each run's folder: `runs/<run>/`.", "",
    ]
    if plots:
        lines += ["## Plots", ""] + [f"![{p}]({p})\n" for p in plots]
    if failed or not_run or retried:
        lines += ["## Runs that failed, did not run or were retried", "",
                  table([*failed, *not_run, *retried],
                        ["run", "exit_status", "attempts", "worker", "error"]), ""]
    path.write_text("\n".join(lines) + "\n")

"""The acoustic-channel study of docs/acoustic.md: formation error and delivery ratio against the
inter-vehicle range, TDMA against ALOHA, with the sweep tool.

``python -m gcs_tools.acoustic_study --out DIR [--scenario scenarios/acoustic-physics.yaml]
[--scales 1,20,40,...] [--seeds N] [--jobs J] [--duration S] [--plot docs/img/acoustic-study.png]``

For each scale s the scenario's formation offsets D are multiplied by s (the vehicles' start
along the path by the same, minus the paper's offsets, so every run starts with the same
along-track errors xi_j(0) = -D_xj of the paper and only the spacing changes), and
``python -m gcs_tools.sweep`` runs it with ``--set comms.mac=tdma,aloha`` (and ``--seeds``).
``DIR/study.csv`` gathers every run: scale, the largest inter-vehicle range of the formation
(m), mac, seed, formation_error_m and formation_speed_m_s (the sweep's: largest along-track
spread and mean speed over the last window), delivery_ratio (received over decided, every cause
but blackout, summed over the receivers) and the losses by cause (snr, col, hd, oor); the plot
shows error and delivery ratio against the range, one line per MAC (median over seeds).
"""

from __future__ import annotations

import argparse
import csv
import itertools
import math
import subprocess
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import yaml

from gcs_tools.run.launch import REPO_ROOT

CONVERGED_M = 1.0
"""m: a run whose along-track spread stays under this over the last window converged."""


def scaled(base: dict[str, Any], scale: float) -> dict[str, Any]:
    """The scenario with every offset times ``scale``; starts shifted to keep xi_j(0)."""
    sc = yaml.safe_load(yaml.safe_dump(base))
    for v in sc["vehicles"]:
        dx = float(v["offset"][0])
        v["offset"] = [scale * float(c) for c in v["offset"]]
        start = v.setdefault("start", {})
        start["along"] = float(start.get("along", 0.0)) + (scale - 1.0) * dx
    sc["name"] = f"{base.get('name', 'study')}-x{scale:g}"
    return sc


def max_range(sc: dict[str, Any]) -> float:
    """Largest distance between two vehicles' formation points (offsets), m."""
    pts = [v["offset"] for v in sc["vehicles"]]
    return max((math.dist(a, b) for a, b in itertools.combinations(pts, 2)), default=0.0)


def run_scale(base: dict[str, Any], scale: float, out: Path, args: argparse.Namespace
              ) -> list[dict[str, Any]]:
    sc = scaled(base, scale)
    folder = out / f"x{scale:g}"
    folder.mkdir(parents=True, exist_ok=True)
    src = folder / "scenario.yaml"
    src.write_text(yaml.safe_dump(sc, sort_keys=False))
    cmd = [sys.executable, "-m", "gcs_tools.sweep", str(src), "--set", "comms.mac=tdma,aloha",
           "--jobs", str(args.jobs), "--out", str(folder), "--no-report"]
    if args.seeds:
        cmd += ["--seeds", str(args.seeds)]
    if args.duration:
        cmd += ["--duration", f"{args.duration:g}"]
    if not args.collect:
        subprocess.run(cmd, cwd=REPO_ROOT, check=True, timeout=4 * 3600)
    rows = []
    with (folder / "sweep.csv").open() as f:
        for row in csv.DictReader(f):
            link = link_counts(folder / "runs" / row["run"])
            decided = link["lnk_rx"] + link["lnk_lost"]
            rows.append({"scale": scale, "max_range_m": round(max_range(sc), 1),
                         "mac": row["comms.mac"], "seed": row.get("seed", ""),
                         "status": row.get("exit_status", ""),
                         "formation_error_m": _float(row.get("formation_error_m")),
                         "formation_speed_m_s": _float(row.get("formation_speed_m_s")),
                         "delivery_ratio": link["lnk_rx"] / decided if decided else math.nan,
                         **{name: link[f"lnk_{name}"] for name in CAUSES}})
    return rows


CAUSES = ("snr", "col", "hd", "oor")


def link_counts(run_dir: Path) -> dict[str, float]:
    """Every vehicle's last link counters summed (from the run's tlog: the sweep's runs have
    no report)."""
    import numpy as np

    from gcs_tools.results.analysis import load_tracks
    from scenario.loader import load_scenario

    sc = load_scenario(run_dir / "scenario.yaml")
    total = dict.fromkeys(("lnk_rx", "lnk_lost", *(f"lnk_{c}" for c in CAUSES)), 0.0)
    for track in load_tracks(str(run_dir / "telemetry.tlog"), sc).values():
        for name in total:
            values = track.link.get(name)
            if values is not None and np.isfinite(values).any():
                total[name] += float(values[np.isfinite(values)][-1])
    return total


def _float(text: str | None) -> float:
    try:
        return float(text) if text not in (None, "") else math.nan
    except ValueError:
        return math.nan


def plot(rows: list[dict[str, Any]], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    fig, (ax_err, ax_rx) = plt.subplots(2, 1, figsize=(7, 6.5), sharex=True)
    for mac, style in (("tdma", "o-"), ("aloha", "s--")):
        mine = [r for r in rows if r["mac"] == mac]
        ranges = sorted({r["max_range_m"] for r in mine})
        for ax, key in ((ax_err, "formation_error_m"), (ax_rx, "delivery_ratio")):
            ax.plot([r["max_range_m"] for r in mine], [r[key] for r in mine], style[0],
                    alpha=0.35, color="C0" if mac == "tdma" else "C1")
            med = [float(np.nanmedian([r[key] for r in mine if r["max_range_m"] == x]))
                   for x in ranges]
            ax.plot(ranges, med, style, label=mac.upper(), color="C0" if mac == "tdma" else "C1")
    ax_err.axhline(CONVERGED_M, color="grey", lw=0.8, ls=":")
    ax_err.set_yscale("symlog", linthresh=0.01)
    ax_err.set_ylim(0.0, 50.0)
    ax_err.set_ylabel("along-track spread, last window (m)")
    ax_rx.set_ylabel("delivery ratio")
    ax_rx.set_ylim(-0.02, 1.02)
    ax_rx.set_xlabel("largest inter-vehicle range of the formation (m)")
    ax_err.legend()
    ax_err.set_title("Acoustic channel (scenarios/acoustic-physics.yaml), offsets scaled")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(prog="python -m gcs_tools.acoustic_study",
                                 description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenario", type=Path,
                    default=REPO_ROOT / "scenarios" / "acoustic-physics.yaml",
                    help="base scenario (comms.loss.model acoustic); its offsets are scaled "
                    "[scenarios/acoustic-physics.yaml]")
    ap.add_argument("--scales", default="1,20,40,50,55,60,65,70",
                    help="offset scale factors, comma-separated [1,20,40,50,55,60,65,70]")
    ap.add_argument("--seeds", type=int, default=0, help="seeds per point [scenario's seed]")
    ap.add_argument("--jobs", type=int, default=2, help="runs at once [2]")
    ap.add_argument("--duration", type=float, help="override the scenario's duration, s")
    ap.add_argument("--out", type=Path, required=True, help="output folder")
    ap.add_argument("--plot", type=Path, help="PNG to write [DIR/acoustic-study.png]")
    ap.add_argument("--collect", action="store_true",
                    help="do not run: gather the runs already in DIR and plot them")
    args = ap.parse_args(argv)
    try:
        args.scale_list = [float(s) for s in args.scales.split(",") if s.strip()]
    except ValueError:
        ap.error(f"--scales: expected numbers separated by commas, got {args.scales!r}")
    if not args.scale_list or min(args.scale_list) <= 0:
        ap.error("--scales must be > 0")
    return args


def main(argv: Sequence[str] | None = None) -> int:
    args = parse_args(argv)
    base = yaml.safe_load(args.scenario.read_text())
    rows: list[dict[str, Any]] = []
    for scale in args.scale_list:
        rows += run_scale(base, scale, args.out, args)
    with (args.out / "study.csv").open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    plot(rows, args.plot or args.out / "acoustic-study.png")
    for r in rows:
        print(f"x{r['scale']:g} range {r['max_range_m']:7.1f} m {r['mac']:5s} "
              f"error {r['formation_error_m']:8.3f} m  delivery {r['delivery_ratio']:.3f} "
              f"{'converged' if r['formation_error_m'] < CONVERGED_M else 'NOT converged'}")
    return 0

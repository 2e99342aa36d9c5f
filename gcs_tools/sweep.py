"""Parameter sweeps and Monte-Carlo runs: ``python -m gcs_tools.sweep SCENARIO --set KEY=V1,V2``.

Every combination of the ``--set`` values (a Cartesian product; a single value just overrides
the key), times ``--seeds`` seeds, is one run of ``gcs_tools/mission.py`` with ``--ports
auto`` and its own scenario name (so its own Zenoh fleet name): runs never share a port or a
Zenoh key space, and ``--jobs`` of them go at once (then without the plant's busy wait,
``SITL_SPIN_US=0``, which would take the CPU the other runs need, and unpinned, ``--no-pin``). A
key is a dotted path into the scenario YAML, e.g. ``comms.loss.p``, ``comms.latency``,
``speed``, ``controller.k_u``; a list item by its index (``vehicles.0.start.u``). Setting a
``comms.loss`` field other than ``model`` while the loss model is ``none`` switches it to
``bernoulli``. Seed k (1..N) sets ``comms.seed`` and ``sensors.seed``.

Output in ``--out DIR``: ``runs/<tag>/`` (each run's folder, as mission.py writes it),
``sweep.csv`` (one row per run: the swept values, the seed, the exit status and the figures
below), and ``sweep_<figure>.png`` (the chosen ``--plot`` figure against the first swept key:
every run as a dot, the median over seeds as a line, one line per combination of the other
keys).

Figures, measured from each run's tlog (gcs_tools.analysis), "end" = the run's last
``--window`` s (default 60, at most half the run):

* ``final_cross_track_m``: the largest |(e_y, e_z)| over the vehicles at their last sample;
* ``formation_error_m``: the largest along-track formation spread (max_j - min_j of
  x_j - D_xj) over the end window;
* ``formation_speed_m_s``: the formation's mean along-path speed over the end window;
* ``loss_ratio``, ``real_time_factor``: from the run's summary.json when it has them.
"""

from __future__ import annotations

import argparse
import copy
import csv
import itertools
import json
import math
import os
import re
import subprocess
import sys
import time
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from comms.hil import SPIN_ENV
from gcs_tools.launch import REPO_ROOT

FIGURES = ("final_cross_track_m", "formation_error_m", "formation_speed_m_s", "loss_ratio",
           "real_time_factor")
MISSION = REPO_ROOT / "gcs_tools" / "mission.py"
RUN_TIMEOUT = 3600.0  # wall s for one run
PORT_RETRIES = 2  # re-runs of a run whose process lost its --ports auto port to another one
PORT_TAKEN = "Address already in use"


@dataclass(frozen=True)
class RunSpec:
    """One run of the sweep: its swept values, seed and where it goes."""

    index: int
    values: tuple[tuple[str, Any], ...]
    seed: int | None
    tag: str
    scenario: dict[str, Any] = field(compare=False, hash=False)


def parse_value(text: str) -> Any:
    """A YAML scalar: 0.1 -> float, 3 -> int, true -> bool, none -> 'none'."""
    value = yaml.safe_load(text)
    return text if value is None else value


def parse_set(item: str) -> tuple[str, list[Any]]:
    """``KEY=V1,V2,...`` -> (KEY, [values])."""
    key, sep, values = item.partition("=")
    if not sep or not key or not values:
        raise ValueError(f"--set {item!r}: expected KEY=V1,V2,...")
    return key.strip(), [parse_value(v.strip()) for v in values.split(",")]


def set_key(data: dict[str, Any], key: str, value: Any) -> None:
    """Set the dotted ``key`` in a scenario dict, creating mappings on the way."""
    parts = key.split(".")
    node: Any = data
    for name in parts[:-1]:
        if isinstance(node, list):
            node = node[int(name)]
            continue
        if not isinstance(node.get(name), dict | list):
            node[name] = {}
        node = node[name]
    last = parts[-1]
    if isinstance(node, list):
        node[int(last)] = value
    else:
        node[last] = value
    if parts[:2] == ["comms", "loss"] and last != "model" and len(parts) == 3:
        if node.get("model", "none") == "none":
            node["model"] = "bernoulli"


def _slug(value: Any) -> str:
    return re.sub(r"[^A-Za-z0-9.]+", "_", str(value)).strip("_") or "x"


def plan(base: dict[str, Any], sets: Sequence[tuple[str, list[Any]]],
         seeds: int | None) -> list[RunSpec]:
    """Every combination of the swept values times the seeds (seed None: the scenario's)."""
    keys = [k for k, _ in sets]
    seed_list: list[int | None] = list(range(1, seeds + 1)) if seeds else [None]
    specs = []
    base_name = str(base.get("name", "sweep"))
    for combo in itertools.product(*(v for _, v in sets)):
        for seed in seed_list:
            index = len(specs)
            parts = [f"{k.split('.')[-1]}-{_slug(v)}" for k, v in zip(keys, combo, strict=True)]
            if seed is not None:
                parts.append(f"s{seed}")
            tag = f"{index:03d}-" + "_".join(parts) if parts else f"{index:03d}"
            sc = copy.deepcopy(base)
            for k, v in zip(keys, combo, strict=True):
                set_key(sc, k, v)
            if seed is not None:
                set_key(sc, "comms.seed", seed)
                set_key(sc, "sensors.seed", seed)
            # The name makes the fleet (Zenoh key prefix) of each run its own.
            sc["name"] = _slug(f"{base_name}-{tag}")[:60]
            specs.append(RunSpec(index, tuple(zip(keys, combo, strict=True)), seed, tag, sc))
    return specs


def figures(run_dir: Path, window: float) -> dict[str, float | None]:
    """The figures of one run (module docstring), None where they cannot be computed."""
    from gcs_tools.analysis import formation_error, formation_speed, load_tracks
    from scenario.loader import load_scenario

    out: dict[str, float | None] = dict.fromkeys(FIGURES)
    sc = load_scenario(run_dir / "scenario.yaml")
    tracks = {j: tr for j, tr in load_tracks(str(run_dir / "telemetry.tlog"), sc).items()
              if len(tr.t)}
    if tracks:
        end = min(float(tr.t[-1]) for tr in tracks.values())
        t0 = end - min(window, 0.5 * end)
        out["final_cross_track_m"] = max(float(tr.e_norm[-1]) for tr in tracks.values())
        ts, spread = formation_error(tracks)
        sel = spread[ts >= t0] if len(ts) else spread
        out["formation_error_m"] = float(np.max(sel)) if len(sel) else None
        speed = formation_speed(tracks, t0, end)
        out["formation_speed_m_s"] = speed if math.isfinite(speed) else None
    try:
        summary = json.loads((run_dir / "summary.json").read_text())
    except (OSError, ValueError):
        summary = {}
    out["loss_ratio"] = (summary.get("link") or {}).get("loss_ratio")
    out["real_time_factor"] = (summary.get("wall") or {}).get("real_time_factor")
    return out


def execute(spec: RunSpec, out_dir: Path, extra: Sequence[str], window: float,
            python: str = sys.executable, parallel: bool = False) -> dict[str, Any]:
    """Run one spec with mission.py; its CSV row. ``parallel``: other runs share the machine,
    so no process busy-waits (comms.hil.wait_readable: a spinning plant takes the CPU the
    other runs need) and none is pinned to a CPU (gcs_tools.placement: every run would pin
    its plant to the same one)."""
    env = {**os.environ, "PYTHONPATH": str(REPO_ROOT)}
    if parallel:
        env.setdefault(SPIN_ENV, "0")
        extra = [*extra, "--no-pin"]
    run_dir = out_dir / "runs" / spec.tag
    run_dir.mkdir(parents=True, exist_ok=True)
    src = run_dir.parent / f"{spec.tag}.yaml"
    src.write_text(yaml.safe_dump(spec.scenario, sort_keys=False))
    row: dict[str, Any] = {"run": spec.tag, **dict(spec.values), "seed": spec.seed}
    t0 = time.monotonic()
    for attempt in range(PORT_RETRIES + 1):
        # --ports auto picks free ports before the children bind them: on a busy machine
        # another program can take one in between (the run then fails at start): run again.
        try:
            proc = subprocess.run(
                [python, str(MISSION), str(src), "--out", str(run_dir), "--ports", "auto",
                 "--quiet", *extra], cwd=REPO_ROOT, capture_output=True, text=True,
                timeout=RUN_TIMEOUT, env=env)
        except subprocess.TimeoutExpired:
            row["exit_status"] = "timeout"
            break
        row["exit_status"] = proc.returncode
        if proc.returncode == 0:
            break
        (run_dir / "sweep-error.txt").write_text(proc.stdout + proc.stderr)
        if PORT_TAKEN not in proc.stdout + proc.stderr or attempt == PORT_RETRIES:
            break
    row["attempts"] = attempt + 1
    row["wall_s"] = round(time.monotonic() - t0, 2)
    try:
        row.update(figures(run_dir, window))
    except Exception as e:  # a run that left no usable tlog: its row says so
        row["error"] = f"{type(e).__name__}: {e}"
    return row


def write_csv(rows: list[dict[str, Any]], path: Path) -> None:
    columns: list[str] = []
    for row in rows:
        columns += [k for k in row if k not in columns]
    with open(path, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=columns)
        writer.writeheader()
        for row in rows:
            writer.writerow({k: "" if row.get(k) is None else row[k] for k in columns})


def plot(rows: list[dict[str, Any]], keys: Sequence[str], figure: str, path: Path) -> bool:
    """``figure`` against the first swept key (dots: runs; line: median over seeds)."""
    if not keys:
        return False
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    x_key, others = keys[0], list(keys[1:])
    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    groups: dict[tuple[Any, ...], list[dict[str, Any]]] = {}
    for row in rows:
        groups.setdefault(tuple(row.get(k) for k in others), []).append(row)
    drawn = False
    for group, members in groups.items():
        pts = [(r[x_key], r[figure]) for r in members
               if isinstance(r.get(figure), int | float) and isinstance(r.get(x_key), int | float)]
        if not pts:
            continue
        xs, ys = zip(*pts, strict=True)
        label = ", ".join(f"{k}={v}" for k, v in zip(others, group, strict=True)) or None
        line = ax.plot(sorted(set(xs)), [float(np.median([y for x, y in pts if x == u]))
                                         for u in sorted(set(xs))], marker="o", label=label)[0]
        ax.scatter(xs, ys, s=12, alpha=0.4, color=line.get_color())
        drawn = True
    if not drawn:
        plt.close(fig)
        return False
    ax.set_xlabel(x_key)
    ax.set_ylabel(figure)
    ax.set_title(f"{figure} vs {x_key} ({len(rows)} runs; line: median)")
    ax.grid(True, alpha=0.3)
    if others:
        ax.legend(fontsize="small")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return True


def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(
        prog="python -m gcs_tools.sweep",
        description="Run a scenario over swept parameter values and seeds, in parallel; "
        "write sweep.csv of per-run figures and a plot.")
    ap.add_argument("scenario", type=Path, help="base scenario YAML")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=V1,V2,...",
                    help="scenario key (dotted, e.g. comms.loss.p) and its values (repeatable)")
    ap.add_argument("--seeds", type=int, default=0,
                    help="runs per combination with seeds 1..N (default: the scenario's seed)")
    ap.add_argument("--jobs", type=int, default=max(1, (os.cpu_count() or 2) // 2),
                    help="runs at once (default: cores / 2; each run is N+2 processes)")
    ap.add_argument("--out", type=Path, required=True, help="output folder")
    ap.add_argument("--duration", type=float, help="override the scenario's duration, s")
    ap.add_argument("--window", type=float, default=60.0,
                    help="end window of the formation figures, s (default 60)")
    ap.add_argument("--plot", default="formation_error_m", choices=FIGURES,
                    help="figure to plot against the first swept key")
    ap.add_argument("--no-report", action="store_true",
                    help="pass --no-report to mission.py (no per-run plots: faster)")
    args = ap.parse_args(argv)
    try:
        args.sets = [parse_set(s) for s in args.set]
    except ValueError as e:
        ap.error(str(e))
    if args.jobs < 1 or args.seeds < 0:
        ap.error("--jobs must be >= 1 and --seeds >= 0")
    return args


def main(argv: Sequence[str] | None = None) -> int:
    args = parse_args(argv)
    from comms.config import ConfigError
    from scenario.loader import parse_scenario

    base = yaml.safe_load(args.scenario.read_text()) or {}
    specs = plan(base, args.sets, args.seeds or None)
    for spec in specs:  # every combination must be a valid scenario before anything starts
        try:
            parse_scenario(spec.scenario, f"{args.scenario} [{spec.tag}]")
        except ConfigError as e:
            print(f"sweep: run {spec.tag}: {e}", file=sys.stderr)
            return 2
    args.out.mkdir(parents=True, exist_ok=True)
    extra = ["--duration", f"{args.duration:g}"] if args.duration else []
    if args.no_report:
        extra.append("--no-report")
    print(f"sweep: {len(specs)} runs, {args.jobs} at a time -> {args.out}", flush=True)
    t0 = time.monotonic()
    rows: list[dict[str, Any]] = [{}] * len(specs)
    with ThreadPoolExecutor(max_workers=args.jobs) as pool:
        parallel = args.jobs > 1 and len(specs) > 1
        futures = {pool.submit(execute, s, args.out, extra, args.window, parallel=parallel): s
                   for s in specs}
        for done, fut in enumerate(futures, 1):
            spec = futures[fut]
            rows[spec.index] = fut.result()
            print(f"sweep: [{done}/{len(specs)}] {spec.tag}: exit {rows[spec.index]['exit_status']}"
                  f", {args.plot} = {rows[spec.index].get(args.plot)}", flush=True)
    write_csv(rows, args.out / "sweep.csv")
    keys = [k for k, _ in args.sets]
    png = args.out / f"sweep_{args.plot}.png"
    drew = plot(rows, keys, args.plot, png)
    failed = sum(1 for r in rows if r.get("exit_status") != 0)
    print(f"sweep: done in {time.monotonic() - t0:.1f} s: {args.out / 'sweep.csv'}"
          + (f", {png}" if drew else "") + (f"; {failed} run(s) failed" if failed else ""))
    return 0 if failed == 0 else 1


if __name__ == "__main__":
    sys.exit(main())

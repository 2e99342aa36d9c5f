"""Parameter sweeps and Monte-Carlo runs: ``python -m gcs_tools.sweep SCENARIO --set KEY=V1,V2``.

Every combination of the ``--set`` values (a Cartesian product; a single value just overrides
the key), times ``--seeds`` seeds, is one run of ``gcs_tools/mission.py`` with ``--ports
auto`` and its own scenario name (so its own Zenoh fleet name): runs never share a port or a
Zenoh key space. A key is a dotted path into the scenario YAML, e.g. ``comms.loss.p``,
``comms.latency``, ``speed``, ``controller.k_u``; a list item by its index
(``vehicles.0.start.u``). Setting a ``comms.loss`` field other than ``model`` while the loss
model is ``none`` switches it to ``bernoulli``, and the sweep says so before it starts (and
in ``sweep_report.md``); give ``--set comms.loss.model=...`` to choose another. Seed k (1..N)
sets ``comms.seed`` and ``sensors.seed``.

The runs go to a Dask cluster (``--cluster tcp://HOST:PORT``) or, without it, ``--jobs`` at a
time on this machine (gcs_tools.sweeps.cluster); each runs in a temporary folder of the worker
and its folder comes back into ``--out`` (gcs_tools.sweeps.task). Several runs sharing a
machine run without the busy waits and CPU pinning a lone run uses. Everything is checked
before anything starts: each combination's scenario, ``--seeds``, the end window.

Output in ``--out DIR``: ``runs/<tag>/`` (each run's folder, as mission.py writes it, plus
``sweep-row.json``: its row, which makes the folder complete), ``sweep.csv`` (one row per run:
the swept values, the seed, the exit status, ``attempts`` (more than 1: a worker died with it),
``worker``, ``wall_s`` and the figures below), ``sweep_summary.csv``, the plots and
``sweep_report.md`` (gcs_tools.sweeps.stats). The same command with the same ``--out`` skips
the runs whose folder is complete, so an interrupted sweep finishes where it stopped. On
SIGTERM or Ctrl-C the sweep stops its runs and writes its outputs with the rows it has, the
interrupted runs marked ``stopped``, those not started ``not run`` (exit 143 / 130).

Figures, measured from each run's tlog (gcs_tools.results.analysis), "end" = the run's last
``--window`` s (``auto``: 60 s or half the shortest run, whichever is less; a longer window is
refused, as it would take in the approach). A run whose formation error (below 0.5 m) or any
vehicle's cross-track error (below 1 m) settles only after its end window starts gets no
end-window figures (``formation_error_m``, ``formation_speed_m_s`` empty; ``settle_time_s``,
``window_start_s`` and ``unsettled`` say why; it does not count as a success), and the sweep
says how many such runs there were: the approach is no end value.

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
import hashlib
import itertools
import json
import os
import re
import shlex
import shutil
import signal
import sys
import time
import uuid
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import FrameType
from typing import Any

import yaml

from gcs_tools.results.replay import write_index
from gcs_tools.sweeps import stats
from gcs_tools.sweeps.task import FIGURES, NOT_RUN, STOPPED, figures, unpack

RUN_TIMEOUT = 3600.0  # wall s for one run
WINDOW_MAX = 60.0  # s: the longest end window --window auto picks
ROW_FILE = "sweep-row.json"  # in a run folder: its row; the folder is complete when it ran
COLUMNS = ("run", "seed", "exit_status", "attempts", "worker", "wall_s", *FIGURES,
           "retried_from", "setup_retries", "error")
BAND_PLOTS = ("final_cross_track_m", "formation_error_m", "formation_speed_m_s")
EXIT_SIGNAL = {signal.SIGINT: 130, signal.SIGTERM: 143}

Row = dict[str, Any]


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
            node["model"] = IMPLIED_LOSS_MODEL


IMPLIED_LOSS_MODEL = "bernoulli"


def implied_changes(base: dict[str, Any], sets: Sequence[tuple[str, list[Any]]]) -> list[str]:
    """What :func:`set_key` changes besides the swept keys, in words (printed before the
    sweep starts and kept in sweep_report.md): a ``comms.loss`` field set while the
    scenario's loss model is ``none`` switches the model to bernoulli."""
    keys = [k for k, _ in sets]
    loss = (base.get("comms") or {}).get("loss")
    model = loss.get("model", "none") if isinstance(loss, dict) else "none"
    fields = [k for k in keys if k.startswith("comms.loss.") and k != "comms.loss.model"
              and k.count(".") == 2]
    if not fields or model != "none" or "comms.loss.model" in keys:
        return []
    return [f"{', '.join(fields)}: the scenario's comms.loss.model is none (no loss), which "
            f"has no {', '.join(k.rsplit('.', 1)[1] for k in fields)}; every run sets "
            f"comms.loss.model={IMPLIED_LOSS_MODEL} (give --set comms.loss.model=... to choose "
            "another)"]


def _slug(value: Any) -> str:
    return re.sub(r"[^A-Za-z0-9.]+", "_", str(value)).strip("_") or "x"


def plan(base: dict[str, Any], sets: Sequence[tuple[str, list[Any]]],
         seeds: int | None) -> list[RunSpec]:
    """Every combination of the swept values times the seeds (seed None: the scenario's).
    Raises ValueError for a key that leads nowhere (an index past a list's end)."""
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
                try:
                    set_key(sc, k, v)
                except (IndexError, KeyError, TypeError, ValueError) as e:
                    raise ValueError(f"--set {k}={v}: no such place in the scenario "
                                     f"({type(e).__name__}: {e})") from None
            if seed is not None:
                set_key(sc, "comms.seed", seed)
                set_key(sc, "sensors.seed", seed)
            # The name makes the fleet (Zenoh key prefix) of each run its own.
            sc["name"] = _slug(f"{base_name}-{tag}")[:60]
            specs.append(RunSpec(index, tuple(zip(keys, combo, strict=True)), seed, tag, sc))
    return specs


def _runs(tags: Sequence[str], total: int) -> str:
    if len(tags) == total:
        return f"every run, {total}" if total > 1 else "the run"
    shown = ", ".join(tags[:3]) + (", ..." if len(tags) > 3 else "")
    return f"{len(tags)} of {total} runs: {shown}"


@dataclass
class Checked:
    """What :func:`check` found: the problems (each once), the end window, why that window,
    the CPUs a run takes (its largest fleet + the plant), and each run's resolved scenario
    (every default filled in, a waypoint file read: what travels to the worker)."""

    problems: list[str] = field(default_factory=list)
    scenarios: dict[str, dict[str, Any]] = field(default_factory=dict)
    window: float = WINDOW_MAX
    window_note: str = ""
    cpus_per_run: int = 2
    notes: list[str] = field(default_factory=list)  # for sweep_report.md


def check(specs: Sequence[RunSpec], source: Path, window: str,
          duration: float | None) -> Checked:
    """Validate every run's scenario and the end window before anything starts."""
    from comms.config import ConfigError
    from scenario.loader import parse_scenario
    from scenario.writer import scenario_to_dict

    found: dict[str, list[str]] = {}
    durations: list[float] = []
    out = Checked()
    for spec in specs:
        try:
            sc = parse_scenario(spec.scenario, str(source))
        except ConfigError as e:
            found.setdefault(str(e), []).append(spec.tag)
            continue
        out.scenarios[spec.tag] = scenario_to_dict(sc)
        durations.append(duration or sc.duration)
        out.cpus_per_run = max(out.cpus_per_run, len(sc.ids) + 1)
    out.problems = [f"{msg} ({_runs(tags, len(specs))})" for msg, tags in found.items()]
    if not durations:
        return out
    shortest = min(durations)
    half = 0.5 * shortest
    if window == "auto":
        out.window = min(WINDOW_MAX, half)
        out.window_note = (f"--window auto: the end window is the last {out.window:g} s of each "
                           f"run (at most {WINDOW_MAX:g} s and half the shortest run, "
                           f"{shortest:g} s)")
        return out
    try:
        out.window = float(window)
    except ValueError:
        out.problems.append(f"--window {window!r}: expected a number of seconds or 'auto'")
        return out
    if not out.window > 0:
        out.problems.append(f"--window {window}: must be > 0 s")
    elif out.window > half:
        out.problems.append(
            f"--window {out.window:g} s is longer than half the shortest run ({shortest:g} s): "
            f"the end window would take in the approach transient; use --window {half:g} or "
            "less, or --window auto")
    return out


def fingerprint(scenario: dict[str, Any], mission_args: Sequence[str]) -> str:
    """What makes a run the same run: its (resolved) scenario and mission.py's options."""
    text = json.dumps({"scenario": scenario, "mission_args": list(mission_args)},
                      sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def save_row(run_dir: Path, row: Row, fp: str, window: float) -> None:
    (run_dir / ROW_FILE).write_text(json.dumps({"fingerprint": fp, "window": window,
                                                "row": row}, indent=1, default=str))


def completed(specs: Sequence[RunSpec], out: Path, mission_args: Sequence[str],
              window: float, scenarios: dict[str, dict[str, Any]]) -> dict[str, Row]:
    """tag -> row of each run whose folder in ``out`` is complete: the same run (fingerprint),
    exited cleanly, its tlog there. Its figures are measured again if the window changed."""
    done: dict[str, Row] = {}
    for spec in specs:
        run_dir = out / "runs" / spec.tag
        try:
            saved = json.loads((run_dir / ROW_FILE).read_text())
        except (OSError, ValueError):
            continue
        fp = fingerprint(scenarios[spec.tag], mission_args)
        row = saved.get("row") or {}
        if (saved.get("fingerprint") != fp or row.get("exit_status") != 0
                or not (run_dir / "telemetry.tlog").is_file()):
            continue
        if saved.get("window") != window:
            row.update(figures(run_dir, window))
            save_row(run_dir, row, fp, window)
        done[spec.tag] = row
    return done


def write_csv(rows: Sequence[Row], keys: Sequence[str], path: Path) -> None:
    columns = [COLUMNS[0], *keys, *COLUMNS[1:]]
    for row in rows:
        columns += [k for k in row if k not in columns]
    with open(path, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=columns)
        writer.writeheader()
        for row in rows:
            writer.writerow({k: "" if row.get(k) is None else row[k] for k in columns})


def default_jobs(cores: int | None = None) -> int:
    """Runs at once on this machine: half its cores (a run's lockstep keeps about two busy),
    but at least two: a run's start-up, upload and report use one CPU, which a second run's
    lockstep fills (2 CPUs, four 300 s paper runs: 117 s at 2 jobs against 258 s at 1;
    bench/README.md, "Sweeps")."""
    return max(2, (cores or os.cpu_count() or 2) // 2)


def balanced_jobs(runs: int, cores: int | None = None) -> int:
    """Runs at once when ``--jobs`` is not given: :func:`default_jobs`, or up to half again
    as many when that leaves no last round with CPUs idle. The runs' lockstep is CPU-bound,
    so k runs at once take about max(k, base) / base times as long as one round of base runs
    (measured on 2 CPUs: three 300 s paper runs 41.7 s all at once against 44.9 s as 2 and
    then 1 alone; eight 60 s runs as long at 4 at once as at 2; bench/README.md); of the
    counts that model gives the shortest sweep, the smallest."""
    base = default_jobs(cores)
    if runs <= base:
        return max(1, runs)

    def rounds(jobs: int) -> float:
        whole, rest = divmod(runs, jobs)
        return whole * jobs / base + (max(rest, base) / base if rest else 0.0)

    return min(range(base, base + base // 2 + 1), key=lambda jobs: (rounds(jobs), jobs))


def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(
        prog="python -m gcs_tools.sweep",
        description="Run a scenario over swept parameter values and seeds, in parallel on this "
        "machine or on a Dask cluster; write sweep.csv (a row per run), sweep_summary.csv "
        "(median and 5-95 % percentiles over seeds, success rate), plots and sweep_report.md. "
        "Runs already complete in --out are skipped.")
    ap.add_argument("scenario", type=Path, help="base scenario YAML")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=V1,V2,...",
                    help="scenario key (dotted, e.g. comms.loss.p) and its values (repeatable)")
    ap.add_argument("--seeds", type=int, default=None,
                    help="runs per combination, with seeds 1..N (>= 1; default: one run with "
                    "the scenario's own seed)")
    ap.add_argument("--cluster", metavar="tcp://HOST:PORT",
                    help="run on the Dask cluster of this scheduler (dask scheduler / dask "
                    "worker; docs/sweeps.md); default: this machine")
    ap.add_argument("--jobs", type=int, default=None,
                    help="without --cluster: runs at once (default: cores / 2, at least 2, "
                    "raised by up to half to run the last round whole, e.g. 3 runs at once "
                    "on 2 CPUs; each run is N+2 processes)")
    ap.add_argument("--out", type=Path, required=True,
                    help="output folder (the same one again: complete runs are skipped)")
    ap.add_argument("--rerun", action="store_true",
                    help="run every run again, also those already complete in --out")
    ap.add_argument("--duration", type=float, help="override the scenario's duration, s")
    ap.add_argument("--window", default="auto",
                    help="end window of the formation figures, s, at most half the shortest "
                    "run; 'auto' (default): 60 s or half the shortest run")
    ap.add_argument("--plot", default="formation_error_m", choices=FIGURES,
                    help="figure of the heatmap (two keys swept), besides the band plots")
    ap.add_argument("--no-report", action="store_true",
                    help="pass --no-report to mission.py: no telemetry.csv, summary.json or "
                    "plots per run (faster; the runs' loss_ratio and real_time_factor, which "
                    "come from summary.json, stay empty)")
    ap.add_argument("--no-plots", action="store_true",
                    help="pass --no-plots to mission.py: each run keeps telemetry.csv and "
                    "summary.json (so every figure of sweep.csv) but draws no PNGs (about 2 s "
                    "of CPU less per run); the sweep's own plots are still drawn")
    args = ap.parse_args(argv)
    try:
        args.sets = [parse_set(s) for s in args.set]
    except ValueError as e:
        ap.error(str(e))
    if args.jobs is not None and args.jobs < 1:
        ap.error(f"--jobs {args.jobs}: must be >= 1")
    if args.seeds is not None and args.seeds < 1:
        ap.error(f"--seeds {args.seeds}: must be >= 1 (leave it out for the scenario's seed)")
    if args.duration is not None and not args.duration > 0:
        ap.error(f"--duration {args.duration:g}: must be > 0 s")
    if args.cluster is not None and not re.fullmatch(r"[a-z0-9+]+://\S+", args.cluster):
        ap.error(f"--cluster {args.cluster!r}: expected a scheduler address, tcp://HOST:PORT")
    return args


def _outputs(args: argparse.Namespace, rows: list[Row], keys: list[str], where: str,
             window: Checked, wall_s: float, argv: Sequence[str], ran: int, skipped: int
             ) -> list[str]:
    """sweep.csv, sweep_summary.csv, the plots and sweep_report.md; the plot files."""
    out = args.out
    write_csv(rows, keys, out / "sweep.csv")
    summary = stats.summarize(rows, keys)
    stats.write_summary(summary, out / "sweep_summary.csv")
    plots = []
    for fig in dict.fromkeys((args.plot, *BAND_PLOTS)):
        if stats.band_plot(summary, keys, fig, out / f"sweep_{fig}.png"):
            plots.append(f"sweep_{fig}.png")
    for column, name, limits in ((f"{args.plot}_median", args.plot, None),
                                 ("success_rate", "success_rate", (0.0, 1.0))):
        if stats.heatmap(summary, keys, column, out / f"sweep_{name}_heatmap.png", limits):
            plots.append(f"sweep_{name}_heatmap.png")
    stats.write_report(
        out / "sweep_report.md", command="python -m gcs_tools.sweep " + shlex.join(argv),
        where=where, keys=keys, rows=rows, summary=summary, window=window.window, plots=plots,
        wall_s=wall_s, ran=ran, skipped=skipped,
        notes=[n + "\n" for n in (window.window_note, *window.notes) if n])
    write_index(out)  # index.html: the runs' replay.html (gcs_tools.results.replay)
    return plots


def _execute(args: argparse.Namespace, specs: Sequence[RunSpec], jobs: list[dict[str, Any]],
             rows: dict[str, Row], skipped: int, checked: Checked, mission_args: list[str],
             stop: Callable[[], bool]) -> str:
    """Run ``jobs``, each result's folder unpacked into --out and its row into ``rows``, until
    all are done or ``stop()``; where they ran."""
    from gcs_tools.sweeps.cluster import Progress, Runner

    by_tag = {s.tag: s for s in specs}
    sweep = jobs[0]["sweep"]
    with Runner(args.cluster, args.jobs, checked.cpus_per_run) as runner:
        args.out.mkdir(parents=True, exist_ok=True)
        where = runner.describe()
        print(f"sweep: {len(specs)} runs -> {args.out}"
              + (f" ({skipped} already complete there, skipped)" if skipped else "")
              + f"; on {where}", flush=True)
        progress = Progress(len(specs), skipped, sys.stdout)

        def on_result(job: dict[str, Any], result: dict[str, Any]) -> None:
            spec = by_tag[job["tag"]]
            row = {"run": spec.tag, **dict(spec.values), "seed": spec.seed, **result["row"]}
            starts = runner.attempts(sweep).get(spec.tag, [])
            row["attempts"] = max(1, len(starts))
            if len(starts) > 1:  # the workers that died with it
                row["retried_from"] = " ".join(starts[:-1])
            run_dir = args.out / "runs" / spec.tag
            if result.get("archive"):
                shutil.rmtree(run_dir, ignore_errors=True)
                unpack(result["archive"], run_dir)
                save_row(run_dir, row, fingerprint(checked.scenarios[spec.tag], mission_args),
                         checked.window)
            rows[spec.tag] = row
            note = (f"exit {row.get('exit_status')}, {args.plot} = {row.get(args.plot)}, on "
                    f"{row.get('worker')}"
                    + (f" ({row['attempts']} attempts)" if row["attempts"] > 1 else ""))
            progress.update(spec.tag, row.get("exit_status") == 0, note)

        pending = runner.submit(jobs)
        try:
            runner.wait(pending, on_result, stop)
        finally:
            if pending:
                runner.stop(sweep, pending, on_result)
            progress.close()
    return where


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    args = parse_args(argv)
    from comms.config import ConfigError
    from gcs_tools.sweeps.cluster import ClusterError
    from scenario.loader import read_data

    try:  # the scenario loader's reading: a binary file is a ConfigError naming it too
        base = read_data(args.scenario)
    except ConfigError as e:
        print(f"sweep: {e.in_file(args.scenario)}", file=sys.stderr)
        return 2
    try:
        specs = plan(base, args.sets, args.seeds)
    except ValueError as e:
        print(f"sweep: {e}; nothing started", file=sys.stderr)
        return 2
    changes = implied_changes(base, args.sets)
    for change in changes:
        print(f"sweep: {change}", flush=True)
    checked = check(specs, args.scenario, args.window, args.duration)
    if checked.problems:
        for problem in checked.problems:
            print(f"sweep: {problem}", file=sys.stderr)
        print("sweep: nothing started", file=sys.stderr)
        return 2
    if checked.window_note:
        print(f"sweep: {checked.window_note}", flush=True)
    checked.notes = [*changes]
    mission_args = ["--duration", f"{args.duration:g}"] if args.duration else []
    if args.no_report:
        mission_args.append("--no-report")
    elif args.no_plots:
        mission_args.append("--no-plots")
    keys = [k for k, _ in args.sets]
    done = {} if args.rerun else completed(specs, args.out, mission_args, checked.window,
                                           checked.scenarios)
    todo = [s for s in specs if s.tag not in done]
    rows: dict[str, Row] = {tag: row for tag, row in done.items()}
    sweep = uuid.uuid4().hex[:12]
    if args.jobs is None:
        args.jobs = balanced_jobs(len(todo))
    parallel = (args.cluster is not None or args.jobs > 1) and len(todo) > 1
    jobs = [{"sweep": sweep, "tag": s.tag, "scenario": checked.scenarios[s.tag],
             "extra": mission_args,
             "window": checked.window, "parallel": parallel, "timeout": RUN_TIMEOUT}
            for s in todo]
    stopped: list[int] = []

    def on_signal(signum: int, frame: FrameType | None) -> None:
        stopped.append(signum)

    previous = {s: signal.signal(s, on_signal) for s in EXIT_SIGNAL}
    t0 = time.monotonic()
    where = "-"
    try:
        if todo:
            where = _execute(args, specs, jobs, rows, len(done), checked, mission_args,
                             lambda: bool(stopped))
        else:
            print(f"sweep: all {len(specs)} runs already complete in {args.out}", flush=True)
    except ClusterError as e:
        print(f"sweep: {e}", file=sys.stderr)
        if not rows:
            return 2
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    ordered = [rows.get(s.tag) or {"run": s.tag, **dict(s.values), "seed": s.seed,
                                   "exit_status": NOT_RUN} for s in specs]
    ran = sum(1 for tag, r in rows.items()
              if tag not in done and r.get("exit_status") not in (NOT_RUN, STOPPED))
    unsettled = [r["run"] for r in ordered if r.get("unsettled")]
    if unsettled:
        checked.notes.append(
            f"{len(unsettled)} of {len(ordered)} run(s) had not settled when the end window "
            f"({checked.window:g} s) starts ({_runs(unsettled, len(ordered))}): their "
            "formation_error_m and formation_speed_m_s are left empty (sweep.csv's "
            "`unsettled`, `settle_time_s`); a longer --duration gives them")
        print(f"sweep: {checked.notes[-1]}", file=sys.stderr, flush=True)
    plots = _outputs(args, ordered, keys, where, checked, time.monotonic() - t0, argv, ran,
                     len(done))
    failed = sum(1 for r in ordered if r.get("exit_status") not in (0, NOT_RUN, STOPPED))
    not_run = sum(1 for r in ordered if r.get("exit_status") in (NOT_RUN, STOPPED))
    print(f"sweep: done in {time.monotonic() - t0:.1f} s: {args.out / 'sweep.csv'}, "
          f"sweep_summary.csv, sweep_report.md, {len(plots)} plot(s)"
          + (f"; {failed} run(s) failed" if failed else "")
          + (f"; {not_run} stopped or not run" if not_run else ""), flush=True)
    if stopped:
        return EXIT_SIGNAL[signal.Signals(stopped[0])]
    return 0 if failed == 0 and not_run == 0 else 1

"""``python -m bench`` (``make bench``): how fast the SITL runs, as one JSON object.

Cases (each run ``--repeat`` times; the figures are medians over the runs, peak memory the
maximum):

* ``paper``: scenarios/paper-fig3.4.yaml, 300 s simulated, the full SITL as a user runs it:
  ``gcs_tools/mission.py --ports auto`` (plant, three autopilots, Zenoh, lockstep, the GCS
  recording the tlog, then its report).
* ``inprocess``: the same scenario's closed loop in one process (bench.inprocess: same
  World, same Vehicle code, no sockets, no telemetry), the floor of the SITL's overhead;
  ``paper_over_inprocess`` = paper wall / inprocess wall.
* ``transport``: the paper's plant in lockstep with three stand-in autopilots that answer every
  state at once with a fixed command (bench.echo_autopilot: same sockets, codec and waits, no
  laws, no Zenoh, no telemetry, no GCS): the ceiling the lockstep's MAVLink transport puts on
  the SITL's real-time factor on this machine.
* ``transport-udp`` (not in the default set): ``transport`` over the plant's UDP ports instead of
  the local Unix link gcs_tools launches autopilots with (comms.plant_link).
* ``cost``: the CPU of a paper run, every process summed, as ``fixed_cpu_s`` (start-up, upload,
  arming, report) and ``cpu_per_vehicle_step_ms``: the line through a 5 s and a 60 s run; the
  same per process kind in ``fixed_cpu_s_by_kind`` and ``cpu_per_vehicle_step_ms_by_kind``.
* ``sweep``: ``python -m gcs_tools.sweep`` of the paper over 3 seeds, ``--jobs`` as the sweep
  picks it: ``runs_per_hour``.
* ``scale``: a generated formation (bench.scenarios: rows of five, ring of links) of N = 3, 10,
  30 vehicles in the full SITL, ``--scale-duration`` s simulated (keys ``scale-n3`` ...).
* ``paper-nopin``: ``paper`` with ``mission.py --no-pin`` (the processes not pinned to CPUs,
  gcs_tools.placement); ``pinned_speedup`` = paper-nopin wall / paper wall.
* ``paper-ins`` (not in the default set): ``paper`` with ``navigation: ins`` and the
  navigation-grade preset; ``ins_over_ideal`` = its wall / paper's.
* ``paper-spin`` and ``paper-nospin`` (not in the default set): ``paper`` with
  ``SITL_SPIN_US=1000`` (every process busy-waits up to 1 ms, comms.busy_wait) and
  with ``SITL_SPIN_US=0`` (none does; by default the plant up to 1 ms, the autopilots as
  gcs_tools.placement sets them: 0 beside the plant, 1 ms elsewhere in a small fleet).
* ``realtime``: N = 30 in real-time mode (``--realtime``, 100 Hz) for ``--rt-duration`` s:
  fraction of vehicle-cycles whose answer missed its period, and the lateness of the cycle
  starts against their schedule (jitter).
* ``codec``: microseconds per sensor datagram encoded and decoded by the plant link's codec
  (comms.hil) and by pymavlink's generic packer and parser (bench.codec): why the codec exists.

Per run: ``wall_s`` is the plant's simulation phase (clock started to duration reached; the
real-time factor is simulated s / wall_s), ``total_wall_s`` the whole command (start-up,
upload, arming, the report); ``vehicle_steps_per_s`` = N * steps / wall_s; ``cycle_*_us``
lockstep: state sent to every answer in and the step integrated (real time: state sent to the
last answer); ``rss_mb``: peak resident set per process kind (VmHWM from /proc, sampled every
0.2 s, see bench.procmon), ``cpu_s``: CPU time per kind (sum over its processes). The plant
reports its own timing in a ``stats {json}`` line of plant.log.

``--baseline DIR`` (another checkout, e.g. ``git worktree add /tmp/base 972d8d2``) runs every
case with that tree's code too, the two trees taking turns run by run, under the same harness:
``baseline`` holds its figures, ``versus_baseline`` each figure before, after and after/before.

Both trees are byte-compiled first (:func:`byte_compile`): a tree without .pyc files would pay
compiling its sources in every process it starts, which is not the code's cost.

A benchmark, not a test: a run that fails is reported with its error and the rest goes on;
the exit status is 0.
"""

from __future__ import annotations

import argparse
import datetime
import json
import math
import os
import platform
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import yaml

from bench.codec import codec_timing
from bench.procmon import ProcessMonitor
from bench.scenarios import formation
from comms.busy_wait import SPIN_ENV
from gcs_tools.run.ports import PortAllocator
from gcs_tools.run.processes import Terminated, popen, sigterm_raises, stop_tree
from gcs_tools.sweeps.task import PORT_TAKEN, SETUP_RETRIES

ROOT = Path(__file__).resolve().parent.parent
PAPER = ROOT / "scenarios" / "paper-fig3.4.yaml"
MISSION = ROOT / "gcs_tools" / "mission.py"
RUN_TIMEOUT = 900.0  # wall s for one run before it is stopped
HOLD_TIMEOUT = 60.0  # wall s the transport case's plant waits for its stand-ins to arm
COST_LONG = 60.0  # simulated s of the cost case's long run (its short one: a twelfth)
SWEEP_SEEDS = 3  # runs of the sweep case
# ``paper-ins`` (not in the default set): the paper's scenario with its vehicles navigating on
# navigation-grade sensors (the DVL 50 m over a seabed at 100 m); ``ins_over_ideal`` = its
# wall_s / paper's.
PAPER_INS: dict[str, Any] = {"name": "paper-ins", "navigation": "ins", "seabed": {"depth": 100.0},
                             "sensors": {"preset": "navigation-grade"}}
# ``paper`` with another busy wait (SITL_SPIN_US, microseconds) or without CPU pinning:
# (environment, extra mission.py arguments).
PAPER_VARIANTS: dict[str, tuple[dict[str, str], list[str]]] = {
    "paper-spin": ({SPIN_ENV: "1000"}, []),
    "paper-nospin": ({SPIN_ENV: "0"}, []),
    "paper-nopin": ({}, ["--no-pin"]),
}


def machine() -> dict[str, Any]:
    model = None
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {
        "date": datetime.datetime.now().astimezone().isoformat(timespec="seconds"),
        "cores": os.cpu_count(),
        "cpu": model,
        "python": platform.python_version(),
        "system": f"{platform.system()} {platform.release()} {platform.machine()}",
        "load_avg_at_start": [round(x, 2) for x in os.getloadavg()],
    }


def plant_stats(run_dir: Path) -> dict[str, Any] | None:
    """The plant's ``stats {json}`` log line (plant_sim.server.PlantServer.stats)."""
    try:
        lines = (run_dir / "plant.log").read_text().splitlines()
    except OSError:
        return None
    for line in reversed(lines):
        _, sep, payload = line.partition(" stats ")
        if sep and payload.startswith("{"):
            return json.loads(payload)
    return None


def lockstep_figures(stats: dict[str, Any]) -> dict[str, Any]:
    """The timing figures of a run from the plant's stats line."""
    wall = stats["wall_s"]
    return {
        "wall_s": wall,
        "realtime_factor": stats["realtime_factor"],
        "vehicle_steps_per_s": stats["vehicles"] * stats["steps"] / wall if wall > 0 else None,
        "cycle_median_us": stats["cycle_median_us"],
        "cycle_p99_us": stats["cycle_p99_us"],
    }


def _monitored(argv: list[str], cwd: Path, log: Path,
               env_extra: dict[str, str] | None = None) -> tuple[int, float, dict[str, Any]]:
    """Run ``argv`` in the code tree ``cwd``, sampling its process tree; (exit status, wall s,
    per-kind figures)."""
    env = {**os.environ, "PYTHONPATH": str(cwd), **(env_extra or {})}
    t0 = time.monotonic()
    with open(log, "w") as out, open(log.with_suffix(".err"), "w") as err:
        # Its own session (so stop_tree reaches its whole tree), dying with the bench.
        proc = popen(argv, cwd=cwd, stdout=out, stderr=err, env=env, start_new_session=True)
        mon = ProcessMonitor(proc.pid).start()
        try:
            code = proc.wait(timeout=RUN_TIMEOUT)
        except subprocess.TimeoutExpired:
            proc.send_signal(2)
            try:
                code = proc.wait(timeout=60)
            except subprocess.TimeoutExpired:
                stop_tree(proc)
                code = proc.returncode if proc.returncode is not None else -9
        finally:
            mon.stop()
            if proc.poll() is None:  # a signal to the bench (Terminated, Ctrl-C)
                stop_tree(proc)
    return code, time.monotonic() - t0, mon.by_kind()


def sitl_run(scenario: Path, work: Path, extra: list[str] = (),
             env: dict[str, str] | None = None, root: Path = ROOT) -> dict[str, Any]:
    """One mission.py run of the code tree ``root``; the plant's stats and the per-kind memory
    and CPU. A run whose process lost its ``--ports auto`` port to another program before
    binding it is run again (gcs_tools.sweep_task.SETUP_RETRIES times)."""
    out = work / "run"
    for _ in range(SETUP_RETRIES + 1):
        code, total, kinds = _monitored(
            [sys.executable, str(root / MISSION.relative_to(ROOT)), str(scenario), "--out",
             str(out), "--ports", "auto", "--quiet", *extra], root, work / "mission.out", env)
        tail = (work / "mission.err").read_text()[-600:]
        if code == 0 or PORT_TAKEN not in tail:
            break
    stats = plant_stats(out)
    if code != 0 or stats is None:
        return {"error": f"mission.py exited {code}: {tail}"}
    return {
        **lockstep_figures(stats),
        "total_wall_s": total,
        "missed_fraction": stats["missed_fraction"],
        "lateness_median_us": stats["lateness_median_us"],
        "lateness_p99_us": stats["lateness_p99_us"],
        "lateness_max_us": stats["lateness_max_us"],
        "rss_mb": {k: v["peak_rss_mb"] for k, v in kinds.items()},
        "cpu_s": {k: v["cpu_s"] for k, v in kinds.items()},
        "processes": {k: v["count"] for k, v in kinds.items()},
    }


def transport_run(scenario: Path, work: Path, extra: list[str] = (),
                  link: str | None = None, root: Path = ROOT) -> dict[str, Any]:
    """The plant of ``scenario`` driven by bench.echo_autopilot stand-ins (one per vehicle),
    over the stand-ins' default plant link or ``link`` (comms.plant_link)."""
    n = len(yaml.safe_load(scenario.read_text())["vehicles"])
    ports = PortAllocator()
    plant_ports = {j: ports.udp() for j in range(1, n + 1)}
    env = {**os.environ, "PYTHONPATH": str(root)}
    argv = [sys.executable, "-m", "plant_sim", "--scenario", str(scenario),
            "--hold-timeout", f"{HOLD_TIMEOUT:g}", *extra]
    if (root / "plant_sim" / "medium_link.py").exists():  # a tree with the medium: no Zenoh here
        argv.append("--no-medium")
    for j, port in plant_ports.items():
        argv += ["--port", f"{j}={port}"]
    with open(work / "plant.log", "w") as log:
        procs = [popen(argv, cwd=root, stdout=log, stderr=subprocess.STDOUT, env=env,
                       start_new_session=True)]
        try:
            # The stand-ins wait for the plant (however slow its start), not the reverse.
            procs += [popen([sys.executable, "-m", "bench.echo_autopilot", "--sysid", str(j),
                             "--plant-port", str(port), "--idle", "1",
                             *(["--plant-link", link] if link else [])],
                            cwd=root, env=env, start_new_session=True)
                      for j, port in plant_ports.items()]
            try:
                code = procs[0].wait(timeout=RUN_TIMEOUT)
            except subprocess.TimeoutExpired:
                code = -1
        finally:
            for proc in procs:
                stop_tree(proc, 30.0)
    stats = plant_stats(work)
    if code != 0 or stats is None:
        return {"error": f"plant exited {code}: {(work / 'plant.log').read_text()[-600:]}"}
    return lockstep_figures(stats)


def inprocess_run(scenario: Path, work: Path, root: Path = ROOT) -> dict[str, Any]:
    code, total, kinds = _monitored(
        [sys.executable, "-m", "bench.inprocess", str(scenario)], root, work / "out.json")
    if code != 0:
        return {"error": f"bench.inprocess exited {code}"}
    res = json.loads((work / "out.json").read_text())
    return {
        "wall_s": res["wall_s"],
        "total_wall_s": total,
        "realtime_factor": res["realtime_factor"],
        "vehicle_steps_per_s": res["vehicle_steps_per_wall_s"],
        "cycle_median_us": res["cycle_median_us"],
        "cycle_p99_us": res["cycle_p99_us"],
        "rss_mb": {"inprocess": kinds.get("inprocess", kinds["gcs"])["peak_rss_mb"]},
    }


def summarize(runs: list[dict[str, Any]]) -> dict[str, Any]:
    """Medians of the numeric figures over the successful runs; peak RSS: the maximum."""
    ok = [r for r in runs if "error" not in r]
    out: dict[str, Any] = {"runs": len(runs), "failed": len(runs) - len(ok)}
    if not ok:
        out["errors"] = [r["error"] for r in runs]
        return out
    for key, value in ok[0].items():
        if isinstance(value, dict):
            agg = {}
            for k in value:
                vals = [r[key][k] for r in ok if r[key].get(k) is not None]
                if not vals:
                    agg[k] = None
                elif key == "rss_mb":
                    agg[k] = max(vals)
                else:
                    agg[k] = round(statistics.median(vals), 3)
            out[key] = agg
        elif isinstance(value, int | float) or value is None:
            vals = [r[key] for r in ok if r.get(key) is not None]
            out[key] = round(statistics.median(vals), 6 if "fraction" in key else 3) \
                if vals else None
    out["wall_s_all"] = [round(r["wall_s"], 3) for r in ok]
    if out["failed"]:
        out["errors"] = [r["error"] for r in runs if "error" in r]
    return out


def repeat(n: int, fn, *args: Any) -> dict[str, Any]:
    runs = []
    for _ in range(n):
        with tempfile.TemporaryDirectory(prefix="auv-bench-") as tmp:
            try:
                runs.append(fn(*args, Path(tmp)))
            except Terminated:
                raise
            except Exception as e:  # a benchmark reports, it does not fail
                runs.append({"error": f"{type(e).__name__}: {e}"})
    return summarize(runs)


def alternate(n: int, fn, baseline: Path | None) -> tuple[dict[str, Any], dict[str, Any] | None]:
    """``fn(root, work)`` ``n`` times on this tree, and with ``baseline`` (another checkout)
    also ``n`` times there, baseline and this tree taking turns: (this, baseline) summaries."""
    if baseline is None:
        return repeat(n, fn, ROOT), None
    this, base = [], []
    for _ in range(n):
        base.append(repeat(1, fn, baseline))
        this.append(repeat(1, fn, ROOT))
    return _merge(this), _merge(base)


def _merge(singles: list[dict[str, Any]]) -> dict[str, Any]:
    """One summary of single-run summaries (as :func:`summarize` over the runs)."""
    runs = []
    for one in singles:
        if one.get("failed"):
            runs += [{"error": e} for e in one.get("errors", ["failed"])]
        else:
            runs.append({k: v for k, v in one.items()
                         if k not in ("runs", "failed", "wall_s_all")})
    return summarize(runs)


def cost_run(scenario: Path, work: Path, root: Path, short: float, long: float
             ) -> dict[str, Any]:
    """The CPU of a run, all its processes summed, split into a fixed part (start-up, upload,
    arming, report) and a part per vehicle-step: two runs of ``short`` and ``long`` simulated
    s, the line through them."""
    figures = []
    for duration in (short, long):
        sub = work / f"d{duration:g}"
        sub.mkdir()
        res = sitl_run(scenario, sub, ["--duration", f"{duration:g}"], root=root)
        if "error" in res:
            return res
        figures.append(res)
    steps = [r["vehicle_steps_per_s"] * r["wall_s"] for r in figures]  # N x control steps

    def line(short: float, long: float) -> tuple[float, float]:  # (fixed CPU-s, CPU-s a step)
        per_step = (long - short) / (steps[1] - steps[0])
        return short - per_step * steps[0], per_step

    cpu = [sum(v for v in r["cpu_s"].values() if v is not None) for r in figures]
    fixed, per_step = line(cpu[0], cpu[1])
    kinds = {k: line(v, figures[1]["cpu_s"].get(k) or 0.0)
             for k, v in figures[0]["cpu_s"].items() if v is not None}
    return {"wall_s": figures[1]["wall_s"], "cpu_s_short": cpu[0], "cpu_s_long": cpu[1],
            "fixed_cpu_s": fixed, "cpu_per_vehicle_step_ms": per_step * 1e3,
            # the same line per process kind: where the fixed and the per-step CPU go
            "fixed_cpu_s_by_kind": {k: f for k, (f, _) in kinds.items()},
            "cpu_per_vehicle_step_ms_by_kind": {k: p * 1e3 for k, (_, p) in kinds.items()}}


def sweep_run(scenario: Path, work: Path, root: Path = ROOT, seeds: int = SWEEP_SEEDS,
              duration: float | None = None) -> dict[str, Any]:
    """``python -m gcs_tools.sweep`` of ``scenario`` over ``seeds`` seeds, ``--jobs`` as the
    sweep picks it: runs per wall hour."""
    argv = [sys.executable, "-m", "gcs_tools.sweep", str(scenario), "--seeds", str(seeds),
            "--out", str(work / "sweep")]
    if duration is not None:
        argv += ["--duration", f"{duration:g}"]
    code, total, kinds = _monitored(argv, root, work / "sweep.out")
    if code != 0:
        return {"error": f"sweep exited {code}: {(work / 'sweep.err').read_text()[-600:]}"}
    return {"wall_s": total, "runs_per_hour": seeds * 3600.0 / total,
            "cpu_s": {k: v["cpu_s"] for k, v in kinds.items()}}


def _scenario_file(data: dict[str, Any], folder: Path) -> Path:
    path = folder / f"{data['name']}.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(prog="python -m bench", description=__doc__.split("\n")[0])
    ap.add_argument("--cases",
                    default="paper,paper-nopin,inprocess,transport,cost,sweep,scale,realtime,"
                    "codec",
                    help="comma-separated cases to run (default all)")
    ap.add_argument("--repeat", type=int, default=3, help="runs per case (default 3)")
    ap.add_argument("--scale", default="3,10,30", help="N of the scale case (default 3,10,30)")
    ap.add_argument("--scale-duration", type=float, default=30.0,
                    help="simulated s per scale run (default 30)")
    ap.add_argument("--rt-vehicles", type=int, default=30)
    ap.add_argument("--rt-duration", type=float, default=20.0,
                    help="simulated (= wall) s per real-time run (default 20)")
    ap.add_argument("--paper-duration", type=float, metavar="S",
                    help="simulated s of the paper, paper-nopin, inprocess and transport "
                    "cases (default the scenario's 300 s, 60 with --quick)")
    ap.add_argument("--quick", action="store_true",
                    help="1 run per case, 60 s paper mission, 10 s scale/real-time runs")
    ap.add_argument("--baseline", type=Path, metavar="DIR",
                    help="another checkout of the project (e.g. `git worktree add /tmp/base "
                    "972d8d2`): every case is run there too, the two taking turns, and "
                    "versus_baseline gives each figure before, after and their ratio")
    ap.add_argument("--out", type=Path, default=ROOT / "bench.json",
                    help="where to write the JSON too (default bench.json)")
    args = ap.parse_args(argv)
    if args.quick:
        args.repeat, args.scale_duration, args.rt_duration = 1, 10.0, 10.0
        if args.paper_duration is None:
            args.paper_duration = 60.0
    if args.paper_duration is not None and not (math.isfinite(args.paper_duration)
                                                and args.paper_duration > 0.0):
        ap.error(f"--paper-duration must be a number of seconds > 0, got {args.paper_duration:g}")
    return args


def main(argv: list[str] | None = None) -> int:
    """Run the cases; on SIGINT/SIGTERM stop the run in progress and every process it
    started, and exit 130/143 without a result."""
    args = parse_args(argv)
    try:
        with sigterm_raises():
            return _bench(args)
    except KeyboardInterrupt:
        print("bench: interrupted; every process it started is stopped", file=sys.stderr)
        return 130
    except Terminated:
        print("bench: terminated; every process it started is stopped", file=sys.stderr)
        return 143


def _case_runs(case: str, args: argparse.Namespace, folder: Path
               ) -> list[tuple[str, Any, dict[str, Any]]]:
    """The runs of ``case``: (key in the result, ``fn(root, work)``, figures to add)."""
    paper_s = args.paper_duration or float(yaml.safe_load(PAPER.read_text())["duration"])
    paper_extra = [] if args.paper_duration is None else ["--duration", f"{paper_s:g}"]
    paper_meta = {"vehicles": 3, "sim_s": paper_s}
    if case == "paper" or case in PAPER_VARIANTS:
        env, extra = PAPER_VARIANTS.get(case, ({}, []))
        meta = {**paper_meta, **({"variant": {"env": env, "args": extra}} if env or extra
                                 else {})}
        return [(case, lambda r, w, e=env, x=paper_extra + extra:
                 sitl_run(PAPER, w, x, e or None, r), meta)]
    if case == "paper-ins":  # the paper with navigation: ins (docs/navigation.md)
        data = yaml.safe_load(PAPER.read_text())
        data.update(PAPER_INS)
        src = _scenario_file(data, folder)
        return [(case, lambda r, w: sitl_run(src, w, paper_extra, root=r), paper_meta)]
    if case == "inprocess":
        src = PAPER
        if args.paper_duration is not None:
            data = yaml.safe_load(PAPER.read_text())
            data["duration"] = paper_s
            src = _scenario_file(data, folder)
        return [(case, lambda r, w: inprocess_run(src, w, r), {})]
    if case in ("transport", "transport-udp"):  # over the stand-ins' default link, or UDP
        link = "udp" if case == "transport-udp" else None
        return [(case, lambda r, w: transport_run(PAPER, w, paper_extra, link, r), paper_meta)]
    if case == "scale":
        runs = []
        for n in (int(x) for x in args.scale.split(",")):
            sc = _scenario_file(formation(n, args.scale_duration), folder)
            runs.append((f"scale-n{n}", lambda r, w, s=sc: sitl_run(s, w, root=r),
                         {"vehicles": n}))
        return runs
    if case == "realtime":
        sc = _scenario_file(formation(args.rt_vehicles, args.rt_duration, "bench-rt"), folder)
        return [(case, lambda r, w: sitl_run(sc, w, ["--realtime"], root=r),
                 {"vehicles": args.rt_vehicles})]
    if case == "cost":  # 5 and 60 simulated s, or a twelfth of and the shorter paper run
        long = min(COST_LONG, paper_s)
        return [(case, lambda r, w: cost_run(PAPER, w, r, long / 12.0, long),
                 {"vehicles": 3, "sim_s": [long / 12.0, long]})]
    if case == "sweep":
        return [(case, lambda r, w: sweep_run(PAPER, w, r, duration=args.paper_duration),
                 {"seeds": SWEEP_SEEDS, "sim_s": paper_s})]
    return []


PACKAGES = ("geometry", "laws", "comms", "scenario", "plant_sim", "autopilot", "gcs_tools",
            "bench")


def byte_compile(tree: Path) -> bool:
    """Byte-compile a code tree's packages before it is measured: with PYTHONDONTWRITEBYTECODE
    set (as on many CI images and this project's machine) every process of a run would compile
    the sources it imports again, a tenth of a second of CPU per autopilot, and a baseline tree
    fresh from ``git worktree add`` has no .pyc at all. True if compileall succeeded."""
    folders = [str(tree / p) for p in PACKAGES if (tree / p).is_dir()]
    done = subprocess.run([sys.executable, "-m", "compileall", "-q", *folders], cwd=tree,
                          capture_output=True, timeout=300)
    return done.returncode == 0


def _bench(args: argparse.Namespace) -> int:
    cases = [c.strip() for c in args.cases.split(",") if c.strip()]
    for tree in (ROOT, args.baseline):
        if tree is not None and not byte_compile(tree):
            print(f"bench: could not byte-compile {tree}: its start-up CPU includes compiling",
                  file=sys.stderr)
    result: dict[str, Any] = {"machine": machine(), "repeat": args.repeat, "cases": {}}
    base: dict[str, Any] = {}
    if args.baseline is not None:
        result["baseline"] = {"tree": str(args.baseline), "commit": _commit(args.baseline),
                              "cases": base}
    result["commit"] = _commit(ROOT)
    folder = Path(tempfile.mkdtemp(prefix="auv-bench-scenarios-"))
    try:
        for case in cases:
            t0 = time.monotonic()
            print(f"bench: {case} ...", file=sys.stderr, flush=True)
            if case == "codec":
                result["cases"][case] = {**codec_timing(),
                                         "case_wall_s": round(time.monotonic() - t0, 1)}
                continue
            runs = _case_runs(case, args, folder)
            if not runs:
                result["cases"][case] = {"error": f"unknown case {case!r}"}
            for key, fn, meta in runs:
                this, other = alternate(args.repeat, fn, args.baseline)
                result["cases"][key] = {**this, **meta}
                if other is not None:
                    base[key] = {**other, **meta}
            if case in result["cases"]:
                result["cases"][case]["case_wall_s"] = round(time.monotonic() - t0, 1)
        _ratios(result["cases"], result)
        if base:
            _ratios(base, result["baseline"])
            result["versus_baseline"] = _versus(result["cases"], base)
    finally:
        shutil.rmtree(folder, ignore_errors=True)
    text = json.dumps(result, indent=1)
    print(text)
    try:
        args.out.write_text(text + "\n")
    except OSError as e:
        print(f"bench: cannot write {args.out}: {e}", file=sys.stderr)
    return 0


def _ratios(cases: dict[str, Any], into: dict[str, Any]) -> None:
    """The ratios between cases (module docstring) into ``into``."""
    def wall(case: str) -> float | None:
        return cases.get(case, {}).get("wall_s")

    for name, num, den in (("paper_over_inprocess", "paper", "inprocess"),
                           ("ins_over_ideal", "paper-ins", "paper"),
                           ("pinned_speedup", "paper-nopin", "paper")):
        if wall(num) and wall(den):
            into[name] = round(wall(num) / wall(den), 2)


_VERSUS = ("wall_s", "vehicle_steps_per_s", "cycle_median_us", "missed_fraction",
           "fixed_cpu_s", "cpu_per_vehicle_step_ms", "runs_per_hour")


def _versus(this: dict[str, Any], base: dict[str, Any]) -> dict[str, Any]:
    """Per case and figure: (baseline, this, this / baseline)."""
    out: dict[str, Any] = {}
    for key, b in base.items():
        t = this.get(key, {})
        row = {}
        for fig in _VERSUS:
            if isinstance(b.get(fig), int | float) and isinstance(t.get(fig), int | float):
                row[fig] = [b[fig], t[fig], round(t[fig] / b[fig], 3) if b[fig] else None]
        cpu_b, cpu_t = b.get("cpu_s"), t.get("cpu_s")
        if isinstance(cpu_b, dict) and isinstance(cpu_t, dict):
            sb = sum(v for v in cpu_b.values() if v)
            st = sum(v for v in cpu_t.values() if v)
            row["cpu_s_all"] = [round(sb, 2), round(st, 2), round(st / sb, 3) if sb else None]
        out[key] = row
    return out


def _commit(tree: Path) -> str | None:
    try:
        out = subprocess.run(["git", "-C", str(tree), "rev-parse", "--short", "HEAD"],
                             capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.TimeoutExpired):
        return None
    return out.stdout.strip() or None


if __name__ == "__main__":
    sys.exit(main())

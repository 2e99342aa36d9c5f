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
* ``scale``: a generated formation (bench.scenarios: rows of five, ring of links) of N = 3, 10,
  30 vehicles in the full SITL, ``--scale-duration`` s simulated.
* ``paper-nopin``: ``paper`` with ``mission.py --no-pin`` (the processes not pinned to CPUs,
  gcs_tools.placement); ``pinned_speedup`` = paper-nopin wall / paper wall.
* ``paper-ins`` (not in the default set): ``paper`` with ``navigation: ins`` and the
  navigation-grade preset; ``ins_over_ideal`` = its wall / paper's.
* ``paper-spin`` and ``paper-nospin`` (not in the default set): ``paper`` with
  ``SITL_SPIN_US=1000`` (every process busy-waits up to 1 ms, comms.hil.wait_readable) and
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
from comms.hil import SPIN_ENV
from gcs_tools.run.ports import PortAllocator
from gcs_tools.run.processes import Terminated, popen, sigterm_raises, stop_tree
from gcs_tools.sweeps.task import PORT_TAKEN, SETUP_RETRIES

ROOT = Path(__file__).resolve().parent.parent
PAPER = ROOT / "scenarios" / "paper-fig3.4.yaml"
MISSION = ROOT / "gcs_tools" / "mission.py"
RUN_TIMEOUT = 900.0  # wall s for one run before it is stopped
HOLD_TIMEOUT = 60.0  # wall s the transport case's plant waits for its stand-ins to arm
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
    """Run ``argv``, sampling its process tree; (exit status, wall s, per-kind figures)."""
    env = {**os.environ, "PYTHONPATH": str(ROOT), **(env_extra or {})}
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
             env: dict[str, str] | None = None) -> dict[str, Any]:
    """One mission.py run; the plant's stats and the per-kind memory and CPU. A run whose
    process lost its ``--ports auto`` port to another program before binding it is run again
    (gcs_tools.sweep_task.SETUP_RETRIES times)."""
    out = work / "run"
    for _ in range(SETUP_RETRIES + 1):
        code, total, kinds = _monitored(
            [sys.executable, str(MISSION), str(scenario), "--out", str(out), "--ports", "auto",
             "--quiet", *extra], ROOT, work / "mission.out", env)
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


def transport_run(scenario: Path, work: Path, extra: list[str] = ()) -> dict[str, Any]:
    """The plant of ``scenario`` driven by bench.echo_autopilot stand-ins (one per vehicle)."""
    n = len(yaml.safe_load(scenario.read_text())["vehicles"])
    ports = PortAllocator()
    plant_ports = {j: ports.udp() for j in range(1, n + 1)}
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    argv = [sys.executable, "-m", "plant_sim", "--scenario", str(scenario),
            "--hold-timeout", f"{HOLD_TIMEOUT:g}", "--no-medium", *extra]  # no Zenoh here
    for j, port in plant_ports.items():
        argv += ["--port", f"{j}={port}"]
    with open(work / "plant.log", "w") as log:
        procs = [popen(argv, cwd=ROOT, stdout=log, stderr=subprocess.STDOUT, env=env,
                       start_new_session=True)]
        try:
            # The stand-ins wait for the plant (however slow its start), not the reverse.
            procs += [popen([sys.executable, "-m", "bench.echo_autopilot", "--sysid", str(j),
                             "--plant-port", str(port), "--idle", "1"],
                            cwd=ROOT, env=env, start_new_session=True)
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


def inprocess_run(scenario: Path, work: Path) -> dict[str, Any]:
    code, total, kinds = _monitored(
        [sys.executable, "-m", "bench.inprocess", str(scenario)], ROOT, work / "out.json")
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


def _scenario_file(data: dict[str, Any], folder: Path) -> Path:
    path = folder / f"{data['name']}.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(prog="python -m bench", description=__doc__.split("\n")[0])
    ap.add_argument("--cases",
                    default="paper,paper-nopin,inprocess,transport,scale,realtime,codec",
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


def _bench(args: argparse.Namespace) -> int:
    cases = [c.strip() for c in args.cases.split(",") if c.strip()]
    result: dict[str, Any] = {"machine": machine(), "repeat": args.repeat, "cases": {}}
    paper_s = args.paper_duration or float(yaml.safe_load(PAPER.read_text())["duration"])
    paper_extra = [] if args.paper_duration is None else ["--duration", f"{paper_s:g}"]
    folder = Path(tempfile.mkdtemp(prefix="auv-bench-scenarios-"))
    try:
        for case in cases:
            t0 = time.monotonic()
            print(f"bench: {case} ...", file=sys.stderr, flush=True)
            if case == "paper" or case in PAPER_VARIANTS:
                env, extra = PAPER_VARIANTS.get(case, ({}, []))
                res = repeat(args.repeat, lambda w, e=env, x=paper_extra + extra:
                             sitl_run(PAPER, w, x, e or None))
                res["vehicles"], res["sim_s"] = 3, paper_s
                if env or extra:
                    res["variant"] = {"env": env, "args": extra}
            elif case == "paper-ins":  # the paper with navigation: ins (docs/navigation.md)
                data = yaml.safe_load(PAPER.read_text())
                data.update(PAPER_INS)
                src = _scenario_file(data, folder)
                res = repeat(args.repeat, lambda w, s=src: sitl_run(s, w, paper_extra))
                res["vehicles"], res["sim_s"] = 3, paper_s
            elif case == "inprocess":
                src = PAPER
                if args.paper_duration is not None:
                    data = yaml.safe_load(PAPER.read_text())
                    data["duration"] = paper_s
                    src = _scenario_file(data, folder)
                res = repeat(args.repeat, lambda w, s=src: inprocess_run(s, w))
            elif case == "transport":
                res = repeat(args.repeat, lambda w: transport_run(PAPER, w, paper_extra))
                res["vehicles"], res["sim_s"] = 3, paper_s
            elif case == "scale":
                res = {}
                for n in (int(x) for x in args.scale.split(",")):
                    sc = _scenario_file(formation(n, args.scale_duration), folder)
                    res[f"n{n}"] = repeat(args.repeat, lambda w, s=sc: sitl_run(s, w))
                    res[f"n{n}"]["vehicles"] = n
            elif case == "codec":
                res = codec_timing()
            elif case == "realtime":
                sc = _scenario_file(formation(args.rt_vehicles, args.rt_duration, "bench-rt"),
                                    folder)
                res = repeat(args.repeat, lambda w, s=sc: sitl_run(s, w, ["--realtime"]))
                res["vehicles"] = args.rt_vehicles
            else:
                res = {"error": f"unknown case {case!r}"}
            res["case_wall_s"] = round(time.monotonic() - t0, 1)
            result["cases"][case] = res
        paper, floor = result["cases"].get("paper", {}), result["cases"].get("inprocess", {})
        if paper.get("wall_s") and floor.get("wall_s"):
            result["paper_over_inprocess"] = round(paper["wall_s"] / floor["wall_s"], 2)
        ins = result["cases"].get("paper-ins", {})
        if paper.get("wall_s") and ins.get("wall_s"):
            result["ins_over_ideal"] = round(ins["wall_s"] / paper["wall_s"], 2)
        unpinned = result["cases"].get("paper-nopin", {})
        if paper.get("wall_s") and unpinned.get("wall_s"):
            result["pinned_speedup"] = round(unpinned["wall_s"] / paper["wall_s"], 2)
    finally:
        shutil.rmtree(folder, ignore_errors=True)
    text = json.dumps(result, indent=1)
    print(text)
    try:
        args.out.write_text(text + "\n")
    except OSError as e:
        print(f"bench: cannot write {args.out}: {e}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())

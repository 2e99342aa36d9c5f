"""``python -m bench.phases [SCENARIO] [--duration S] [--cpu]``: where a control step's time
goes, inside the running SITL.

cProfile slows the hot path several times and its figures are CPU-time guesses per call; this
wraps a few hot functions of the plant, of every autopilot and of the ground station's receive
path with timers instead and runs the scenario with gcs_tools/mission.py as usual (lockstep,
Zenoh, telemetry, pinned CPUs). Each process writes its timers at exit; the table shows, per
process kind, the calls and the mean microseconds per call (autopilots: the mean over them).
By default the timers read wall time (what the lockstep waits for, including the time other
processes ran meanwhile); with ``--cpu`` the calling thread's CPU time (what the call itself
costs). It is how bench/README.md's in-SITL figures were measured. The timers cost about a
microsecond a call, so the run is a little slower than ``make bench``'s.

Internally the mission's children are started as ``python -m bench.phases --child MODULE ...``,
which patches the functions and then runs MODULE's ``main``.
"""

from __future__ import annotations

import argparse
import atexit
import bisect
import collections
import dataclasses
import json
import math
import os
import runpy
import statistics
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
OUT_ENV = "BENCH_PHASES_DIR"
CLOCK_ENV = "BENCH_PHASES_CLOCK"  # "cpu": thread CPU time instead of wall time
TIMELINE_ENV = "BENCH_PHASES_TIMELINE"  # "1": also note when each timed call began

_totals: dict[str, list[int]] = collections.defaultdict(lambda: [0, 0])  # label: [ns, calls]
_starts: dict[str, list[int]] = collections.defaultdict(list)  # label: CLOCK_MONOTONIC ns


def _timed(owner: Any, name: str, label: str) -> None:
    """Replace ``owner.name`` by a wrapper that adds its wall time to ``label`` (and, for
    ``--timeline``, notes the system-wide monotonic instant of each call)."""
    func = getattr(owner, name)
    clock = time.thread_time_ns if os.environ.get(CLOCK_ENV) == "cpu" else time.perf_counter_ns
    entry = _totals[label]
    starts = _starts[label] if os.environ.get(TIMELINE_ENV) == "1" else None
    monotonic = time.monotonic_ns

    def wrapper(*args: Any, **kwargs: Any) -> Any:
        if starts is not None:
            starts.append(monotonic())
        t0 = clock()
        try:
            return func(*args, **kwargs)
        finally:
            entry[0] += clock() - t0
            entry[1] += 1

    setattr(owner, name, wrapper)


def _instrument(module: str) -> Callable[[], int]:
    """Patch the hot functions of ``module`` (autopilot or plant_sim); its ``main``."""
    from comms import bus, hil, medium, modem

    if module == "autopilot":
        import autopilot.__main__ as entry
        from autopilot import control_step, formation, gcs_link, telemetry_sender, vehicle

        for owner, name, label in (
            (entry, "_serve_plant", "state in -> command out -> rest of the step"),
            (vehicle.Vehicle, "on_sensors", "  laws and coordination (on_sensors)"),
            (formation.Formation, "step", "    coordination (Formation.step)"),
            (control_step, "cross_track_control", "    laws (cross_track_control)"),
            (control_step, "allocate", "    allocation"),
            (control_step, "path_relative", "    path_relative"),
            (vehicle, "nav_from_sensors", "    nav_from_sensors (vehicle)"),
            (vehicle, "sample_problem", "    sample_problem"),
            (modem.Modem, "take", "      deliveries handed over (modem.take)"),
            (modem.Modem, "ingest", "      bus into the modem (modem.ingest)"),
            (modem.Modem, "owed", "      records owed (modem.owed)"),
            (vehicle.Vehicle, "after_command", "  after the command (broadcast, telemetry)"),
            (bus.FormationBus, "publish", "    Zenoh put"),
            (telemetry_sender.TelemetrySender, "send_due", "    telemetry"),
            (telemetry_sender.TelemetrySender, "_stream", "      build the messages"),
            (gcs_link.GcsLink, "send_telemetry", "      frame, batch and send them"),
            (hil, "decode_sensors", "  sensor datagram decode"),
            (hil.Framer, "actuators", "  actuator datagram encode"),
            (entry.busy_wait, "wait_readable", "waiting (also while held at t = 0)"),
        ):
            _timed(owner, name, label)
    elif module == "plant_sim":
        import plant_sim.__main__ as entry
        from plant_sim import medium_link, server, world

        for owner, name, label in (
            (server.PlantServer, "_send_state", "send the states"),
            (medium_link.MediumLink, "deliver", "the medium's records out (deliver)"),
            (medium.Relay, "step", "  the fates of the step (Relay.step)"),
            (bus.MediumBus, "send", "  one receiver's records on Zenoh (put)"),
            (medium_link.MediumLink, "settle", "the medium takes the packets (settle)"),
            (world.World, "advance", "  integrate one step (all vehicles, in settle)"),
            (bus.MediumBus, "drain", "  packets off the Zenoh channel (drain)"),
            (medium_link.MediumLink, "positions", "  true positions (both hooks)"),
            (medium.Relay, "take", "  one packet into the medium (Relay.take)"),
            (world.World, "navigation", "navigation rows (in send the states)"),
            (server.PlantServer, "_receive", "wait for and take the answers"),
            (server.PlantServer, "_take", "  take one answer"),
        ):
            _timed(owner, name, label)
    elif module == "gcs":  # this process: the ground station of bench.phases' run
        from comms import mavframe
        from gcs_tools.link import client, tlog
        from gcs_tools.run import progress

        for owner, name, label in (
            (client.VehicleLink, "_receive_loop", "receive threads, all told"),
            (client.VehicleLink, "_take_frames", "  take one datagram"),
            (tlog.TlogWriter, "write_datagram", "    tlog its frames"),
            (mavframe, "decode_frame", "    decode a message someone reads"),
            (progress.LiveState, "on_datagram", "    live state: hold it (progress line)"),
        ):
            _timed(owner, name, label)
        return lambda: 0
    else:  # nothing to time: run it as python -m would
        return lambda: runpy.run_module(module, run_name="__main__", alter_sys=True) and 0
    return entry.main


def _dump(module: str) -> None:
    folder = os.environ.get(OUT_ENV)
    if folder:
        path = Path(folder) / f"{module}.{os.getpid()}.json"
        path.write_text(json.dumps({"module": module, "timers": dict(_totals),
                                    "starts": {k: v for k, v in _starts.items() if v}}))


def child(argv: list[str]) -> int:
    """``--child MODULE ARGS...``: instrument MODULE and run its main with ARGS."""
    module, args = argv[0], argv[1:]
    main = _instrument(module)
    atexit.register(_dump, module)
    sys.argv = [module, *args]
    return main()


def table(folder: Path) -> list[str]:
    """Per process kind: calls per process and mean wall us per call."""
    by_kind: dict[str, list[dict[str, list[int]]]] = collections.defaultdict(list)
    for path in sorted(folder.glob("*.json")):
        data = json.loads(path.read_text())
        by_kind[data["module"]].append(data["timers"])
    lines = []
    for kind, runs in sorted(by_kind.items()):
        lines.append(f"{kind} ({len(runs)} process{'es' if len(runs) > 1 else ''}):")
        for label in runs[0]:
            ns = sum(r[label][0] for r in runs)
            calls = sum(r[label][1] for r in runs)
            lines.append(f"  {label:48s} {calls // len(runs):9d} calls  "
                         f"{ns / max(calls, 1) / 1e3:8.1f} us per call")
    return lines


# What marks a control cycle of the plant (from one state sent to the next) as one of a kind.
_CYCLE = "send the states"
_KINDS = (("records out", "plant_sim", "  the fates of the step (Relay.step)"),
          ("packet in", "plant_sim", "  packets off the Zenoh channel (drain)"),
          ("telemetry out", "autopilot", "      frame, batch and send them"),
          ("ground station", "gcs", "  take one datagram"))


def timeline(folder: Path) -> list[str]:
    """The plant's cycles by what happened in them (the medium's records out, a packet in, an
    autopilot's telemetry sent, the ground station taking a datagram): how many, their mean and
    median wall us, and what each kind adds to the mean cycle over the plain cycles' median.
    Resent states (held clock, a lost datagram) count as cycle starts too: few."""
    starts: dict[tuple[str, str], list[int]] = collections.defaultdict(list)
    for path in folder.glob("*.json"):
        data = json.loads(path.read_text())
        for label, ts in data.get("starts", {}).items():
            starts[(data["module"], label)].extend(ts)
    cycles = sorted(starts.get(("plant_sim", _CYCLE), []))
    if len(cycles) < 2:
        return ["timeline: no cycles recorded"]
    marks = {kind: sorted(starts.get((module, label), [])) for kind, module, label in _KINDS}
    by_kind: dict[str, list[float]] = collections.defaultdict(list)
    for a, b in zip(cycles, cycles[1:], strict=False):
        kinds = [k for k, ts in marks.items()
                 if bisect.bisect_left(ts, b) > bisect.bisect_left(ts, a)]
        by_kind[" + ".join(kinds) or "plain"].append((b - a) * 1e-3)
    n = len(cycles) - 1
    plain = statistics.median(by_kind["plain"]) if by_kind.get("plain") else math.nan
    lines = [f"cycles by what happened in them ({n} cycles, mean "
             f"{sum(map(sum, by_kind.values())) / n:.0f} us, plain median {plain:.0f} us):"]
    for kind, us in sorted(by_kind.items(), key=lambda kv: -sum(kv[1])):
        extra = (sum(us) - len(us) * plain) / n
        lines.append(f"  {kind:58s} {len(us):6d} cycles  mean {statistics.mean(us):6.0f}  "
                     f"median {statistics.median(us):6.0f} us  adds {extra:6.1f} us a cycle")
    return lines


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv and argv[0] == "--child":
        return child(argv[1:])
    ap = argparse.ArgumentParser(prog="python -m bench.phases", description=__doc__.split("\n")[0])
    ap.add_argument("scenario", nargs="?", default=str(ROOT / "scenarios" / "paper-fig3.4.yaml"))
    ap.add_argument("--duration", type=float, help="simulated s (default: the scenario's)")
    ap.add_argument("--realtime", action="store_true",
                    help="run in real time (100 Hz paced to the wall) instead of lockstep")
    ap.add_argument("--cpu", action="store_true",
                    help="time the thread's CPU time, not wall time: what a call costs, without "
                    "the time other processes ran meanwhile (each timer costs ~1 us more)")
    ap.add_argument("--timeline", action="store_true",
                    help="also note when each timed call began (system-wide monotonic clock) "
                    "and print the plant's cycles by what happened in them: what the medium's "
                    "records, the packets, the telemetry and the ground station add to a cycle")
    args = ap.parse_args(argv)

    from gcs_tools.run.launch import Launcher
    from gcs_tools.run.options import RunOptions
    from gcs_tools.run.runner import Run
    from scenario.loader import load_scenario

    sc = load_scenario(args.scenario)
    if args.duration:
        sc = dataclasses.replace(sc, duration=args.duration)
    with tempfile.TemporaryDirectory(prefix="auv-phases-") as tmp:
        work = Path(tmp)
        python = work / "python"  # what the launcher runs: this module in child mode
        python.write_text(
            "#!/bin/sh\n"
            f'if [ "$1" = "-m" ]; then shift; exec "{sys.executable}" -m bench.phases --child'
            ' "$@"; fi\n'
            f'exec "{sys.executable}" "$@"\n')
        python.chmod(0o755)
        timers = work / "timers"
        timers.mkdir()
        os.environ[OUT_ENV] = str(timers)
        os.environ[CLOCK_ENV] = "cpu" if args.cpu else "wall"
        os.environ[TIMELINE_ENV] = "1" if args.timeline else "0"
        os.environ["PYTHONPATH"] = os.pathsep.join(
            [str(ROOT), *filter(None, [os.environ.get("PYTHONPATH")])])
        _instrument("gcs")
        run = Run(sc, work / "run", RunOptions(ports="auto", quiet=True, report=False,
                                                   realtime=args.realtime),
                  Launcher(python=str(python)))
        code = run.execute()
        os.environ[OUT_ENV] = str(timers)
        _dump("gcs")
        stats = (work / "run" / "plant.log").read_text().partition(" stats ")[2].split("\n")[0]
        print(f"mean {'CPU' if args.cpu else 'wall'} time per call:")
        print("\n".join(table(timers)))
        if args.timeline:
            print("\n".join(timeline(timers)))
        if stats:
            s = json.loads(stats)
            median = s["cycle_median_us"]
            print(f"run: {s['sim_s']:.0f} s simulated in {s['wall_s']:.2f} s wall "
                  f"({s['realtime_factor']:.1f}x), cycle median "
                  + ("-" if median is None else f"{median:.0f} us")
                  + (f", missed {s['missed_fraction']:.1%}" if s.get("mode") == "realtime"
                     else ""))
    return code


if __name__ == "__main__":
    sys.exit(main())

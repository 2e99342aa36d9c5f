"""Mission runner: ``python gcs_tools/mission.py SCENARIO [--out DIR]`` (or
``python -m gcs_tools.mission``).

Starts the plant simulator and one autopilot per vehicle, uploads the scenario's
path as the mission of every vehicle and reads it back, sets and reads back the
formation and controller parameters, arms, starts the mission, and records what
the GCS receives into ``DIR/telemetry.tlog`` until the plant exits at the
scenario's duration.  Every child is stopped on the way out, whatever happens.
Then it writes the run report from the tlog (:mod:`gcs_tools.results.report`: telemetry.csv,
summary.json, plots) and prints a short summary.

With ``--no-spawn`` it starts nothing: it uploads to and monitors vehicles that are
already running (started by hand, possibly on other hosts: ``--vehicle J=HOST:PORT``)
until the telemetry time reaches the scenario's duration or Ctrl-C.

Exit status: 0 the run completed; 1 a process died or a GCS step failed (named);
2 a bad scenario or command line (nothing started); 130 / 143 interrupted by
SIGINT / SIGTERM.

This module is the command line only; the run is :mod:`gcs_tools.run.runner` (phases,
recording, losses), :mod:`gcs_tools.run.launch` (command lines, CPU placement),
:mod:`gcs_tools.run.configure` (mission and parameters of a vehicle) and
:mod:`gcs_tools.run.options`. Run as a file, it imports ``gcs_tools`` as the installed
package (``make setup`` installs the repository in editable mode), so it needs no
``sys.path`` changes; nothing imports this module.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import shlex
import signal
import sys
from collections.abc import Sequence
from datetime import datetime
from pathlib import Path

from comms.config import ConfigError
from comms.mavudp import load_signing_key
from gcs_tools.link.argtypes import port_number, positive_float, udpout, vehicle_address
from gcs_tools.results.live import DEFAULT_PORT as DEFAULT_LIVE_PORT
from gcs_tools.results.live import start_live
from gcs_tools.run.launch import Launcher
from gcs_tools.run.options import (
    EXIT_CONFIG,
    EXIT_FAILED,
    EXIT_OK,
    EXIT_SIGINT,
    EXIT_SIGTERM,
    HEARTBEAT_TIMEOUT,
    MAX_RESTARTS,
    RunOptions,
)
from gcs_tools.run.ports import LOOPBACK, plan_ports
from gcs_tools.run.processes import Terminated
from gcs_tools.run.runner import Run
from scenario.loader import load_scenario
from scenario.model import Scenario


def default_out_dir(sc: Scenario, now: datetime | None = None) -> Path:
    """runs/<name>-<YYYYmmdd-HHMMSS> (with -2, -3 ... if that folder exists already)."""
    stamp = (now or datetime.now()).strftime("%Y%m%d-%H%M%S")
    base = Path("runs") / f"{sc.name}-{stamp}"
    out, n = base, 1
    while out.exists():
        n += 1
        out = base.with_name(f"{base.name}-{n}")
    return out




EPILOG = """\
progress: a status line (simulated time, real-time factor, worst cross-track and formation
errors) redrawn about once a second on a terminal, about ten plain lines otherwise; --quiet
prints nothing but errors; --json prints only the summary (JSON) on stdout.

run folder: scenario.yaml (resolved), mission.waypoints (QGC WPL 110), telemetry.tlog,
telemetry.csv, summary.json, plot_*.png, replay.html (open it in a browser), mission.log and
each process's log. Rebuild the report of a folder with `python -m gcs_tools.report DIR`;
watch the vehicles of a running mission with --live or `python -m gcs_tools.monitor`.

attach mode (--no-spawn): start the plant and one autopilot per vehicle yourself, then let
mission.py upload, arm, start and record. For a scenario S.yaml with vehicles 1..3 on this
host (contract ports; `mission.py S.yaml --print-commands` prints these lines exactly):
  python -m plant_sim --scenario S.yaml [--realtime [--speed K]] &
  python -m autopilot --sysid 1 --comms S.yaml --fleet F --zenoh-listen tcp/127.0.0.1:7447 \\
      --zenoh-connect tcp/127.0.0.1:7448 --zenoh-connect tcp/127.0.0.1:7449 &
  python -m autopilot --sysid 2 --comms S.yaml --fleet F --zenoh-listen tcp/127.0.0.1:7448 \\
      --zenoh-connect tcp/127.0.0.1:7447 --zenoh-connect tcp/127.0.0.1:7449 &
  python -m autopilot --sysid 3 ... (likewise) &
  python gcs_tools/mission.py S.yaml --no-spawn --vehicle 1=127.0.0.1:14540 ...
(`python -m gcs_tools.fleet S.yaml` starts them all that way and prints the mission.py line.)
Autopilot J reaches the plant on UDP 4560+J-1 and binds its GCS port 14540+J-1 (add
--nominal FIELD=VALUE for each of the scenario's autopilot.nominal overrides). On other
hosts: the plant with --bind 0.0.0.0, each autopilot with --plant-host HOST --gcs-bind 0.0.0.0
(and --zenoh-router or reachable --zenoh-connect endpoints), and mission.py with
--vehicle J=HOST:PORT for each. The run ends when the telemetry time reaches the scenario's
duration (the plant exits then) or on Ctrl-C (exit 130); the report is written either way.

QGroundControl: add --realtime and --gcs-out udpout:127.0.0.1:14550; QGC (listening on its
default UDP port 14550) shows the vehicles on the map around the scenario's origin.
"""


def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(
        prog="mission.py",
        description="Run a formation scenario: start the plant and one autopilot per vehicle, "
        "upload the mission and parameters, arm, start, record telemetry until the plant "
        "reaches the scenario's duration, then write the report (CSV, summary, plots).",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    ap.add_argument("scenario", type=Path, help="scenario YAML (see scenarios/paper-fig3.4.yaml)")
    ap.add_argument("--out", type=Path, help="run folder (default runs/<name>-<YYYYmmdd-HHMMSS>)")
    ap.add_argument(
        "--ports",
        choices=("contract", "auto"),
        default="contract",
        help="contract: plant 4560+j-1, GCS 14540+j-1, Zenoh 7447+j-1 (default); "
        "auto: free ports, so several runs can share a machine",
    )
    ap.add_argument("--realtime", action="store_true", help="plant paces the clock to the wall")
    ap.add_argument(
        "--speed", type=positive_float, help="real-time factor for the plant (implies --realtime)"
    )
    ap.add_argument(
        "--max-speed", type=positive_float, metavar="K",
        help="lockstep, but at most K x real time (to watch a run, or to give a fault injected "
        "by wall-clock timing a known length in simulated time); default: as fast as possible",
    )
    ap.add_argument("--duration", type=positive_float, help="override the scenario's duration, s")
    ap.add_argument("--no-pin", action="store_true",
                    help="do not pin the plant, the autopilots and this script to CPUs (by "
                    "default each gets its CPUs, gcs_tools/run/placement.py: about a fifth faster "
                    "on 2 cores); use it when other work shares the machine (the sweep does for "
                    "parallel runs; a run started while another pinned run goes on runs unpinned "
                    "by itself)")
    ap.add_argument("--log-level", default="INFO", choices=("DEBUG", "INFO", "WARNING"))
    ap.add_argument("--quiet", action="store_true", help="no progress or summary, errors only")
    ap.add_argument("--json", action="store_true",
                    help="print the summary as JSON on stdout (other output goes to stderr)")
    ap.add_argument(
        "--on-loss",
        choices=("abort", "continue", "restart"),
        default="abort",
        help="an autopilot process that dies mid-run: abort the run (default, exit 1), "
        "report it and let the other vehicles continue (exit 0 if the run completes), or "
        f"also restart it (up to {MAX_RESTARTS} times). With continue or restart, a lost "
        "vehicle that heartbeats again disarmed gets its mission and parameters again and "
        "is armed and started",
    )
    ap.add_argument("--signing-key", type=Path, metavar="FILE",
                    help="MAVLink 2 signing on every GCS link: FILE holds the 32-byte secret "
                    "(raw or 64 hex digits); the autopilots mission.py starts get it too")
    ap.add_argument("--zenoh-auth", type=Path, metavar="DIR",
                    help="Zenoh access control: the fleet's credentials (python -m "
                    "comms.credentials DIR), given to the plant's medium and every autopilot "
                    "(mutual TLS and an ACL on the fleet's keys; docs/architecture.md)")
    ap.add_argument("--no-spawn", action="store_true",
                    help="start nothing: upload to and monitor vehicles already running "
                    "(see attach mode below)")
    ap.add_argument("--vehicle", action="append", default=[], type=vehicle_address,
                    metavar="J=HOST:PORT",
                    help="with --no-spawn: vehicle J's GCS address (default 127.0.0.1:"
                    "14540+J-1; repeatable)")
    ap.add_argument("--gcs-out", type=udpout, metavar="udpout:HOST:PORT",
                    help="relay all received telemetry to another ground station (and its "
                    "requests back to the vehicles), e.g. udpout:127.0.0.1:14550 for "
                    "QGroundControl")
    ap.add_argument("--heartbeat-timeout", type=positive_float, default=HEARTBEAT_TIMEOUT,
                    metavar="S", help="wall s for every vehicle to answer (default "
                    f"{HEARTBEAT_TIMEOUT:g})")
    ap.add_argument("--no-report", action="store_true",
                    help="skip telemetry.csv, summary.json and the plots")
    ap.add_argument("--no-plots", action="store_true",
                    help="write telemetry.csv and summary.json but no plots and no "
                    "replay.html (quicker; python -m gcs_tools.report DIR draws them later)")
    ap.add_argument("--live", nargs="?", type=port_number, const=DEFAULT_LIVE_PORT,
                    metavar="PORT", help="serve a live view of the run (the replay page, "
                    f"updated as the telemetry comes in) on http://127.0.0.1:PORT/ (default "
                    f"{DEFAULT_LIVE_PORT}; 0: a free port, printed)")
    ap.add_argument("--print-commands", action="store_true",
                    help="print the plant and autopilot command lines for starting them by "
                    "hand (for --no-spawn) and exit")
    args = ap.parse_args(argv)
    if args.vehicle and not args.no_spawn:
        ap.error("--vehicle needs --no-spawn (mission.py chooses the addresses it starts)")
    if args.no_spawn and (args.realtime or args.speed is not None or args.max_speed is not None
                          or args.ports != "contract"):
        ap.error("--realtime, --speed, --max-speed and --ports apply to processes mission.py "
                 "starts; with --no-spawn give them to the plant you start (see --help)")
    if args.max_speed is not None and (args.realtime or args.speed is not None):
        ap.error("--max-speed paces the lockstep; with --realtime use --speed")
    return args


def print_commands(sc: Scenario, scenario_file: Path, options: RunOptions) -> None:
    """The command lines mission.py would start, for starting them by hand: pasted as printed
    they run this scenario (the plant with the same --duration, the attach line naming each
    vehicle's GCS port, so on a shared machine with --ports auto it talks to these vehicles
    and to nothing else that listens on the contract ports)."""
    launcher = Launcher("python")
    ports = plan_ports(sc.ids, options.ports)
    fleet = sc.name if options.ports == "contract" else f"{sc.name}-{os.getpid()}"
    duration = ["--duration", f"{options.duration:g}"] if options.duration else []
    print(shlex.join(launcher.plant(scenario_file, ports, options, fleet) + duration) + " &")
    for j in sc.ids:
        argv = launcher.autopilot(j, scenario_file, ports, fleet, options, sc.nominal)
        print(shlex.join(argv) + " &")
    attach = ["python", "gcs_tools/mission.py", str(scenario_file), "--no-spawn"]
    for j in sc.ids:
        attach += ["--vehicle", f"{j}={LOOPBACK}:{ports[j].gcs}"]
    if options.signing_key is not None:
        attach += ["--signing-key", str(Path(options.signing_key).resolve())]
    print(shlex.join(attach + duration))


def main(argv: Sequence[str] | None = None) -> int:
    args = parse_args(argv)
    # A shell starts background jobs with SIGINT ignored; the runner's contract is that
    # SIGINT stops the run, so take it back (Python only installs its handler if not ignored).
    signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        sc = load_scenario(args.scenario)
    except ConfigError as e:
        print(f"mission: {e.in_file(args.scenario)}", file=sys.stderr)
        return EXIT_CONFIG
    for note in sc.notes:  # e.g. sharp corners as the turn radius's fallback
        print(f"mission: {args.scenario}: note: {note}", file=sys.stderr)
    unknown = sorted({j for j, _, _ in args.vehicle} - set(sc.ids))
    if unknown:
        print(f"mission: --vehicle {unknown[0]}: no vehicle with id {unknown[0]} in the "
              f"scenario (ids: {list(sc.ids)})", file=sys.stderr)
        return EXIT_CONFIG
    if args.signing_key is not None:
        try:
            load_signing_key(args.signing_key)
        except (OSError, ValueError) as e:
            print(f"mission: --signing-key: {e}", file=sys.stderr)
            return EXIT_CONFIG
    if args.duration is not None:
        sc = dataclasses.replace(sc, duration=args.duration)
    options = RunOptions(
        out=args.out,
        ports=args.ports,
        realtime=args.realtime,
        speed=args.speed,
        max_speed=args.max_speed,
        pin=not args.no_pin,
        duration=args.duration,
        quiet=args.quiet,
        log_level=args.log_level,
        on_loss=args.on_loss,
        heartbeat_timeout=args.heartbeat_timeout,
        signing_key=args.signing_key,
        zenoh_auth=args.zenoh_auth,
        spawn=not args.no_spawn,
        vehicles=tuple(args.vehicle),
        json=args.json,
        gcs_out=args.gcs_out,
        report=not args.no_report,
        plots=not args.no_plots,
    )
    if args.print_commands:
        print_commands(sc, args.scenario, options)
        return EXIT_OK
    out_dir = args.out if args.out is not None else default_out_dir(sc)
    live = None
    if args.live is not None:
        try:
            live = start_live(sc, args.live)
        except OSError as e:
            print(f"mission: --live {args.live}: cannot serve on 127.0.0.1:{args.live}: {e}",
                  file=sys.stderr)
            return EXIT_CONFIG
        print(f"live view: {live.url}", file=sys.stderr, flush=True)
    try:
        return Run(sc, out_dir, options, live=live).execute()
    except KeyboardInterrupt:  # before the processes existed, or during the final cleanup
        print("mission: interrupted", file=sys.stderr)
        return EXIT_SIGINT
    except Terminated:
        return EXIT_SIGTERM
    except OSError as e:  # the run folder cannot be created or written
        print(f"mission: {e}", file=sys.stderr)
        return EXIT_FAILED
    finally:
        if live is not None:  # the run closes it; not if it failed before it began
            live.close()

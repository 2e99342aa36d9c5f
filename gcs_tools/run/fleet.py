"""``python -m gcs_tools.fleet SCENARIO``: start the plant and one autopilot per vehicle, as
mission.py starts them, but nothing else: no upload, no arming, no recording.

For a ground station of your own (``gcs_tools/mission.py SCENARIO --no-spawn``, MAVProxy,
QGroundControl, MAVSDK, a pymavlink script): it prints each vehicle's GCS address and the
matching ``mission.py --no-spawn`` command, then waits until the plant exits (at the scenario's
duration once every vehicle is armed and in MISSION mode), Ctrl-C or SIGTERM, and stops every
process it started (each also dies with it if it is killed: gcs_tools.run.processes). The process
logs go to ``--out`` (default: a temporary folder, kept).

The clock is held at t = 0 until every vehicle is armed and started, for as long as the
ground station takes (``--hold-timeout S``: give up after S wall s without progress; the
plant's reason is then printed). Exit statuses are mission.py's: 0 when the plant reached
the duration, 1 when a process failed (its reason printed), 2 for a bad scenario, 130 on
Ctrl-C, 143 on SIGTERM.

Each autopilot starts with every parameter the scenario sets (offset FORM_DX/DY/DZ, FORM_UD,
FORM_A, the linkage weights FORM_G_<i>, the controller gains, the speed envelope), the values
mission.py would upload (scenario.parameters.vehicle_parameters), so a ground station only
uploads the mission, arms and starts; ``--bare`` starts them with the autopilot's defaults
(FORM_G_* = 0: a GCS must then set the formation itself). The mission is the ground station's:
the same one to every vehicle (the formation's reference path).
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path
from types import TracebackType

from comms.config import ConfigError
from gcs_tools.link.argtypes import non_negative_float, port_number, positive_float, udpout
from gcs_tools.results.live import DEFAULT_PORT as DEFAULT_LIVE_PORT
from gcs_tools.results.live import LiveListener
from gcs_tools.run.launch import REPO_ROOT, Launcher, child_env
from gcs_tools.run.options import (
    EXIT_CONFIG,
    EXIT_FAILED,
    EXIT_OK,
    EXIT_SIGINT,
    EXIT_SIGTERM,
    RunOptions,
)
from gcs_tools.run.ports import LOOPBACK, PortMode, VehiclePorts, plan_ports
from gcs_tools.run.processes import (
    ManagedProcess,
    ProcessExited,
    ProcessGroup,
    Terminated,
    sigterm_raises,
)
from scenario.loader import load_scenario
from scenario.model import Scenario
from scenario.parameters import vehicle_parameters
from scenario.writer import write_scenario

FLEET_HOLD_TIMEOUT = 0.0
"""Wall s the fleet's plant holds the clock at t = 0 without progress: 0, for ever (a ground
station of one's own may take its time; mission.py's runs keep the plant's 120 s)."""


class Fleet:
    """The plant and the autopilots of a scenario (a context manager: stopped on exit)."""

    def __init__(self, scenario_file: Path, out_dir: Path, ports: PortMode = "contract",
                 realtime: bool = False, speed: float | None = None,
                 fleet: str | None = None, *, duration: float | None = None,
                 max_speed: float | None = None, bare: bool = False, bind: str = LOOPBACK,
                 gcs_out: tuple[str, int] | None = None,
                 hold_timeout: float = FLEET_HOLD_TIMEOUT) -> None:
        """``duration`` overrides the scenario's (the resolved scenario is then written to
        ``out_dir``); ``bare``: no parameter presets; ``bind``: the address the autopilots'
        GCS ports bind; ``gcs_out``: every autopilot also sends to that ground station;
        ``hold_timeout``: wall s the plant holds the clock at t = 0 without progress before it
        gives up (0: for ever)."""
        self.scenario_file = Path(scenario_file).resolve()
        self.scenario: Scenario = load_scenario(self.scenario_file)
        self.out_dir = Path(out_dir)
        if duration is not None:
            self.scenario = dataclasses.replace(self.scenario, duration=duration)
            self.scenario_file = (self.out_dir / "scenario.yaml").absolute()
        self.options = RunOptions(ports=ports, realtime=realtime, speed=speed,
                                  max_speed=max_speed, duration=duration,
                                  hold_timeout=hold_timeout)
        self.bare, self.bind, self.gcs_out = bare, bind, gcs_out
        self.fleet = fleet or f"{self.scenario.name}-fleet"
        self.ports: dict[int, VehiclePorts] = plan_ports(self.scenario.ids, ports)
        self.procs = ProcessGroup(self.out_dir, cwd=self.out_dir, env=child_env())
        self.plant: ManagedProcess | None = None

    @property
    def gcs(self) -> dict[int, tuple[str, int]]:
        """Each vehicle's GCS address."""
        return {j: (self.bind, p.gcs) for j, p in self.ports.items()}

    def start(self) -> Fleet:
        self.out_dir.mkdir(parents=True, exist_ok=True)
        if self.options.duration is not None:
            write_scenario(self.scenario, self.scenario_file)
        launcher = Launcher()
        self.plant = self.procs.start(
            "plant", launcher.plant(self.scenario_file, self.ports, self.options,
                                   self.fleet, linked=not self.bare))
        for j in self.scenario.ids:
            params = () if self.bare else vehicle_parameters(self.scenario, j)
            argv = launcher.autopilot(j, self.scenario_file, self.ports, self.fleet,
                                      self.options, self.scenario.nominal, params,
                                      gcs_bind=self.bind, gcs_out=self.gcs_out)
            self.procs.start(f"autopilot-{j}", argv)
        return self

    def check(self) -> None:
        """ProcessExited if a process died (the plant's exit 0 at the end is no death)."""
        for proc in self.procs.unexpected_exits():
            if proc is self.plant and proc.returncode == 0:
                continue
            raise ProcessExited(proc)

    def stop(self) -> None:
        self.procs.stop_all()

    def __enter__(self) -> Fleet:
        try:
            return self.start()
        except BaseException:  # a signal or a failure half-way: stop what did start
            self.stop()
            raise

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.stop()

    def attach_command(self) -> list[str]:
        """The mission.py command that runs the scenario on these processes."""
        argv = [sys.executable, str(REPO_ROOT / "gcs_tools" / "mission.py"),
                str(self.scenario_file), "--no-spawn"]
        for j, (host, port) in self.gcs.items():
            argv += ["--vehicle", f"{j}={host}:{port}"]
        return argv


EPILOG = """\
what a ground station does with the vehicles (docs/gcs-tools.md, "Your own ground station"):
  1. send a HEARTBEAT (MAV_TYPE_GCS) to each vehicle's GCS port: a vehicle answers whoever
     sends to it, and streams its telemetry to every station that sends heartbeats;
  2. upload the mission (the same to every vehicle: the formation's reference path;
     MISSION_ITEM_INT LOCAL_NED x/y are metres x 1e4; vehicles whose missions' speeds
     disagree refuse to arm and start, naming the other vehicle);
  3. arm (MAV_CMD_COMPONENT_ARM_DISARM), then start: MAV_CMD_MISSION_START or the MISSION
     mode (PX4 main mode 4, sub mode 4: MAVSDK start_mission(), pymavlink set_mode('MISSION'),
     MAVProxy `mode AUTO` with --load-module gcs_tools.mavproxy_auv, or its own `mode 4`);
  4. the simulated clock starts once every vehicle is armed and in MISSION mode, and the plant
     exits at the duration; this command then stops everything and exits 0.
Until then the clock waits at t = 0 for as long as the ground station takes, unless
--hold-timeout S is given (then the plant gives up after S wall s without progress and this
command prints why and exits 1). Ctrl-C exits 130, SIGTERM 143 (as mission.py).
Identity: MAV_TYPE_SUBMARINE, MAV_AUTOPILOT_PX4 (PX4's mode numbers), MAVLink 2.
QGroundControl: --gcs-out udpout:127.0.0.1:14550 makes every vehicle send to QGC's default UDP
port, where it finds them by itself (use --bind 0.0.0.0 and QGC's host for another machine).
"""


def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(
        prog="python -m gcs_tools.fleet",
        description="Start the plant and one autopilot per vehicle of SCENARIO for a ground "
        "station of your own (MAVProxy, QGroundControl, MAVSDK, pymavlink): the autopilots "
        "start with the scenario's parameters; nothing is uploaded or armed. Prints each "
        "vehicle's GCS address; stops everything when the plant ends or on Ctrl-C.",
        epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    ap.add_argument("scenario", type=Path, help="scenario YAML (scenarios/paper-fig3.4.yaml)")
    ap.add_argument("--out", type=Path, help="folder for the process logs (default: a new "
                    "temporary folder, kept)")
    ap.add_argument("--ports", choices=("contract", "auto"), default="contract",
                    help="contract: vehicle J's GCS port is 14540+J-1 (the plant's 4560+J-1); "
                    "auto: free ports, printed (several fleets on one machine)")
    ap.add_argument("--duration", type=positive_float, metavar="S",
                    help="override the scenario's duration (simulated s after the start)")
    ap.add_argument("--realtime", action="store_true",
                    help="pace the simulated clock to the wall clock (default: lockstep, as "
                    "fast as the machine allows)")
    ap.add_argument("--speed", type=positive_float, help="real-time factor (implies --realtime)")
    ap.add_argument("--max-speed", type=positive_float, metavar="X",
                    help="lockstep, but at most X times real time (e.g. 1 to watch a run)")
    ap.add_argument("--bare", action="store_true",
                    help="start the autopilots with their default parameters, not the "
                    "scenario's (FORM_G_* = 0: your ground station sets the formation)")
    ap.add_argument("--bind", default=LOOPBACK, metavar="ADDRESS",
                    help="address the autopilots' GCS ports bind (default 127.0.0.1; 0.0.0.0 "
                    "for a ground station on another machine)")
    ap.add_argument("--gcs-out", type=udpout, metavar="udpout:HOST:PORT",
                    help="every autopilot also sends its telemetry to this address from the "
                    "start, as PX4's SITL does (QGroundControl: udpout:127.0.0.1:14550)")
    ap.add_argument("--hold-timeout", type=non_negative_float, default=FLEET_HOLD_TIMEOUT,
                    metavar="S",
                    help="give up after S wall s with the clock held at t=0 and no vehicle "
                    "arming or starting, printing which vehicles it waited for (default 0: "
                    "wait for ever)")
    ap.add_argument("--live", nargs="?", type=port_number, const=DEFAULT_LIVE_PORT, metavar="PORT",
                    help="serve a live view of the vehicles (gcs_tools.results.live) on "
                    f"http://127.0.0.1:PORT/ (default {DEFAULT_LIVE_PORT}; 0: a free port)")
    return ap.parse_args(argv)


def main(argv: Sequence[str] | None = None) -> int:
    args = parse_args(argv)
    out = args.out or Path(tempfile.mkdtemp(prefix="fleet-"))
    try:
        fleet = Fleet(args.scenario, out, args.ports, args.realtime or args.speed is not None,
                      args.speed, duration=args.duration, max_speed=args.max_speed,
                      bare=args.bare, bind=args.bind, gcs_out=args.gcs_out,
                      hold_timeout=args.hold_timeout)
    except ConfigError as e:
        print(f"fleet: {e.in_file(args.scenario)}", file=sys.stderr)
        return EXIT_CONFIG
    live = None
    if args.live is not None:
        try:
            live = LiveListener(fleet.scenario, args.live)
        except OSError as e:
            print(f"fleet: --live {args.live}: cannot serve on 127.0.0.1:{args.live}: {e}",
                  file=sys.stderr)
            return EXIT_CONFIG
    # A signal at any point, also while the processes start, ends the fleet as mission.py
    # ends a run: every process stopped (the ExitStack), exit 130 or 143.
    try:
        with sigterm_raises(), contextlib.ExitStack() as stack:
            if live is not None:
                stack.callback(live.close)
            stack.enter_context(fleet)
            if live is not None:
                live.attach(fleet.gcs)
                print(f"live view: {live.url}", flush=True)
            for j, (host, port) in fleet.gcs.items():
                print(f"vehicle {j}: GCS udp {host}:{port} (e.g. mavproxy.py --master "
                      f"udpout:{host}:{port} --load-module gcs_tools.mavproxy_auv)")
            print(f"logs in {out}; run it with:\n  {' '.join(fleet.attach_command())}",
                  flush=True)
            while fleet.plant is not None and fleet.plant.poll() is None:
                fleet.check()
                time.sleep(0.2)
            if fleet.plant is not None and fleet.plant.returncode != 0:
                # The plant's reason (e.g. the hold timeout naming the vehicles it waited for)
                # is in its log, which may be a temporary folder's: print it (before the
                # fleet stops and closes the log).
                print(f"fleet: {ProcessExited(fleet.plant)}", file=sys.stderr)
                return EXIT_FAILED
    except ProcessExited as e:
        print(f"fleet: {e}", file=sys.stderr)
        return EXIT_FAILED
    except KeyboardInterrupt:
        print("fleet: interrupted (SIGINT); stopped every process", file=sys.stderr)
        return EXIT_SIGINT
    except Terminated:
        print("fleet: terminated (SIGTERM); stopped every process", file=sys.stderr)
        return EXIT_SIGTERM
    return EXIT_OK

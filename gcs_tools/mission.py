"""Mission runner: ``python gcs_tools/mission.py SCENARIO [--out DIR]``.

Starts the plant simulator and one autopilot per vehicle, uploads the scenario's
path as the mission of every vehicle and reads it back, sets and reads back the
formation and controller parameters, arms, starts the mission, and records what
the GCS receives into ``DIR/telemetry.tlog`` until the plant exits at the
scenario's duration.  Every child is stopped on the way out, whatever happens.
Then it writes the run report from the tlog (:mod:`gcs_tools.report`: telemetry.csv,
summary.json, plots) and prints a short summary.

With ``--no-spawn`` it starts nothing: it uploads to and monitors vehicles that are
already running (started by hand, possibly on other hosts: ``--vehicle J=HOST:PORT``)
until the telemetry time reaches the scenario's duration or Ctrl-C.

Exit status: 0 the run completed; 1 a process died or a GCS step failed (named);
2 a bad scenario or command line (nothing started); 130 / 143 interrupted by
SIGINT / SIGTERM.
"""

# ruff: noqa: E402 - the imports follow the sys.path fix for running as a script

from __future__ import annotations

import sys
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parent.parent
if __package__ in (None, ""):  # run as a script: make `import gcs_tools` etc. work
    sys.path.insert(0, str(REPO_ROOT))

import argparse
import dataclasses
import json
import logging
import math
import os
import shlex
import signal
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from datetime import datetime
from typing import Any, TextIO

from pymavlink.dialects.v20 import common as mavlink

from autopilot.geodesy import Origin as GeoOrigin
from comms import hil
from comms.config import ConfigError
from comms.mavudp import load_signing_key
from gcs_tools import placement
from gcs_tools.client import (
    LOCAL_INT_SCALE,
    CommandError,
    LinkError,
    MissionItem,
    VehicleLink,
    float32,
)
from gcs_tools.forward import GcsForwarder, parse_udpout
from gcs_tools.ports import LOOPBACK, PortMode, VehiclePorts, gcs_port, plan_ports
from gcs_tools.processes import (
    ManagedProcess,
    ProcessExited,
    ProcessGroup,
    Terminated,
    sigterm_raises,
    tail,
)
from gcs_tools.progress import TIMED, LiveState, StatusLine
from gcs_tools.report import format_summary, write_report
from gcs_tools.tlog import TlogWriter
from gcs_tools.waypoints import format_wpl, from_ned
from plant_sim.scenario import Scenario, load_scenario, write_scenario

EXIT_OK = 0
EXIT_FAILED = 1
EXIT_CONFIG = 2
EXIT_SIGINT = 130
EXIT_SIGTERM = 143

HEARTBEAT_TIMEOUT = 30.0  # wall s for every autopilot to come up
FLUSH_DELAY = 0.5  # wall s the autopilots get to send their last telemetry after the plant exits
POLL_PERIOD = 0.1  # wall s between process checks
SILENCE_WARNING = 10.0  # wall s without any message from a vehicle before saying so
ARM_RETRY_TIME = 10.0  # wall s to keep retrying an arm refused as temporary
# --no-spawn: nothing to poll but the telemetry.
END_SLACK = 0.5  # sim s: telemetry this close to the duration means the plant is at its end
END_QUIET = 1.0  # wall s without a newer sample after that: the plant has exited
STALL_TIMEOUT = 30.0  # wall s the simulated time may stand still mid-run before giving up
LOSS_TIMEOUT = 5.0  # wall s without any message from a vehicle (HEARTBEAT is 1 Hz): lost
MAX_RESTARTS = 3  # --on-loss restart: restarts of one vehicle's autopilot per run

log = logging.getLogger("mission")


@dataclass(frozen=True)
class RunOptions:
    """Command-line options of a run (everything but the scenario)."""

    out: Path | None = None
    ports: PortMode = "contract"
    realtime: bool = False
    speed: float | None = None
    max_speed: float | None = None  # lockstep paced to at most this real-time factor
    duration: float | None = None
    quiet: bool = False
    log_level: str = "INFO"
    heartbeat_timeout: float = HEARTBEAT_TIMEOUT
    on_loss: str = "abort"  # an autopilot that dies mid-run: "abort", "continue" or "restart"
    signing_key: Path | None = None  # MAVLink 2 signing on every GCS link (comms.mavudp)
    spawn: bool = True  # False: --no-spawn, attach to vehicles running already
    vehicles: tuple[tuple[int, str, int], ...] = ()  # --vehicle J=HOST:PORT (with --no-spawn)
    json: bool = False  # the summary as JSON on stdout, nothing else there
    gcs_out: tuple[str, int] | None = None  # relay everything received to this address
    tty: bool | None = None  # redraw the status line in place (None: if the stream is a TTY)
    report: bool = True  # write telemetry.csv, summary.json and the plots
    loss_timeout: float = LOSS_TIMEOUT  # --no-spawn: silence after which a vehicle is lost
    pin: bool = True  # pin the processes to CPUs (gcs_tools.placement); --no-pin


class RunFailed(RuntimeError):
    """A phase of the run failed; the message says which and why."""


# ---- what is started and what is set ------------------------------------------------------


class Launcher:
    """Command lines of the child processes (a test substitutes stand-ins)."""

    def __init__(self, python: str = sys.executable) -> None:
        self.python = python

    def plant(
        self, scenario_file: Path, ports: Mapping[int, VehiclePorts], options: RunOptions
    ) -> list[str]:
        argv = [self.python, "-m", "plant_sim", "--scenario", str(scenario_file)]
        for j, p in ports.items():
            argv += ["--port", f"{j}={p.plant}"]
        if options.realtime or options.speed is not None:
            argv.append("--realtime")
        if options.speed is not None:
            argv += ["--speed", f"{options.speed:g}"]
        if options.max_speed is not None:
            argv += ["--max-speed", f"{options.max_speed:g}"]
        return argv + ["--log-level", options.log_level]

    def autopilot(
        self,
        sysid: int,
        scenario_file: Path,
        ports: Mapping[int, VehiclePorts],
        fleet: str,
        options: RunOptions,
        nominal: Sequence[tuple[str, float]] = (),
    ) -> list[str]:
        own = ports[sysid]
        argv = [
            self.python, "-m", "autopilot", "--sysid", str(sysid),
            "--plant-port", str(own.plant), "--gcs-port", str(own.gcs),
            "--comms", str(scenario_file), "--fleet", fleet,
            "--zenoh-listen", f"tcp/{LOOPBACK}:{own.zenoh}",
        ]  # fmt: skip
        for i, p in ports.items():
            if i != sysid:
                argv += ["--zenoh-connect", f"tcp/{LOOPBACK}:{p.zenoh}"]
        for name, value in nominal:
            argv += ["--nominal", f"{name}={value!r}"]
        if options.signing_key is not None:
            argv += ["--signing-key", str(Path(options.signing_key).resolve())]
        return argv + ["--log-level", options.log_level]


def vehicle_parameters(sc: Scenario, sysid: int) -> list[tuple[str, float]]:
    """The autopilot parameters of vehicle ``sysid`` (INTERFACES.md names), in upload order.

    The speed envelope and the bound a go before u_d so an autopilot that checks
    (3.50) on every set sees consistent values; FORM_G_i is gamma_ji, 0 when unlinked.
    """
    spec = sc.vehicle_spec(sysid)
    ctl = sc.controller
    params = [
        ("VEH_UMIN", ctl.u_min),
        ("VEH_UMAX", ctl.u_max),
        ("FORM_A", sc.formation.a),
        ("FORM_UD", sc.speed),
        ("FORM_DX", spec.offset[0]),
        ("FORM_DY", spec.offset[1]),
        ("FORM_DZ", spec.offset[2]),
    ]
    params += [(f"FORM_G_{i}", sc.formation.weight(sysid, i)) for i in sc.ids if i != sysid]
    params += [
        ("CTL_KU", ctl.k_u),
        ("CTL_KTHETA", ctl.k_theta),
        ("CTL_KQ", ctl.k_q),
        ("CTL_KPSI", ctl.k_psi),
        ("CTL_KR", ctl.k_r),
        ("LOS_DELTA", ctl.lookahead),
    ]
    return params


def mission_mismatch(sent: Sequence[Sequence[float]], got: Sequence[MissionItem]) -> str | None:
    """Why the read-back mission differs from the uploaded waypoints (None: equal).

    x, y travel as int32 of metres * 1e4 (half a step of rounding) and z as float32.
    """
    if len(got) != len(sent):
        return f"{len(got)} items read back, {len(sent)} uploaded"
    tol_xy = 0.5 / LOCAL_INT_SCALE + 1e-9
    for k, (p, item) in enumerate(zip(sent, got, strict=True)):
        if item.frame != mavlink.MAV_FRAME_LOCAL_NED:
            return f"item {k}: frame {item.frame}, expected MAV_FRAME_LOCAL_NED"
        if item.command != mavlink.MAV_CMD_NAV_WAYPOINT:
            return f"item {k}: command {item.command}, expected MAV_CMD_NAV_WAYPOINT"
        close = (
            abs(item.x - p[0]) <= tol_xy
            and abs(item.y - p[1]) <= tol_xy
            and abs(item.z - float32(p[2])) <= 1e-6 * max(1.0, abs(p[2]))
        )
        if not close:
            return f"item {k}: ({item.x:g}, {item.y:g}, {item.z:g}), expected {tuple(p)}"
    return None


# ---- the run ------------------------------------------------------------------------------


class Run:
    """One run of a scenario, phase by phase (prepare, start, connect, configure, launch,
    record, finish), then the report from the tlog.  With ``--no-spawn`` the start phase
    is skipped and the record phase watches the telemetry instead of the plant process."""

    def __init__(
        self,
        scenario: Scenario,
        out_dir: Path,
        options: RunOptions,
        launcher: Launcher | None = None,
    ) -> None:
        self.scenario = scenario
        self.out_dir = Path(out_dir)
        self.options = options
        self.launcher = launcher or Launcher()
        self.fleet = f"{scenario.name}-{os.getpid()}"
        # Absolute: the children run in the run folder, so a relative --out would not do.
        self.scenario_file = (self.out_dir / "scenario.yaml").absolute()
        self.ports: dict[int, VehiclePorts] = {}
        self.gcs_addr: dict[int, tuple[str, int]] = {}
        self.procs: ProcessGroup | None = None
        self.plant: ManagedProcess | None = None
        self.links: dict[int, VehicleLink] = {}
        self.tlog: TlogWriter | None = None
        self.lost: list[str] = []  # processes (or vehicles) lost mid-run under --on-loss continue
        self.lost_ids: set[int] = set()
        self.lost_at: dict[int, float] = {}  # wall time each lost vehicle was found lost
        self.restarts: dict[int, int] = {}  # --on-loss restart: restarts per vehicle
        self.placement: placement.Placement | None = None  # CPUs of the processes, if pinned
        self._own_cpus: frozenset[int] | None = None  # this process's CPUs before pinning
        self._layout_fd: int | None = None  # placement.claim_layout's hold, during the run
        self.key = (load_signing_key(options.signing_key)
                    if options.signing_key is not None else None)
        self.state = LiveState(scenario.ids)
        # --json keeps stdout for the JSON: the human output goes to stderr then.
        self.human: TextIO = sys.stderr if options.json else sys.stdout
        self.status: StatusLine | None = None
        self.forwarder: GcsForwarder | None = None
        self.recording = False  # the record phase began: there is telemetry to report
        self.summary: dict[str, Any] | None = None
        self._log_handler: logging.Handler | None = None

    # ---- output ---------------------------------------------------------------------------

    def say(self, text: str) -> None:
        log.info(text)
        if not self.options.quiet:
            if self.status is not None:
                self.status.clear()
            print(text, file=self.human, flush=True)

    def fail(self, text: str) -> None:
        log.error(text)
        if self.status is not None:
            self.status.clear()
        print(f"mission: {text}", file=sys.stderr, flush=True)

    # ---- phases ---------------------------------------------------------------------------

    def prepare(self) -> None:
        self.out_dir.mkdir(parents=True, exist_ok=True)
        handler = logging.FileHandler(self.out_dir / "mission.log", mode="w", encoding="utf-8")
        handler.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(message)s"))
        log.addHandler(handler)
        log.setLevel(self.options.log_level)
        self._log_handler = handler
        write_scenario(self.scenario, self.scenario_file)
        o = self.scenario.origin
        # The mission as a QGC WPL 110 file on the origin, for QGroundControl or MAVProxy.
        (self.out_dir / "mission.waypoints").write_text(
            format_wpl(from_ned(self.scenario.path, GeoOrigin(o.lat, o.lon, o.alt))),
            encoding="utf-8",
        )
        if self.options.spawn:
            self.ports = plan_ports(self.scenario.ids, self.options.ports)
            self.gcs_addr = {j: (LOOPBACK, p.gcs) for j, p in self.ports.items()}
            for p in self.ports.values():
                log.info("vehicle %d ports: plant %d, gcs %d, zenoh %d",
                         p.sysid, p.plant, p.gcs, p.zenoh)
        else:
            given = {j: (host, port) for j, host, port in self.options.vehicles}
            self.gcs_addr = {j: given.get(j, (LOOPBACK, gcs_port(j))) for j in self.scenario.ids}
        mode = f"fleet {self.fleet}" if self.options.spawn else "attaching to running vehicles"
        self.say(f"run {self.scenario.name} -> {self.out_dir} ({mode})")

    def start_processes(self, procs: ProcessGroup) -> None:
        if self.options.pin:
            self._layout_fd = placement.claim_layout()
            if self._layout_fd is None:
                self.say("another pinned SITL run holds this machine's CPU layout: running "
                         "unpinned (--no-pin)")
            else:
                self.placement = placement.plan(placement.available_cpus(), self.scenario.ids)
        if self.placement is not None:
            self._own_cpus = frozenset(os.sched_getaffinity(0))
            self._pin(os.getpid(), self.placement.gcs, "ground station")
        argv = self.launcher.plant(self.scenario_file, self.ports, self.options)
        log.info("start plant: %s", " ".join(argv))
        self.plant = procs.start("plant", argv)
        if self.placement is not None:
            self._pin(self.plant.pid, self.placement.plant, "plant")
        for j in self.scenario.ids:
            argv = self.launcher.autopilot(
                j, self.scenario_file, self.ports, self.fleet, self.options,
                self.scenario.nominal,
            )
            # $SITL_SPIN_US, when set, is the user's one budget for every process.
            spin = self.placement.spin[j] if self.placement is not None else None
            if spin is not None and hil.SPIN_ENV not in os.environ:
                argv += ["--spin-us", f"{spin * 1e6:g}"]
            log.info("start autopilot %d: %s", j, " ".join(argv))
            self._pin_autopilot(procs.start(f"autopilot-{j}", argv), j)
        self.say(f"started plant and {len(self.scenario.ids)} autopilot(s)")

    def _pin_autopilot(self, proc: ManagedProcess, sysid: int) -> None:
        if self.placement is not None:
            self._pin(proc.pid, self.placement.autopilots[sysid], proc.name)

    def _unpin_self(self) -> None:
        """This process's CPUs as before the run (a caller, e.g. a test runner, goes on), and
        the machine's CPU layout free for the next run."""
        if self._own_cpus is not None:
            placement.pin(os.getpid(), self._own_cpus)
            self._own_cpus = None
        if self._layout_fd is not None and self._layout_fd >= 0:
            os.close(self._layout_fd)
        self._layout_fd = None

    def _pin(self, pid: int, cpus: frozenset[int], what: str) -> None:
        problem = placement.pin(pid, cpus)
        if problem is None:
            log.info("%s pinned to CPU %s", what, ",".join(map(str, sorted(cpus))))
        else:  # only slower: say so in the log and go on
            log.warning("could not pin %s to CPU %s: %s", what, sorted(cpus), problem)

    def connect(self, procs: ProcessGroup, tlog: TlogWriter) -> None:
        for j in self.scenario.ids:
            host, port = self.gcs_addr[j]
            self.links[j] = VehicleLink(j, host, port, tlog, signing_key=self.key).start()
            self.links[j].add_frame_listener(self.state.on_frame, TIMED)
        if self.options.gcs_out is not None:
            self.forwarder = GcsForwarder(self.options.gcs_out, self.links).start()
            host, port = self.options.gcs_out
            self.say(f"relaying the telemetry to udpout:{host}:{port}")
        deadline = time.monotonic() + self.options.heartbeat_timeout
        while missing := [j for j, link in self.links.items() if link.last_heartbeat is None]:
            procs.check()
            if time.monotonic() > deadline:
                if self.options.spawn:
                    why = "".join(self._log_tail(f"autopilot-{j}") for j in missing)
                else:
                    why = "; is `python -m autopilot` running for " + ", ".join(
                        f"vehicle {j} with its GCS port at {self.gcs_addr[j][0]}:"
                        f"{self.gcs_addr[j][1]}" for j in missing
                    ) + "?"
                raise RunFailed(
                    f"no HEARTBEAT from vehicle(s) {', '.join(map(str, missing))} within "
                    f"{self.options.heartbeat_timeout:g} s{why}"
                )
            time.sleep(POLL_PERIOD)
        self.say(f"heartbeats from every vehicle: {', '.join(map(str, self.links))}")

    def configure(self, procs: ProcessGroup) -> None:
        for j, link in self.links.items():
            self._configure_vehicle(j, link, procs)

    def _configure_vehicle(self, j: int, link: VehicleLink, procs: ProcessGroup) -> None:
        """Upload and read back vehicle j's mission and parameters."""
        path = self.scenario.path
        link.upload_mission(path)
        why = mission_mismatch(path, link.download_mission())
        if why is not None:
            raise RunFailed(f"vehicle {j}: mission read back differs: {why}")
        params = vehicle_parameters(self.scenario, j)
        for name, value in params:
            log.debug("vehicle %d: set %s = %r", j, name, value)
            link.set_param(name, value)
            got = link.get_param(name)
            if got != float32(value):
                raise RunFailed(f"vehicle {j}: {name} reads back {got:g}, set {value:g}")
        procs.check()
        self.say(
            f"vehicle {j}: mission of {len(path)} waypoints and {len(params)} parameters OK"
        )

    def launch(self, procs: ProcessGroup) -> None:
        for link in self.links.values():
            self._arm(link, procs)
        for link in self.links.values():
            link.start_mission()
        procs.check()
        self.say("armed and started every vehicle; recording telemetry")

    def _arm(self, link: VehicleLink, procs: ProcessGroup) -> None:
        """Arm, retrying while the vehicle says the refusal is temporary (no sensor data yet)."""
        deadline = time.monotonic() + ARM_RETRY_TIME
        while True:
            try:
                link.arm()
                return
            except CommandError as e:
                if e.result != mavlink.MAV_RESULT_TEMPORARILY_REJECTED:
                    raise
                if time.monotonic() > deadline:
                    hint = "" if self.options.spawn else "; is the plant simulator running?"
                    raise RunFailed(f"{e} (still after {ARM_RETRY_TIME:g} s){hint}") from None
            procs.check()
            time.sleep(POLL_PERIOD)

    def _lose(self, sysid: int, name: str, headline: str, details: str = "") -> None:
        """--on-loss continue: report a lost vehicle once; the others go on."""
        self.lost.append(name)
        self.lost_ids.add(sysid)
        self.lost_at[sysid] = time.monotonic()
        if self.status is not None:
            self.status.skip.add(sysid)
        self.say(f"warning: {headline}; vehicle lost, the others continue")
        if details:
            log.warning("%s", details)

    def _check_processes(self, procs: ProcessGroup) -> None:
        """A dead plant ends the run; a dead autopilot too, unless --on-loss continue."""
        for proc in procs.unexpected_exits():
            if proc is self.plant or self.options.on_loss == "abort":
                raise ProcessExited(proc)
            proc.stopping = True  # reported once; the other vehicles go on
            dead = ProcessExited(proc)
            sysid = int(proc.name.rpartition("-")[2]) if proc.name.startswith("autopilot-") else 0
            self._lose(sysid, proc.name, dead.headline(), dead.details())
            if self.options.on_loss == "restart" and sysid:
                self._restart(procs, proc, sysid)

    def _restart(self, procs: ProcessGroup, proc: ManagedProcess, sysid: int) -> None:
        """--on-loss restart: start the dead autopilot again, same command line; once it
        heartbeats, :meth:`_check_rejoined` configures it again."""
        n = self.restarts.get(sysid, 0) + 1
        if n > MAX_RESTARTS:
            self.say(f"warning: {proc.name} died {n} times: not restarted again")
            return
        self.restarts[sysid] = n
        log_name = f"{proc.name}.restart-{n}.log"
        self._pin_autopilot(procs.start(proc.name, proc.argv, log_name=log_name), sysid)
        self.say(f"restarting {proc.name} ({n} of {MAX_RESTARTS}; log {log_name})")

    def _check_rejoined(self, procs: ProcessGroup) -> None:
        """A lost vehicle heartbeats again, disarmed: its autopilot restarted (by us, by hand
        or by itself) with no mission and default parameters. Upload both again, arm and start
        it, so it rejoins the formation; a failure is reported and retried on its next
        heartbeat."""
        for j in sorted(self.lost_ids):
            link = self.links.get(j)
            hb = link.last_heartbeat if link is not None else None
            if (link is None or hb is None or link.last_rx <= self.lost_at.get(j, math.inf)
                    or hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED):
                continue
            self.say(f"vehicle {j} is back (HEARTBEAT, disarmed: its autopilot restarted); "
                     "uploading its mission and parameters again")
            try:
                self._configure_vehicle(j, link, procs)
                self._arm(link, procs)
                link.start_mission()
            except (LinkError, RunFailed) as e:
                self.say(f"warning: vehicle {j}: setting it up again failed: {e}")
                self.lost_at[j] = time.monotonic()
                continue
            self.lost_ids.discard(j)
            if self.status is not None:
                self.status.skip.discard(j)
            self.say(f"vehicle {j} rejoined: mission, parameters, armed, started")

    def _check_vehicles(self) -> None:
        """--no-spawn: a vehicle that fell silent (no HEARTBEAT either) has been lost."""
        now = time.monotonic()
        for j, link in self.links.items():
            if j in self.lost_ids or now - link.last_rx <= self.options.loss_timeout:
                continue
            host, port = self.gcs_addr[j]
            headline = (f"vehicle {j} ({host}:{port}): nothing received for "
                        f"{self.options.loss_timeout:g} s, not even a HEARTBEAT: its autopilot "
                        "stopped or the link is down")
            if self.options.on_loss != "continue":
                raise RunFailed(headline)
            self._lose(j, f"vehicle-{j}", headline)

    def _telemetry_ended(self, started: float) -> bool:
        """--no-spawn: the simulated time reached the duration and stopped (the plant's exit);
        RunFailed if it stands still for STALL_TIMEOUT before that."""
        now = time.monotonic()
        t = self.state.sim_time()
        last = self.state.last_advance()
        quiet = now - (last if not math.isnan(last) and last > started else started)
        if not math.isnan(t) and t >= self.scenario.duration - END_SLACK:
            return quiet >= END_QUIET
        if quiet > STALL_TIMEOUT:
            at = "never advanced" if math.isnan(t) or t <= 0 else f"stuck at t={t:.2f} s"
            raise RunFailed(
                f"the simulated time {at} for {STALL_TIMEOUT:g} s: the plant stopped or a "
                "vehicle hangs (in lockstep the plant waits for every vehicle)"
            )
        return False

    def record(self, procs: ProcessGroup) -> None:
        t0 = time.monotonic()
        self.recording = True
        if not self.options.quiet:
            self.status = StatusLine(self.state, self.scenario.duration, self.human,
                                     tty=self.options.tty)
        silent: set[int] = set()
        while True:
            if self.options.spawn:
                assert self.plant is not None
                if (code := self.plant.poll()) is not None:
                    if code != 0:
                        raise ProcessExited(self.plant)
                    break
                self._check_processes(procs)
            else:
                if self._telemetry_ended(t0):
                    break
                self._check_vehicles()
            self._check_rejoined(procs)
            self._warn_silent(silent)
            if self.status is not None:
                self.status.update()
            time.sleep(POLL_PERIOD)
        if self.status is not None:
            self.status.clear()
        # The plant's exit at the duration is the normal end; what the autopilots do after
        # it (wait, or exit when their plant is gone) is no longer the run's business.
        for proc in procs.processes:
            proc.stopping = True
        what = "plant finished the run" if self.options.spawn else "the telemetry reached the end"
        self.say(f"{what} after {time.monotonic() - t0:.1f} s wall")

    def _warn_silent(self, silent: set[int]) -> None:
        """Say once when a vehicle has sent nothing for a while (a stalled lockstep)."""
        now = time.monotonic()
        for j, link in self.links.items():
            if j in self.lost_ids:
                continue
            quiet = now - link.last_rx > SILENCE_WARNING
            if quiet and j not in silent:
                self.say(f"warning: no telemetry from vehicle {j} for {SILENCE_WARNING:g} s wall")
                silent.add(j)
            elif not quiet:
                silent.discard(j)

    def finish(self, procs: ProcessGroup) -> None:
        time.sleep(FLUSH_DELAY)  # the autopilots' last telemetry, for the tlog
        procs.stop_all()
        received = self.tlog.count if self.tlog is not None else 0
        self.say(f"run complete: {received} messages in {self.out_dir / 'telemetry.tlog'}")

    # ---- driver ---------------------------------------------------------------------------

    def execute(self) -> int:
        """Run every phase, then the report; the exit status of the run."""
        t0 = time.monotonic()
        try:
            self.prepare()
            with (
                sigterm_raises(),
                ProcessGroup(self.out_dir, cwd=self.out_dir, env=child_env()) as procs,
                TlogWriter(self.out_dir / "telemetry.tlog") as tlog,
            ):
                self.procs, self.tlog = procs, tlog
                try:
                    code, status = self._phases(procs, tlog)
                finally:
                    self._close_links()
                    procs.stop_all()
                    self._unpin_self()
            return self._report(code, status, time.monotonic() - t0)
        finally:
            self._close_log()

    def _phases(self, procs: ProcessGroup, tlog: TlogWriter) -> tuple[int, str]:
        """(exit status, one-line status for the summary) of the phases."""
        phases: list[tuple[str, Callable[[], None]]] = [
            ("connect", lambda: self.connect(procs, tlog)),
            ("configure", lambda: self.configure(procs)),
            ("launch", lambda: self.launch(procs)),
            ("record", lambda: self.record(procs)),
            ("finish", lambda: self.finish(procs)),
        ]
        if self.options.spawn:
            phases.insert(0, ("start", lambda: self.start_processes(procs)))
        phase = "prepare"
        try:
            for phase, step in phases:
                log.debug("phase %s", phase)
                step()
        except KeyboardInterrupt:
            self.fail(f"interrupted (SIGINT) during {phase}; stopping every process")
            return EXIT_SIGINT, f"interrupted during {phase}"
        except Terminated as e:
            self.fail(f"{e} during {phase}; stopping every process")
            return EXIT_SIGTERM, f"terminated during {phase}"
        except ProcessExited as e:
            return EXIT_FAILED, self._report_dead(phase, procs, e)
        except (LinkError, RunFailed, OSError) as e:
            # A dead process usually explains a GCS step that timed out: report it first.
            time.sleep(POLL_PERIOD)
            if procs.unexpected_exits():
                return EXIT_FAILED, self._report_dead(phase, procs)
            self.fail(f"{phase} failed: {e}; stopping every process")
            return EXIT_FAILED, f"failed during {phase}: {e}"
        if self.lost:
            return EXIT_OK, f"completed; lost mid-run: {', '.join(self.lost)}"
        return EXIT_OK, "completed"

    def _report_dead(
        self, phase: str, procs: ProcessGroup, first: ProcessExited | None = None
    ) -> str:
        """Name every process that died (the first one detected first), why, and its log;
        returns the headlines."""
        time.sleep(POLL_PERIOD)  # a crash often takes its partners along: name them all
        dead = [first] if first is not None else []
        dead += [
            ProcessExited(p)
            for p in procs.unexpected_exits()
            if first is None or p.name != first.name
        ]
        heads = "; ".join(d.headline() for d in dead)
        self.fail(f"{phase}: {heads}; stopping the others\n" + "\n".join(d.details() for d in dead))
        return f"failed during {phase}: {heads}"

    def _report(self, code: int, status: str, wall: float) -> int:
        """The run report from the tlog (if anything was recorded); the final exit status."""
        if not (self.recording and self.options.report):
            return code
        runner = {
            "mode": "spawn" if self.options.spawn else "attach",
            "exit_status": code,
            "wall_time_s": round(wall, 3),
            "lost": list(self.lost),
            "gcs": {str(j): f"{h}:{p}" for j, (h, p) in self.gcs_addr.items()},
        }
        try:
            self.summary = write_report(self.out_dir, self.scenario, status=status,
                                        runner=runner)
        except Exception as e:  # a report bug must not hide the run's own outcome
            log.exception("report failed")
            self.fail(f"report failed: {e} (the tlog is {self.out_dir / 'telemetry.tlog'}; "
                      "see mission.log)")
            return code or EXIT_FAILED
        self.say(format_summary(self.summary))
        self.say(f"report in {self.out_dir}: summary.json, telemetry.csv, "
                 f"{len(self.summary.get('plots', []))} plots (plot_*.png)")
        if self.options.json:
            print(json.dumps(self.summary, indent=2), flush=True)
        return code

    def _log_tail(self, name: str) -> str:
        path = self.out_dir / f"{name}.log"
        text = tail(path, 8)
        if not text:
            return f"\n  {path.name}: empty"
        return f"\n  last lines of {path.name}:\n" + "\n".join(
            "    " + s for s in text.splitlines()
        )

    def _close_links(self) -> None:
        if self.forwarder is not None:
            self.forwarder.close()
        for link in self.links.values():
            link.close()

    def _close_log(self) -> None:
        if self._log_handler is not None:
            log.removeHandler(self._log_handler)
            self._log_handler.close()
            self._log_handler = None


def child_env() -> dict[str, str]:
    """PYTHONPATH with the repository first, so ``-m plant_sim`` works from the run folder."""
    existing = os.environ.get("PYTHONPATH")
    return {"PYTHONPATH": str(REPO_ROOT) + (os.pathsep + existing if existing else "")}


# ---- command line -------------------------------------------------------------------------


def default_out_dir(sc: Scenario, now: datetime | None = None) -> Path:
    """runs/<name>-<YYYYmmdd-HHMMSS> (with -2, -3 ... if that folder exists already)."""
    stamp = (now or datetime.now()).strftime("%Y%m%d-%H%M%S")
    base = Path("runs") / f"{sc.name}-{stamp}"
    out, n = base, 1
    while out.exists():
        n += 1
        out = base.with_name(f"{base.name}-{n}")
    return out


def positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not (math.isfinite(value) and value > 0.0):
        raise argparse.ArgumentTypeError(f"must be a finite number > 0, got {text}")
    return value


def vehicle_address(text: str) -> tuple[int, str, int]:
    """J=HOST:PORT -> (J, HOST, PORT)."""
    j, sep, addr = text.partition("=")
    host, sep2, port = addr.rpartition(":")
    if not (sep and sep2 and j.isdigit() and host and port.isdigit() and 0 < int(port) < 65536):
        raise argparse.ArgumentTypeError(
            f"expected J=HOST:PORT, e.g. 2=127.0.0.1:14541, got {text!r}"
        )
    return int(j), host, int(port)


def _udpout(text: str) -> tuple[str, int]:
    try:
        return parse_udpout(text)
    except ValueError as e:
        raise argparse.ArgumentTypeError(str(e)) from None


EPILOG = """\
progress: a status line (simulated time, real-time factor, worst cross-track and formation
errors) redrawn about once a second on a terminal, about ten plain lines otherwise; --quiet
prints nothing but errors; --json prints only the summary (JSON) on stdout.

run folder: scenario.yaml (resolved), mission.waypoints (QGC WPL 110), telemetry.tlog,
telemetry.csv, summary.json, plot_*.png, mission.log and each process's log. Rebuild the
report of a folder with `python -m gcs_tools.report DIR`; watch the vehicles of a running
mission with `python -m gcs_tools.monitor`.

attach mode (--no-spawn): start the plant and one autopilot per vehicle yourself, then let
mission.py upload, arm, start and record. For a scenario S.yaml with vehicles 1..3 on this
host (contract ports; `mission.py S.yaml --print-commands` prints these lines exactly):
  python -m plant_sim --scenario S.yaml [--realtime [--speed K]] &
  python -m autopilot --sysid 1 --comms S.yaml --fleet F --zenoh-listen tcp/127.0.0.1:7447 \\
      --zenoh-connect tcp/127.0.0.1:7448 --zenoh-connect tcp/127.0.0.1:7449 &
  python -m autopilot --sysid 2 --comms S.yaml --fleet F --zenoh-listen tcp/127.0.0.1:7448 \\
      --zenoh-connect tcp/127.0.0.1:7447 --zenoh-connect tcp/127.0.0.1:7449 &
  python -m autopilot --sysid 3 ... (likewise) &
  python gcs_tools/mission.py S.yaml --no-spawn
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
                    "default each gets its CPUs, gcs_tools/placement.py: about a fifth faster "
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
    ap.add_argument("--no-spawn", action="store_true",
                    help="start nothing: upload to and monitor vehicles already running "
                    "(see attach mode below)")
    ap.add_argument("--vehicle", action="append", default=[], type=vehicle_address,
                    metavar="J=HOST:PORT",
                    help="with --no-spawn: vehicle J's GCS address (default 127.0.0.1:"
                    "14540+J-1; repeatable)")
    ap.add_argument("--gcs-out", type=_udpout, metavar="udpout:HOST:PORT",
                    help="relay all received telemetry to another ground station (and its "
                    "requests back to the vehicles), e.g. udpout:127.0.0.1:14550 for "
                    "QGroundControl")
    ap.add_argument("--heartbeat-timeout", type=positive_float, default=HEARTBEAT_TIMEOUT,
                    metavar="S", help="wall s for every vehicle to answer (default "
                    f"{HEARTBEAT_TIMEOUT:g})")
    ap.add_argument("--no-report", action="store_true",
                    help="skip telemetry.csv, summary.json and the plots")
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
    """The command lines mission.py would start, for starting them by hand."""
    launcher = Launcher("python")
    ports = plan_ports(sc.ids, options.ports)
    fleet = sc.name
    print(shlex.join(launcher.plant(scenario_file, ports, options)) + " &")
    for j in sc.ids:
        argv = launcher.autopilot(j, scenario_file, ports, fleet, options, sc.nominal)
        print(shlex.join(argv) + " &")
    print(shlex.join(["python", "gcs_tools/mission.py", str(scenario_file), "--no-spawn"]
                     + (["--duration", f"{options.duration:g}"] if options.duration else [])))


def main(argv: Sequence[str] | None = None) -> int:
    args = parse_args(argv)
    # A shell starts background jobs with SIGINT ignored; the runner's contract is that
    # SIGINT stops the run, so take it back (Python only installs its handler if not ignored).
    signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        sc = load_scenario(args.scenario)
    except ConfigError as e:
        print(f"mission: {args.scenario}: {e}", file=sys.stderr)
        return EXIT_CONFIG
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
        spawn=not args.no_spawn,
        vehicles=tuple(args.vehicle),
        json=args.json,
        gcs_out=args.gcs_out,
        report=not args.no_report,
    )
    if args.print_commands:
        print_commands(sc, args.scenario, options)
        return EXIT_OK
    out_dir = args.out if args.out is not None else default_out_dir(sc)
    try:
        return Run(sc, out_dir, options).execute()
    except KeyboardInterrupt:  # before the processes existed, or during the final cleanup
        print("mission: interrupted", file=sys.stderr)
        return EXIT_SIGINT
    except Terminated:
        return EXIT_SIGTERM
    except OSError as e:  # the run folder cannot be created or written
        print(f"mission: {e}", file=sys.stderr)
        return EXIT_FAILED


if __name__ == "__main__":
    sys.exit(main())

"""One mission run, phase by phase (:class:`Run`): prepare the run folder, start the
processes (:mod:`gcs_tools.run.launch`), connect, configure every vehicle
(:mod:`gcs_tools.run.configure`), arm and start, record the telemetry into the tlog until the
plant exits at the scenario's duration (handling a process or vehicle lost mid-run as
``--on-loss`` says), stop every child, then write the report (:mod:`gcs_tools.results.report`).

The command line is ``gcs_tools/mission.py``; ``gcs_tools.fleet`` and ``bench`` drive runs
too.
"""

from __future__ import annotations

import json
import logging
import math
import os
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, TextIO

from pymavlink.dialects.v20 import common as mavlink

from comms import safety_text
from comms.mavudp import load_signing_key
from comms.ports import gcs_port
from gcs_tools.link.client import LinkError, VehicleLink
from gcs_tools.link.forward import GcsForwarder
from gcs_tools.link.tlog import TlogWriter
from gcs_tools.results.live import TYPES as LIVE_TYPES
from gcs_tools.results.live import LiveServer
from gcs_tools.results.report import format_summary, write_report
from gcs_tools.results.safety_report import separation_alert
from gcs_tools.run.configure import arm_vehicle, configure_vehicle
from gcs_tools.run.launch import CpuPinning, Launcher, autopilot_spin_flag, child_env
from gcs_tools.run.options import (
    EXIT_FAILED,
    EXIT_OK,
    EXIT_SIGINT,
    EXIT_SIGTERM,
    MAX_RESTARTS,
    POLL_PERIOD,
    RUN_ENDED,
    RunFailed,
    RunOptions,
)
from gcs_tools.run.ports import LOOPBACK, VehiclePorts, plan_ports
from gcs_tools.run.processes import (
    ManagedProcess,
    ProcessExited,
    ProcessGroup,
    Terminated,
    sigterm_raises,
    tail,
)
from gcs_tools.run.progress import TIMED, LiveState, StatusLine
from scenario.model import Scenario
from scenario.waypoints import format_wpl, from_ned
from scenario.writer import write_scenario

FLUSH_DELAY = 0.5  # wall s the autopilots get to send their last telemetry after the plant exits
SILENCE_WARNING = 10.0  # wall s without any message from a vehicle before saying so
# STATUSTEXTs printed while recording: whom a held clock waits for (the vehicle repeats it every
# few seconds), a neighbour's sample that did not come in time (the run may then differ).
RELAYED_TEXTS = ("Clock held at t=0", "run may differ")  # and the plant's separation reports
# --no-spawn: nothing to poll but the telemetry.
END_SLACK = 0.5  # sim s: telemetry this close to the duration means the plant is at its end
END_QUIET = 1.0  # wall s without a newer sample after that: the plant has exited
STALL_TIMEOUT = 30.0  # wall s the simulated time may stand still mid-run before giving up

log = logging.getLogger("mission")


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
        live: LiveServer | None = None,
    ) -> None:
        self.scenario = scenario
        self.live = live  # --live: the view fed by every link, closed with the run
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
        self._texts_seen: dict[int, int] = {}  # per vehicle: STATUSTEXTs looked at so far
        self._safety_told: set[str] = set()  # the plant's reports, relayed by both of a pair
        self.restarts: dict[int, int] = {}  # --on-loss restart: restarts per vehicle
        self.pinning = CpuPinning(self.say)  # the processes' CPUs, if pinned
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
        # The mission as a QGC WPL 110 file on the origin, for QGroundControl or MAVProxy.
        (self.out_dir / "mission.waypoints").write_text(
            format_wpl(from_ned(self.scenario.path, self.scenario.origin)),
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
            self.pinning.claim(self.scenario.ids)
        argv = self.launcher.plant(self.scenario_file, self.ports, self.options, self.fleet)
        log.info("start plant: %s", " ".join(argv))
        self.plant = procs.start("plant", argv)
        self.pinning.pin_plant(self.plant)
        for j in self.scenario.ids:
            argv = self.launcher.autopilot(
                j, self.scenario_file, self.ports, self.fleet, self.options,
                self.scenario.nominal,
            )
            argv += autopilot_spin_flag(self.pinning.spin(j))
            log.info("start autopilot %d: %s", j, " ".join(argv))
            self.pinning.pin_autopilot(procs.start(f"autopilot-{j}", argv), j)
        self.say(f"started plant and {len(self.scenario.ids)} autopilot(s)")


    def connect(self, procs: ProcessGroup, tlog: TlogWriter) -> None:
        for j in self.scenario.ids:
            host, port = self.gcs_addr[j]
            self.links[j] = VehicleLink(j, host, port, tlog, signing_key=self.key).start()
            self.links[j].add_frame_listener(self.state.on_frame, TIMED)
            if self.live is not None:
                self.links[j].add_frame_listener(self.live.feed.on_frame, LIVE_TYPES)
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
        for link in self.links.values():
            self.say(configure_vehicle(link, self.scenario, procs.check))

    def launch(self, procs: ProcessGroup) -> None:
        for link in self.links.values():
            self._arm(link, procs)
        for link in self.links.values():
            link.start_mission()
        procs.check()
        self.say("armed and started every vehicle; recording telemetry")

    def _arm(self, link: VehicleLink, procs: ProcessGroup) -> None:
        hint = "" if self.options.spawn else "; is the plant simulator running?"
        arm_vehicle(link, procs.check, hint)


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
        """A dead plant ends the run; a dead autopilot too, unless --on-loss continue. A plant
        that exited 0 has reached the duration (the normal end, which :meth:`record` takes on
        its next poll): it may do so between that poll and this check."""
        for proc in procs.unexpected_exits():
            if proc is self.plant and proc.returncode == 0:
                continue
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
        self.pinning.pin_autopilot(procs.start(proc.name, proc.argv, log_name=log_name),
                                   sysid)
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
                self.say(configure_vehicle(link, self.scenario, procs.check))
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
            self._relay_texts()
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

    def _relay_texts(self) -> None:
        """Print each new STATUSTEXT of RELAYED_TEXTS, with the vehicle's id."""
        for j, link in self.links.items():
            texts = link.statustexts
            n = len(texts)
            for _wall, _severity, text in texts[self._texts_seen.get(j, 0):n]:
                if text.startswith(safety_text.PREFIXES):
                    if text not in self._safety_told:
                        self._safety_told.add(text)
                        self.say(f"plant (via vehicle {j}): {text}")
                        if self.status is not None:
                            self.status.alert = separation_alert(self._safety_told)
                elif any(w in text for w in RELAYED_TEXTS):
                    self.say(f"vehicle {j}: {text}")
            self._texts_seen[j] = n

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
                TlogWriter(self.out_dir / "telemetry.tlog", clock="sim") as tlog,
            ):
                self.procs, self.tlog = procs, tlog
                try:
                    code, status = self._phases(procs, tlog)
                finally:
                    self._close_links()
                    procs.stop_all()
                    self.pinning.release()
                    if self.live is not None:
                        self.live.close()
            code = self._report(code, status, time.monotonic() - t0)
            log.info("%s %d", RUN_ENDED, code)
            return code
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
                                        runner=runner, plots=self.options.plots)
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


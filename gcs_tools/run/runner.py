"""One mission run, phase by phase (:class:`Run`): prepare the run folder, start the
processes or attach to running ones (:mod:`gcs_tools.run.modes`), connect, configure every
vehicle (:mod:`gcs_tools.run.configure`), arm and start, record the telemetry into the tlog until
the run's end (handling a process or vehicle lost mid-run as ``--on-loss`` says:
:mod:`gcs_tools.run.loss`), stop every child, then write the report
(:mod:`gcs_tools.results.report`).

The command line is ``gcs_tools/mission.py``; ``gcs_tools.fleet`` and ``bench`` drive runs
too.
"""

from __future__ import annotations

import json
import logging
import os
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, TextIO

from comms.mavudp import load_signing_key
from gcs_tools.link.client import LinkError, VehicleLink
from gcs_tools.link.forward import GcsForwarder
from gcs_tools.link.tlog import TlogWriter
from gcs_tools.results.live import TYPES as LIVE_TYPES
from gcs_tools.results.live import LiveServer
from gcs_tools.results.report import format_summary, write_report
from gcs_tools.run.configure import arm_vehicle, configure_vehicle
from gcs_tools.run.launch import CpuPinning, Launcher, child_env
from gcs_tools.run.loss import LossPolicy
from gcs_tools.run.modes import Attach, Spawn
from gcs_tools.run.notices import RecordNotices
from gcs_tools.run.options import (
    EXIT_FAILED,
    EXIT_OK,
    EXIT_SIGINT,
    EXIT_SIGTERM,
    POLL_PERIOD,
    RUN_ENDED,
    RunFailed,
    RunOptions,
)
from gcs_tools.run.processes import ProcessExited, ProcessGroup, Terminated, sigterm_raises
from gcs_tools.run.progress import LiveState, StatusLine
from scenario.model import Scenario
from scenario.waypoints import format_wpl, from_ned
from scenario.writer import write_scenario

FLUSH_DELAY = 0.5  # wall s the autopilots get to send their last telemetry after the plant exits

log = logging.getLogger("mission")


class Run:
    """One run of a scenario, phase by phase (prepare, start, connect, configure, launch,
    record, finish), then the report from the tlog.  Its ``mode`` starts the processes
    (:class:`Spawn`) or, with ``--no-spawn``, attaches to running vehicles (:class:`Attach`:
    no start phase, the record phase watches the telemetry instead of the plant process);
    its ``loss`` policy handles what is lost mid-run."""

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
        self.gcs_addr: dict[int, tuple[str, int]] = {}
        self.procs: ProcessGroup | None = None
        self.links: dict[int, VehicleLink] = {}
        self.tlog: TlogWriter | None = None
        self.pinning = CpuPinning(self.say)  # the processes' CPUs, if pinned
        self.key = (load_signing_key(options.signing_key)
                    if options.signing_key is not None else None)
        self.state = LiveState(scenario.ids)
        self.loss = LossPolicy(options.on_loss, self.say, self.pinning)
        self.notices = RecordNotices(self.links, self.loss.lost_ids, self.say)
        self.mode: Spawn | Attach = (
            Spawn(scenario, options, self.launcher, self.scenario_file, self.fleet,
                  self.pinning, self.loss, self.say)
            if options.spawn else Attach(scenario, options, self.state, self.loss))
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
        self.gcs_addr = self.mode.addresses()
        self.say(f"run {self.scenario.name} -> {self.out_dir} ({self.mode.describe()})")

    def connect(self, procs: ProcessGroup, tlog: TlogWriter) -> None:
        for j in self.scenario.ids:
            host, port = self.gcs_addr[j]
            self.links[j] = VehicleLink(j, host, port, tlog, signing_key=self.key).start()
            self.links[j].add_datagram_listener(self.state.on_datagram)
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
                why = self.mode.no_heartbeat(missing, self.out_dir)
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
        arm_vehicle(link, procs.check, self.mode.arm_hint)

    def _set_up_again(self, link: VehicleLink, procs: ProcessGroup) -> None:
        """A lost vehicle back (restarted, disarmed): mission, parameters, armed, started."""
        self.say(configure_vehicle(link, self.scenario, procs.check))
        self._arm(link, procs)
        link.start_mission()

    def record(self, procs: ProcessGroup) -> None:
        t0 = time.monotonic()
        self.recording = True
        if not self.options.quiet:
            self.status = StatusLine(self.state, self.scenario.duration, self.human,
                                     tty=self.options.tty, skip=self.loss.lost_ids)
        while not self.mode.ended(procs, self.links, t0):
            self.loss.check_rejoined(self.links, lambda link: self._set_up_again(link, procs))
            self.notices.check(self.status)
            if self.status is not None:
                self.status.update()
            time.sleep(POLL_PERIOD)
        if self.status is not None:
            self.status.clear()
        # The plant's exit at the duration is the normal end; what the autopilots do after
        # it (wait, or exit when their plant is gone) is no longer the run's business.
        for proc in procs.processes:
            proc.stopping = True
        self.say(f"{self.mode.end_words} after {time.monotonic() - t0:.1f} s wall")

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
        phases[:0] = self.mode.first_phases(procs)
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
        if self.loss.lost:
            return EXIT_OK, f"completed; lost mid-run: {', '.join(self.loss.lost)}"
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
            "mode": self.mode.name,
            "exit_status": code,
            "wall_time_s": round(wall, 3),
            "lost": list(self.loss.lost),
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


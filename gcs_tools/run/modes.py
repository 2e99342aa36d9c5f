"""Where a run's vehicles come from, the runner's two strategies: :class:`Spawn` starts the
plant and one autopilot per vehicle (the default); :class:`Attach` (``--no-spawn``) joins
vehicles running already, possibly on other hosts, and takes the run's end from their
telemetry (:mod:`gcs_tools.run.telemetry_end`). The runner's phases are the same in both; it
asks its mode only what differs: the addresses, the start, the hints, the end."""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Mapping
from pathlib import Path

from comms.ports import gcs_port
from gcs_tools.link.client import VehicleLink
from gcs_tools.run.launch import CpuPinning, Launcher
from gcs_tools.run.loss import LossPolicy
from gcs_tools.run.options import RunOptions
from gcs_tools.run.ports import LOOPBACK, VehiclePorts, plan_ports
from gcs_tools.run.processes import ManagedProcess, ProcessExited, ProcessGroup, tail
from gcs_tools.run.progress import LiveState
from gcs_tools.run.telemetry_end import TelemetryEnd
from scenario.model import Scenario

log = logging.getLogger("mission")

Address = tuple[str, int]
Phase = tuple[str, Callable[[], None]]


class Spawn:
    """The runner starts the plant and the autopilots on this machine; the plant's exit at
    the scenario's duration ends the run, and a dead process is a loss (:class:`LossPolicy`)."""

    name = "spawn"  # summary.json's runner.mode
    arm_hint = ""
    end_words = "plant finished the run"

    def __init__(self, scenario: Scenario, options: RunOptions, launcher: Launcher,
                 scenario_file: Path, fleet: str, pinning: CpuPinning, loss: LossPolicy,
                 say: Callable[[str], None]) -> None:
        self.scenario = scenario
        self.options = options
        self.launcher = launcher
        self.scenario_file = scenario_file
        self.fleet = fleet
        self.pinning = pinning
        self.loss = loss
        self.say = say
        self.ports: dict[int, VehiclePorts] = {}
        self.plant: ManagedProcess | None = None

    def describe(self) -> str:
        return f"fleet {self.fleet}"

    def addresses(self) -> dict[int, Address]:
        """Plan every process's ports; each vehicle's GCS address."""
        self.ports = plan_ports(self.scenario.ids, self.options.ports)
        addresses = {j: (LOOPBACK, p.gcs) for j, p in self.ports.items()}
        for p in self.ports.values():
            log.info("vehicle %d ports: plant %d, gcs %d, zenoh %d",
                     p.sysid, p.plant, p.gcs, p.zenoh)
        return addresses

    def first_phases(self, procs: ProcessGroup) -> list[Phase]:
        return [("start", lambda: self.start(procs))]

    def start(self, procs: ProcessGroup) -> None:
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
            argv += self.pinning.autopilot_flags(j)
            log.info("start autopilot %d: %s", j, " ".join(argv))
            self.pinning.pin_autopilot(procs.start(f"autopilot-{j}", argv), j)
        self.say(f"started plant and {len(self.scenario.ids)} autopilot(s)")

    def no_heartbeat(self, missing: list[int], out_dir: Path) -> str:
        """Why these vehicles sent no HEARTBEAT: the last lines of their autopilots' logs."""
        return "".join(_log_tail(out_dir / f"autopilot-{j}.log") for j in missing)

    def ended(self, procs: ProcessGroup, links: Mapping[int, VehicleLink],
              started: float) -> bool:
        """The plant exited 0 (at the duration); ProcessExited if it died, and the lost
        processes handled as ``--on-loss`` says."""
        assert self.plant is not None
        if (code := self.plant.poll()) is not None:
            if code != 0:
                raise ProcessExited(self.plant)
            return True
        self.loss.check_processes(procs, self.plant)
        return False


class Attach:
    """``--no-spawn``: the vehicles run already (``--vehicle J=HOST:PORT``, else the
    contract's GCS ports on this machine); their telemetry ends the run, and one that falls
    silent is a loss."""

    name = "attach"
    arm_hint = "; is the plant simulator running?"
    end_words = "the telemetry reached the end"

    def __init__(self, scenario: Scenario, options: RunOptions, state: LiveState,
                 loss: LossPolicy) -> None:
        self.scenario = scenario
        self.options = options
        self.loss = loss
        self.end = TelemetryEnd(state, scenario.duration)
        self.gcs_addr: dict[int, Address] = {}

    def describe(self) -> str:
        return "attaching to running vehicles"

    def addresses(self) -> dict[int, Address]:
        given = {j: (host, port) for j, host, port in self.options.vehicles}
        self.gcs_addr = {j: given.get(j, (LOOPBACK, gcs_port(j))) for j in self.scenario.ids}
        return self.gcs_addr

    def first_phases(self, procs: ProcessGroup) -> list[Phase]:
        return []  # nothing to start

    def no_heartbeat(self, missing: list[int], out_dir: Path) -> str:
        return "; is `python -m autopilot` running for " + ", ".join(
            f"vehicle {j} with its GCS port at {self.gcs_addr[j][0]}:"
            f"{self.gcs_addr[j][1]}" for j in missing
        ) + "?"

    def ended(self, procs: ProcessGroup, links: Mapping[int, VehicleLink],
              started: float) -> bool:
        """The telemetry reached the duration and stopped; a vehicle silent for
        ``--loss-timeout`` is lost."""
        if self.end.reached(started):
            return True
        self._check_silent(links)
        return False

    def _check_silent(self, links: Mapping[int, VehicleLink]) -> None:
        """A vehicle that fell silent (no HEARTBEAT either) has been lost."""
        now = time.monotonic()
        for j, link in links.items():
            if j in self.loss.lost_ids or now - link.last_rx <= self.options.loss_timeout:
                continue
            host, port = self.gcs_addr[j]
            self.loss.vehicle_silent(j, (
                f"vehicle {j} ({host}:{port}): nothing received for "
                f"{self.options.loss_timeout:g} s, not even a HEARTBEAT: its autopilot "
                "stopped or the link is down"))


def _log_tail(path: Path) -> str:
    text = tail(path, 8)
    if not text:
        return f"\n  {path.name}: empty"
    return f"\n  last lines of {path.name}:\n" + "\n".join(
        "    " + s for s in text.splitlines()
    )

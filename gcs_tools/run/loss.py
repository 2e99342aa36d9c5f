"""A vehicle lost mid-run, as ``--on-loss`` says (:class:`LossPolicy`): ``abort`` the run,
``continue`` with the others, or ``restart`` the dead autopilot (at most MAX_RESTARTS times);
and a lost vehicle that heartbeats again, disarmed, is set up again so it rejoins."""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable, Mapping

from pymavlink.dialects.v20 import common as mavlink

from gcs_tools.link.client import LinkError, VehicleLink
from gcs_tools.run.launch import CpuPinning
from gcs_tools.run.options import MAX_RESTARTS, RunFailed
from gcs_tools.run.processes import ManagedProcess, ProcessExited, ProcessGroup

log = logging.getLogger("mission")


class LossPolicy:
    """What a run does with the processes and vehicles it loses: ``on_loss`` is ``"abort"``,
    ``"continue"`` or ``"restart"``. ``lost`` names them in order (the run's status);
    ``lost_ids`` are the vehicles lost now (the status line skips them)."""

    def __init__(self, on_loss: str, say: Callable[[str], None], pinning: CpuPinning) -> None:
        self.on_loss = on_loss
        self.say = say
        self.pinning = pinning  # a restarted autopilot gets its CPUs again
        self.lost: list[str] = []  # processes (or vehicles) lost mid-run under --on-loss continue
        self.lost_ids: set[int] = set()
        self.lost_at: dict[int, float] = {}  # wall time each lost vehicle was found lost
        self.restarts: dict[int, int] = {}  # --on-loss restart: restarts per vehicle

    def lose(self, sysid: int, name: str, headline: str, details: str = "") -> None:
        """Report a lost vehicle once; the others go on."""
        self.lost.append(name)
        self.lost_ids.add(sysid)
        self.lost_at[sysid] = time.monotonic()
        self.say(f"warning: {headline}; vehicle lost, the others continue")
        if details:
            log.warning("%s", details)

    def check_processes(self, procs: ProcessGroup, plant: ManagedProcess | None) -> None:
        """A dead plant ends the run; a dead autopilot too, unless --on-loss continue or
        restart. A plant that exited 0 has reached the duration (the normal end, which the
        record loop takes on its next poll): it may do so between that poll and this check."""
        for proc in procs.unexpected_exits():
            if proc is plant and proc.returncode == 0:
                continue
            if proc is plant or self.on_loss == "abort":
                raise ProcessExited(proc)
            proc.stopping = True  # reported once; the other vehicles go on
            dead = ProcessExited(proc)
            sysid = int(proc.name.rpartition("-")[2]) if proc.name.startswith("autopilot-") else 0
            self.lose(sysid, proc.name, dead.headline(), dead.details())
            if self.on_loss == "restart" and sysid:
                self._restart(procs, proc, sysid)

    def vehicle_silent(self, sysid: int, headline: str) -> None:
        """A vehicle that fell silent (attach mode): the run fails unless --on-loss continue."""
        if self.on_loss != "continue":
            raise RunFailed(headline)
        self.lose(sysid, f"vehicle-{sysid}", headline)

    def _restart(self, procs: ProcessGroup, proc: ManagedProcess, sysid: int) -> None:
        """Start the dead autopilot again, same command line; once it heartbeats,
        :meth:`check_rejoined` sets it up again."""
        n = self.restarts.get(sysid, 0) + 1
        if n > MAX_RESTARTS:
            self.say(f"warning: {proc.name} died {n} times: not restarted again")
            return
        self.restarts[sysid] = n
        log_name = f"{proc.name}.restart-{n}.log"
        self.pinning.pin_autopilot(procs.start(proc.name, proc.argv, log_name=log_name), sysid)
        self.say(f"restarting {proc.name} ({n} of {MAX_RESTARTS}; log {log_name})")

    def check_rejoined(self, links: Mapping[int, VehicleLink],
                       set_up: Callable[[VehicleLink], None]) -> None:
        """A lost vehicle heartbeats again, disarmed: its autopilot restarted (by us, by hand
        or by itself) with no mission and default parameters. ``set_up`` uploads both again,
        arms and starts it, so it rejoins the formation; a failure is reported and retried on
        its next heartbeat."""
        for j in sorted(self.lost_ids):
            link = links.get(j)
            hb = link.last_heartbeat if link is not None else None
            if (link is None or hb is None or link.last_rx <= self.lost_at.get(j, math.inf)
                    or hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED):
                continue
            self.say(f"vehicle {j} is back (HEARTBEAT, disarmed: its autopilot restarted); "
                     "uploading its mission and parameters again")
            try:
                set_up(link)
            except (LinkError, RunFailed) as e:
                self.say(f"warning: vehicle {j}: setting it up again failed: {e}")
                self.lost_at[j] = time.monotonic()
                continue
            self.lost_ids.discard(j)
            self.say(f"vehicle {j} rejoined: mission, parameters, armed, started")

"""Launching a run's processes: their command lines (:class:`Launcher`), their environment
(:func:`child_env`) and their CPUs (:class:`CpuPinning`, over :mod:`gcs_tools.run.placement`).

The runner (:mod:`gcs_tools.run.runner`) and ``gcs_tools.fleet`` start what these describe; a
test substitutes a launcher of stand-in processes.
"""

from __future__ import annotations

import logging
import os
import sys
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path

from comms import busy_wait
from comms.plant_link import UNIX_AVAILABLE
from gcs_tools.results.truth import TRUTH_FILE
from gcs_tools.run import placement
from gcs_tools.run.options import RunOptions
from gcs_tools.run.ports import LOOPBACK, VehiclePorts
from gcs_tools.run.processes import ManagedProcess

REPO_ROOT = Path(__file__).resolve().parents[2]

log = logging.getLogger("mission")


class Launcher:
    """Command lines of the child processes (a test substitutes stand-ins)."""

    def __init__(self, python: str = sys.executable) -> None:
        self.python = python

    def plant(
        self, scenario_file: Path, ports: Mapping[int, VehiclePorts], options: RunOptions,
        fleet: str = "default", linked: bool = True,
    ) -> list[str]:
        """The plant, with the acoustic medium connected to every vehicle's Zenoh endpoint.
        ``linked``: the vehicles get the scenario's links (uploaded or preset), so the medium
        sends each only its linked neighbours' records (plant_sim --medium-delivers)."""
        argv = [self.python, "-m", "plant_sim", "--scenario", str(scenario_file),
                "--fleet", fleet, "--medium-delivers", "linked" if linked else "all",
                "--truth", str(Path(scenario_file).with_name(TRUTH_FILE))]  # plant_sim.truth
        for j, p in ports.items():
            argv += ["--port", f"{j}={p.plant}", "--zenoh-connect", f"tcp/{LOOPBACK}:{p.zenoh}"]
        argv.append("--zenoh-mesh")  # with the vehicles' connects below (comms.bus)
        if options.realtime or options.speed is not None:
            argv.append("--realtime")
        if options.speed is not None:
            argv += ["--speed", f"{options.speed:g}"]
        if options.max_speed is not None:
            argv += ["--max-speed", f"{options.max_speed:g}"]
        if options.hold_timeout is not None:
            argv += ["--hold-timeout", f"{options.hold_timeout:g}"]
        return argv + _zenoh_auth(options) + ["--log-level", options.log_level]

    def autopilot(
        self,
        sysid: int,
        scenario_file: Path,
        ports: Mapping[int, VehiclePorts],
        fleet: str,
        options: RunOptions,
        nominal: Sequence[tuple[str, float]] = (),
        params: Sequence[tuple[str, float]] = (),
        gcs_bind: str | None = None,
        gcs_out: tuple[str, int] | None = None,
    ) -> list[str]:
        """``params``: the parameters to start with (gcs_tools.fleet's presets); ``gcs_bind``,
        ``gcs_out``: the autopilot's --gcs-bind and --gcs-out."""
        own = ports[sysid]
        argv = [
            self.python, "-m", "autopilot", "--sysid", str(sysid),
            "--plant-port", str(own.plant), "--gcs-port", str(own.gcs),
            "--comms", str(scenario_file), "--fleet", fleet,
            "--zenoh-listen", f"tcp/{LOOPBACK}:{own.zenoh}",
        ]  # fmt: skip
        if UNIX_AVAILABLE:  # the plant it starts beside them is on this host (comms.plant_link)
            argv += ["--plant-link", "unix"]
        # Each pair linked once (the lower id listens), so gossip can be off (comms.bus).
        for i, p in ports.items():
            if i < sysid:
                argv += ["--zenoh-connect", f"tcp/{LOOPBACK}:{p.zenoh}"]
        argv.append("--zenoh-mesh")
        for name, value in nominal:
            argv += ["--nominal", f"{name}={value!r}"]
        for name, value in params:
            argv += ["--param", f"{name}={value!r}"]
        if gcs_bind is not None:
            argv += ["--gcs-bind", gcs_bind]
        if gcs_out is not None:
            argv += ["--gcs-out", f"{gcs_out[0]}:{gcs_out[1]}"]
        if options.signing_key is not None:
            argv += ["--signing-key", str(Path(options.signing_key).resolve())]
        if options.realtime or options.speed is not None:
            # Real time: a step must not wait for a neighbour's sample (docs/protocols.md).
            argv += ["--link-wait", "0"]
        return argv + _zenoh_auth(options) + ["--log-level", options.log_level]


def _zenoh_auth(options: RunOptions) -> list[str]:
    auth = options.zenoh_auth
    return [] if auth is None else ["--zenoh-auth", str(Path(auth).resolve())]


def child_env() -> dict[str, str]:
    """PYTHONPATH with the repository first, so ``-m plant_sim`` works from the run folder;
    OPENBLAS_NUM_THREADS 1 unless the user set it: every process of a run is single-threaded
    (no BLAS call of any size), and OpenBLAS's thread pool only costs each one start-up CPU
    (0.13 s of 0.6 s for an autopilot, bench/README.md)."""
    existing = os.environ.get("PYTHONPATH")
    return {"PYTHONPATH": str(REPO_ROOT) + (os.pathsep + existing if existing else ""),
            "OPENBLAS_NUM_THREADS": os.environ.get("OPENBLAS_NUM_THREADS", "1")}


class CpuPinning:
    """The CPUs of one pinned run: the machine's CPU layout claimed for the run's length
    (:func:`placement.claim_layout`), the plan, and this process's own CPUs to go back to.

    A pin that fails only makes the run slower: it is logged, and the run goes on.
    """

    def __init__(self, say: Callable[[str], None]) -> None:
        self.say = say
        self.placement: placement.Placement | None = None  # None: the run is not pinned
        self.layout_fd: int | None = None  # claim_layout's hold, during the run
        self._own_cpus: frozenset[int] | None = None  # this process's CPUs before pinning

    def claim(self, ids: Sequence[int]) -> None:
        """Claim the layout and plan the CPUs of vehicles ``ids``; pin this process (the
        ground station). Another pinned run holding the layout leaves this run unpinned."""
        self.layout_fd = placement.claim_layout()
        if self.layout_fd is None:
            self.say("another pinned SITL run holds this machine's CPU layout: running "
                     "unpinned (--no-pin)")
            return
        self.placement = placement.plan(placement.available_cpus(), ids)
        if self.placement is None:  # too few CPUs to pin
            return
        self._own_cpus = frozenset(os.sched_getaffinity(0))
        self._pin(os.getpid(), self.placement.gcs, "ground station")

    def spin(self, sysid: int) -> float | None:
        """The busy-wait budget (s) the plan gives autopilot ``sysid`` (None: unpinned)."""
        return self.placement.spin[sysid] if self.placement is not None else None

    def autopilot_flags(self, sysid: int) -> list[str]:
        """The command-line flags the plan gives autopilot ``sysid`` (none when unpinned)."""
        flags = autopilot_spin_flag(self.spin(sysid))
        if self.placement is not None and sysid in self.placement.no_yield:
            flags.append("--no-yield")
        return flags

    def pin_plant(self, proc: ManagedProcess) -> None:
        if self.placement is not None:
            self._pin(proc.pid, self.placement.plant, "plant")

    def pin_autopilot(self, proc: ManagedProcess, sysid: int) -> None:
        if self.placement is not None:
            self._pin(proc.pid, self.placement.autopilots[sysid], proc.name)

    def release(self) -> None:
        """This process's CPUs as before the run (a caller, e.g. a test runner, goes on), and
        the machine's CPU layout free for the next run."""
        if self._own_cpus is not None:
            placement.pin(os.getpid(), self._own_cpus)
            self._own_cpus = None
        if self.layout_fd is not None and self.layout_fd >= 0:
            os.close(self.layout_fd)
        self.layout_fd = None

    def _pin(self, pid: int, cpus: frozenset[int], what: str) -> None:
        problem = placement.pin(pid, cpus)
        if problem is None:
            log.info("%s pinned to CPU %s", what, ",".join(map(str, sorted(cpus))))
        else:  # only slower: say so in the log and go on
            log.warning("could not pin %s to CPU %s: %s", what, sorted(cpus), problem)


def autopilot_spin_flag(spin: float | None) -> list[str]:
    """``--spin-us`` for an autopilot's command line, unless the user set $SITL_SPIN_US (their
    one budget for every process) or the run is not pinned."""
    if spin is None or busy_wait.SPIN_ENV in os.environ:
        return []
    return ["--spin-us", f"{spin * 1e6:g}"]

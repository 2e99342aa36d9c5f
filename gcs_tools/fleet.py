"""``python -m gcs_tools.fleet SCENARIO``: start the plant and one autopilot per vehicle, as
mission.py starts them, but nothing else: no upload, no arming, no recording.

For a ground station of your own (``gcs_tools/mission.py SCENARIO --no-spawn``, MAVProxy,
QGroundControl, a pymavlink script): it prints each vehicle's GCS address and the matching
``mission.py --no-spawn`` command, then waits until the plant exits (at the scenario's
duration once every vehicle is armed and in AUTO), Ctrl-C or SIGTERM, and stops every process
it started (each also dies with it if it is killed: gcs_tools.processes). The process logs go
to ``--out`` (default: a temporary folder, kept).
"""

from __future__ import annotations

import argparse
import signal
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path
from types import TracebackType

from comms.config import ConfigError
from gcs_tools.argtypes import positive_float
from gcs_tools.launch import REPO_ROOT, Launcher, child_env
from gcs_tools.ports import LOOPBACK, PortMode, VehiclePorts, plan_ports
from gcs_tools.processes import (
    ManagedProcess,
    ProcessExited,
    ProcessGroup,
    Terminated,
    sigterm_raises,
)
from gcs_tools.run_options import RunOptions
from scenario.loader import load_scenario
from scenario.model import Scenario


class Fleet:
    """The plant and the autopilots of a scenario (a context manager: stopped on exit)."""

    def __init__(self, scenario_file: Path, out_dir: Path, ports: PortMode = "contract",
                 realtime: bool = False, speed: float | None = None,
                 fleet: str | None = None) -> None:
        self.scenario_file = Path(scenario_file).resolve()
        self.scenario: Scenario = load_scenario(self.scenario_file)
        self.out_dir = Path(out_dir)
        self.options = RunOptions(ports=ports, realtime=realtime, speed=speed)
        self.fleet = fleet or f"{self.scenario.name}-fleet"
        self.ports: dict[int, VehiclePorts] = plan_ports(self.scenario.ids, ports)
        self.procs = ProcessGroup(self.out_dir, cwd=self.out_dir, env=child_env())
        self.plant: ManagedProcess | None = None

    @property
    def gcs(self) -> dict[int, tuple[str, int]]:
        """Each vehicle's GCS address."""
        return {j: (LOOPBACK, p.gcs) for j, p in self.ports.items()}

    def start(self) -> Fleet:
        self.out_dir.mkdir(parents=True, exist_ok=True)
        launcher = Launcher()
        self.plant = self.procs.start(
            "plant", launcher.plant(self.scenario_file, self.ports, self.options))
        for j in self.scenario.ids:
            argv = launcher.autopilot(j, self.scenario_file, self.ports, self.fleet,
                                      self.options, self.scenario.nominal)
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


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m gcs_tools.fleet",
        description="Start the plant and the autopilots of a scenario for another ground "
        "station (nothing is uploaded or armed); stop them on Ctrl-C.",
    )
    ap.add_argument("scenario", type=Path)
    ap.add_argument("--out", type=Path, help="folder for the process logs")
    ap.add_argument("--ports", choices=("contract", "auto"), default="contract")
    ap.add_argument("--realtime", action="store_true")
    ap.add_argument("--speed", type=positive_float, help="real-time factor (implies --realtime)")
    args = ap.parse_args(argv)
    out = args.out or Path(tempfile.mkdtemp(prefix="fleet-"))
    try:
        fleet = Fleet(args.scenario, out, args.ports, args.realtime or args.speed is not None,
                      args.speed)
    except ConfigError as e:
        print(f"fleet: {args.scenario}: {e}", file=sys.stderr)
        return 2
    with sigterm_raises(), fleet:
        for j, (host, port) in fleet.gcs.items():
            print(f"vehicle {j}: GCS udp {host}:{port} (e.g. mavproxy.py --master "
                  f"udpout:{host}:{port})")
        print(f"logs in {out}; run it with:\n  {' '.join(fleet.attach_command())}", flush=True)
        try:
            while fleet.plant is not None and fleet.plant.poll() is None:
                fleet.check()
                time.sleep(0.2)
        except ProcessExited as e:
            print(f"fleet: {e}", file=sys.stderr)
            return 1
        except KeyboardInterrupt:
            return 0
        except Terminated:
            return 128 + signal.SIGTERM
    return 0 if fleet.plant is None or fleet.plant.returncode == 0 else 1


if __name__ == "__main__":
    sys.exit(main())

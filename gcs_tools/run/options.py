"""What a mission run is asked to do (:class:`RunOptions`), its exit statuses, and the
error a failed phase raises: shared by the runner (:mod:`gcs_tools.run.runner`), the launcher
(:mod:`gcs_tools.run.launch`) and the command lines (``mission.py``, ``gcs_tools.fleet``)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from gcs_tools.run.ports import PortMode

EXIT_OK = 0
EXIT_FAILED = 1
EXIT_CONFIG = 2
EXIT_SIGINT = 130
EXIT_SIGTERM = 143

RUN_ENDED = "run ended: exit status"
"""mission.log's last line, followed by the exit status (gcs_tools.monitor --run reads it)."""

HEARTBEAT_TIMEOUT = 30.0  # wall s for every autopilot to come up
POLL_PERIOD = 0.1  # wall s between process checks (and between retries of a GCS step)
LOSS_TIMEOUT = 5.0  # wall s without any message from a vehicle (HEARTBEAT is 1 Hz): lost
MAX_RESTARTS = 3  # --on-loss restart: restarts of one vehicle's autopilot per run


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
    zenoh_auth: Path | None = None  # the fleet's Zenoh credentials (comms.zenoh_auth)
    spawn: bool = True  # False: --no-spawn, attach to vehicles running already
    vehicles: tuple[tuple[int, str, int], ...] = ()  # --vehicle J=HOST:PORT (with --no-spawn)
    json: bool = False  # the summary as JSON on stdout, nothing else there
    gcs_out: tuple[str, int] | None = None  # relay everything received to this address
    tty: bool | None = None  # redraw the status line in place (None: if the stream is a TTY)
    report: bool = True  # write telemetry.csv, summary.json and the plots
    plots: bool = True  # the report's plots too (--no-plots: CSV and summary only)
    loss_timeout: float = LOSS_TIMEOUT  # --no-spawn: silence after which a vehicle is lost
    pin: bool = True  # pin the processes to CPUs (gcs_tools.run.placement); --no-pin
    hold_timeout: float | None = None  # the plant's --hold-timeout (None: the plant's default)


class RunFailed(RuntimeError):
    """A phase of the run failed; the message says which and why."""

"""``python -m gcs_tools.monitor``: live telemetry of running vehicles (pymavlink).

Attaches to each vehicle's GCS port like any ground station (a HEARTBEAT a second; the
autopilot answers every peer), sends nothing else, and prints what arrives: one refreshed
table on a terminal, or a block of plain lines every ``--interval`` seconds otherwise, plus
every STATUSTEXT as it comes. It changes nothing on the vehicles, so it can watch a mission
that ``gcs_tools/mission.py`` runs (best with ``--realtime``; lockstep runs are fast).

Which vehicles: ``--vehicle J=HOST:PORT`` (repeatable), or ``--run DIR`` (the ports a
mission.py run logged in DIR/mission.log, e.g. with ``--ports auto``), or by default the
contract's GCS ports 127.0.0.1:14540+J-1 for J in ``--ids`` (default 1-8: those that answer
are shown). With ``--run DIR`` it says so and exits 0 when that run has finished (mission.log's
last line, ``run ended: exit status N``), at the start or while it watches.
"""

from __future__ import annotations

import argparse
import json
import math
import re
import signal
import sys
import threading
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path
from typing import TextIO

from pymavlink.dialects.v20 import common as mavlink

from comms.flight_modes import mode_name
from comms.ports import gcs_port
from gcs_tools.link.argtypes import positive_float, vehicle_address
from gcs_tools.link.client import VehicleLink
from gcs_tools.link.tlog import TlogWriter
from gcs_tools.run.options import RUN_ENDED
from gcs_tools.run.ports import LOOPBACK
from gcs_tools.run.processes import Terminated, sigterm_raises, tail

SILENT_AFTER = 3.0  # wall s without a message before a vehicle is shown as silent
_PORTS_LINE = re.compile(r"vehicle (\d+) ports: plant \d+, gcs (\d+)")


@dataclass
class View:
    """What the monitor knows of one vehicle (updated from its link's receive thread)."""

    sysid: int
    address: tuple[str, int]
    mode: str = "-"
    armed: bool | None = None
    t: float = math.nan
    pos: tuple[float, float, float] = (math.nan, math.nan, math.nan)
    speed: float = math.nan
    yaw_deg: float = math.nan
    values: dict[str, float] = field(default_factory=dict)  # NAMED_VALUE_FLOAT by name
    wp: str = "-"
    received: int = 0
    last_rx: float = math.nan  # monotonic
    texts: deque[str] = field(default_factory=lambda: deque(maxlen=5))

    def on_message(self, msg: mavlink.MAVLink_message) -> None:
        self.received += 1
        self.last_rx = time.monotonic()
        mtype = msg.get_type()
        if mtype == "HEARTBEAT" and msg.get_srcComponent() == 1:
            self.mode = mode_name(msg.custom_mode)
            self.armed = bool(msg.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
        elif mtype == "LOCAL_POSITION_NED":
            self.t = msg.time_boot_ms * 1e-3
            self.pos = (msg.x, msg.y, msg.z)
            self.speed = math.sqrt(msg.vx * msg.vx + msg.vy * msg.vy + msg.vz * msg.vz)
        elif mtype == "ATTITUDE":
            self.yaw_deg = math.degrees(msg.yaw) % 360.0
        elif mtype == "NAMED_VALUE_FLOAT":
            self.values[msg.name] = msg.value
        elif mtype == "MISSION_CURRENT":
            self.wp = f"{msg.seq}/{msg.total}"
        elif mtype == "STATUSTEXT":
            self.texts.append(msg.text)


COLUMNS = ("veh", "mode", "arm", "t s", "north m", "east m", "depth m", "speed", "hdg",
           "|e| m", "e_y m", "e_z m", "x m", "u_c", "form m", "wp", "rx/lost", "msgs", "age s")
WIDTHS = (3, 6, 3, 7, 8, 8, 7, 5, 5, 7, 7, 7, 8, 5, 7, 5, 9, 6, 5)


def _f(value: float, fmt: str) -> str:
    return "-" if value is None or math.isnan(value) else format(value, fmt)


def row(v: View, now: float) -> list[str]:
    val = v.values.get
    e_y, e_z = val("e_y", math.nan), val("e_z", math.nan)
    rx, lost = val("lnk_rx", math.nan), val("lnk_lost", math.nan)
    age = now - v.last_rx
    return [
        str(v.sysid), v.mode, "-" if v.armed is None else ("yes" if v.armed else "no"),
        _f(v.t, ".1f"), _f(v.pos[0], ".1f"), _f(v.pos[1], ".1f"), _f(v.pos[2], ".1f"),
        _f(v.speed, ".2f"), _f(v.yaw_deg, ".0f"), _f(math.hypot(e_y, e_z), ".2f"),
        _f(e_y, ".2f"), _f(e_z, ".2f"), _f(val("x_along", math.nan), ".1f"),
        _f(val("u_c", math.nan), ".2f"), _f(val("form_err", math.nan), ".2f"), v.wp,
        "-" if math.isnan(rx) else f"{rx:.0f}/{lost:.0f}", str(v.received),
        "silent" if age > SILENT_AFTER else _f(age, ".1f"),
    ]  # fmt: skip


def table(views: Sequence[View], now: float) -> list[str]:
    def fmt(cells: Sequence[str]) -> str:
        return " ".join(c.rjust(w) for c, w in zip(cells, WIDTHS, strict=True))

    return [fmt(COLUMNS)] + [fmt(row(v, now)) for v in views]


class Monitor:
    """Links to every vehicle and the periodic output."""

    def __init__(self, addresses: dict[int, tuple[str, int]], out: TextIO,
                 tty: bool, tlog: TlogWriter | None = None) -> None:
        self.views = {j: View(j, a) for j, a in addresses.items()}
        self.links = {j: VehicleLink(j, h, p, tlog) for j, (h, p) in addresses.items()}
        self.out = out
        self.tty = tty
        self._lock = threading.Lock()
        self._pending: list[str] = []  # STATUSTEXT lines not printed yet (line mode)
        for j, link in self.links.items():
            link.add_listener(self.views[j].on_message)
            link.add_listener(lambda m, j=j: self._on_text(j, m))

    def _on_text(self, sysid: int, msg: mavlink.MAVLink_message) -> None:
        if msg.get_type() == "STATUSTEXT":
            with self._lock:
                self._pending.append(f"{datetime.now():%H:%M:%S} vehicle {sysid}: {msg.text}")

    def heard(self) -> list[View]:
        return [v for v in self.views.values() if v.received]

    def render(self) -> None:
        now = time.monotonic()
        views = self.heard()
        with self._lock:
            texts, self._pending = self._pending, []
        stamp = f"{datetime.now():%H:%M:%S}"
        if self.tty:
            lines = [f"gcs_tools.monitor {stamp}: {len(views)} of {len(self.views)} vehicle(s) "
                     "answering (Ctrl-C to quit)", ""]
            lines += table(views, now) if views else ["(no vehicle has answered yet)"]
            recent = [f"vehicle {v.sysid}: {t}" for v in views for t in v.texts]
            lines += ["", "recent STATUSTEXT:", *recent[-8:]] if recent else []
            self.out.write("\x1b[H\x1b[2J" + "\n".join(lines) + "\n")
        else:
            out = texts[:]
            if views:
                out += [f"{stamp} {line}" for line in table(views, now)]
            else:
                out.append(f"{stamp} no vehicle has answered yet")
            self.out.write("\n".join(out) + "\n")
        self.out.flush()

    def run(self, interval: float, duration: float | None, wait: float,
            finished: Callable[[], str | None] = lambda: None) -> int:
        """Refresh every ``interval`` s for ``duration`` s (None: until Ctrl-C); exit 1 if no
        vehicle answered within ``wait`` s; exit 0 as soon as ``finished()`` says why."""
        for link in self.links.values():
            link.start()
        t0 = time.monotonic()
        end = t0 + duration if duration is not None else math.inf
        try:
            while (now := time.monotonic()) < end:
                time.sleep(min(interval, end - now))
                self.render()
                if (ended := finished()) is not None:
                    print(f"monitor: {ended}; stopping", file=sys.stderr)
                    return 0
                if not self.heard() and time.monotonic() - t0 > wait:
                    where = ", ".join(f"{h}:{p}" for h, p in
                                      (v.address for v in self.views.values()))
                    print(f"monitor: no vehicle answered within {wait:g} s on {where}; is a "
                          "mission running? (with --ports auto use --run DIR or --vehicle)",
                          file=sys.stderr)
                    return 1
        except KeyboardInterrupt:
            pass
        except Terminated:
            return 128 + signal.SIGTERM
        finally:
            for link in self.links.values():
                link.close()
        return 0


def ports_of_run(run_dir: Path) -> dict[int, tuple[str, int]]:
    """The GCS ports a mission.py run logged (``vehicle J ports: ..., gcs P, ...``)."""
    text = (run_dir / "mission.log").read_text(encoding="utf-8", errors="replace")
    return {int(j): (LOOPBACK, int(p)) for j, p in _PORTS_LINE.findall(text)}


def run_finished(run_dir: Path) -> str | None:
    """Why the mission.py run in ``run_dir`` is over ("the run in DIR has finished: ..."),
    or None while it runs: its mission.log ends with the runner's RUN_ENDED line."""
    last = tail(run_dir / "mission.log", 1)
    if RUN_ENDED not in last:
        return None
    code = last.rsplit(RUN_ENDED, 1)[1].strip()
    status = ""
    try:
        summary = json.loads((run_dir / "summary.json").read_text(encoding="utf-8"))
        status = f", {summary['status']} at t = {summary['sim_time_s']} s"
    except (OSError, ValueError, KeyError, TypeError):
        pass
    return f"the run in {run_dir} has finished (exit status {code}{status})"


def _ids(text: str) -> list[int]:
    """'1-3,5' -> [1, 2, 3, 5]."""
    out: list[int] = []
    for part in text.split(","):
        a, _, b = part.partition("-")
        try:
            lo, hi = int(a), int(b or a)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected ids like 1-3,5, got {text!r}") from None
        out += range(lo, hi + 1)
    return out


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m gcs_tools.monitor",
        description="Live telemetry of running vehicles over their GCS ports (read only).",
    )
    ap.add_argument("--vehicle", action="append", default=[], type=vehicle_address,
                    metavar="J=HOST:PORT", help="a vehicle's GCS address (repeatable)")
    ap.add_argument("--run", type=Path, metavar="DIR",
                    help="the vehicles of a mission.py run folder (ports from its mission.log)")
    ap.add_argument("--ids", type=_ids, default=list(range(1, 9)),
                    help="vehicle ids to look for on the contract ports 14540+J-1 "
                    "(default 1-8)")
    ap.add_argument("--interval", type=positive_float, default=1.0,
                    help="wall s between refreshes (default 1)")
    ap.add_argument("--duration", type=positive_float, help="stop after this many wall s")
    ap.add_argument("--wait", type=positive_float, default=10.0,
                    help="give up (exit 1) if no vehicle answered within this many s")
    ap.add_argument("--lines", action="store_true",
                    help="plain periodic lines even on a terminal")
    ap.add_argument("--tlog", type=Path, help="also record everything received to this tlog")
    args = ap.parse_args(argv)
    if args.vehicle:
        addresses = {j: (h, p) for j, h, p in args.vehicle}
    elif args.run is not None:
        try:
            addresses = ports_of_run(args.run)
        except OSError as e:
            print(f"monitor: {e}", file=sys.stderr)
            return 2
        if (ended := run_finished(args.run)) is not None:
            print(f"monitor: {ended}: nothing to watch (its report: python -m "
                  f"gcs_tools.report {args.run})", file=sys.stderr)
            return 0
        if not addresses:
            print(f"monitor: no vehicle ports in {args.run / 'mission.log'}", file=sys.stderr)
            return 2
    else:
        addresses = {j: (LOOPBACK, gcs_port(j)) for j in args.ids}
    tty = sys.stdout.isatty() and not args.lines
    finished = (lambda: run_finished(args.run)) if args.run is not None and not args.vehicle \
        else (lambda: None)
    # SIGTERM ends it as Ctrl-C does: the links closed, the tlog flushed (exit 143).
    with sigterm_raises():
        if args.tlog is not None:
            with TlogWriter(args.tlog) as tlog:
                return Monitor(addresses, sys.stdout, tty, tlog).run(
                    args.interval, args.duration, args.wait, finished)
        return Monitor(addresses, sys.stdout, tty).run(args.interval, args.duration, args.wait,
                                                       finished)

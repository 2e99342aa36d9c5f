"""QGC WPL 110 waypoint files (the text format of QGroundControl, Mission Planner and
MAVProxy's ``wp load`` / ``wp save``).

The first line is ``QGC WPL 110``; then one item per line, tab (or space) separated::

    INDEX CURRENT FRAME COMMAND PARAM1 PARAM2 PARAM3 PARAM4 X/LAT Y/LON Z/ALT AUTOCONTINUE

This project's missions are lines of the formation reference point, so every item must be
``MAV_CMD_NAV_WAYPOINT`` (16) in ``MAV_FRAME_LOCAL_NED`` (1: x north, y east, z down, m) or
a global frame (0 ``MAV_FRAME_GLOBAL``, 3 ``MAV_FRAME_GLOBAL_RELATIVE_ALT``, 5 and 6 their
``_INT`` forms: latitude, longitude in degrees, altitude in metres, negative below the
surface, as ArduSub does).

**Item 0 is a waypoint like every other one.** ArduPilot keeps its home position in item 0,
and files saved for ArduPilot carry it there; our autopilot has no home item (home is the
scenario's origin, reported as ``HOME_POSITION``) and MAVProxy's ``wp load`` uploads every
line, item 0 included, so the same file means the same mission whether MAVProxy uploads it
or a scenario names it (``path: FILE``). Delete such a home line (and renumber) if it is not
meant as the start of the first line; the file's ``CURRENT`` column is ignored.

Global items are converted to local NED exactly as the autopilot converts them
(:meth:`comms.mission_item.MissionItem.to_ned` on the scenario's origin, a tangent
plane: :mod:`geometry.geodesy`), so ``path: FILE`` and a MAVProxy upload of FILE give the
same lines.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

from pymavlink.dialects.v20 import common as mavlink

from comms.mission_item import GLOBAL_FRAMES, MissionItem, check_item
from geometry.geodesy import Origin

M = mavlink
HEADER = "QGC WPL 110"
EXPORT_FRAME = M.MAV_FRAME_GLOBAL_RELATIVE_ALT  # frame 3, what MAVProxy and QGC write


class WaypointFileError(ValueError):
    """A waypoint file that cannot be a mission; the message names the line."""


@dataclass(frozen=True)
class WplItem:
    """One line of a QGC WPL 110 file."""

    index: int
    current: int
    frame: int
    command: int
    params: tuple[float, float, float, float]
    x: float
    y: float
    z: float
    autocontinue: int = 1

    def mission_item(self) -> MissionItem:
        return MissionItem(self.index, self.frame, self.command, self.x, self.y, self.z)


def _int(text: str, what: str, line: int) -> int:
    try:
        return int(float(text)) if float(text).is_integer() else int(text)
    except ValueError:
        raise WaypointFileError(f"line {line}: {what} {text!r} is not an integer") from None


def _float(text: str, what: str, line: int) -> float:
    try:
        return float(text)
    except ValueError:
        raise WaypointFileError(f"line {line}: {what} {text!r} is not a number") from None


def parse_wpl(text: str) -> list[WplItem]:
    """The items of a QGC WPL 110 text, checked for what this project can fly."""
    lines = text.splitlines()
    if not lines or lines[0].strip() != HEADER:
        first = lines[0].strip()[:40] if lines else ""
        raise WaypointFileError(f"line 1: expected {HEADER!r}, got {first!r}")
    items: list[WplItem] = []
    for n, raw in enumerate(lines[1:], start=2):
        if not raw.strip():
            continue
        cols = raw.split()
        if len(cols) != 12:
            raise WaypointFileError(f"line {n}: expected 12 columns, got {len(cols)}")
        item = WplItem(
            index=_int(cols[0], "index", n),
            current=_int(cols[1], "current", n),
            frame=_int(cols[2], "frame", n),
            command=_int(cols[3], "command", n),
            params=tuple(_float(c, f"param{k + 1}", n) for k, c in enumerate(cols[4:8])),
            x=_float(cols[8], "x/latitude", n),
            y=_float(cols[9], "y/longitude", n),
            z=_float(cols[10], "z/altitude", n),
            autocontinue=_int(cols[11], "autocontinue", n),
        )  # type: ignore[arg-type]
        if item.index != len(items):
            raise WaypointFileError(
                f"line {n}: index {item.index}, expected {len(items)} (items are numbered "
                "0, 1, 2 ... in order)"
            )
        bad = check_item(item.mission_item())
        if bad is not None:
            name = M.enums["MAV_MISSION_RESULT"][bad[0]].name
            raise WaypointFileError(f"line {n}: {bad[1]} ({name}); only MAV_CMD_NAV_WAYPOINT "
                                    "(16) in frame 0, 1, 3, 5 or 6")
        items.append(item)
    return items


def read_wpl(path: Path | str) -> list[WplItem]:
    """Read and check a waypoint file (OSError if unreadable, WaypointFileError if bad)."""
    return parse_wpl(Path(path).read_text(encoding="utf-8"))


def to_ned(items: Iterable[WplItem], origin: Origin) -> list[tuple[float, float, float]]:
    """Local NED points (m) of the items, global ones on ``origin`` as the autopilot does."""
    return [item.mission_item().to_ned(origin) for item in items]


def from_ned(points: Sequence[Sequence[float]], origin: Origin,
             frame: int = EXPORT_FRAME) -> list[WplItem]:
    """Items for NED points: global ``frame`` on ``origin`` (the inverse of :func:`to_ned`)
    or ``MAV_FRAME_LOCAL_NED``."""
    items = []
    for k, (n, e, d) in enumerate(points):
        x, y, z = origin.to_geodetic(n, e, d) if frame in GLOBAL_FRAMES else (n, e, d)
        items.append(WplItem(k, int(k == 0), frame, M.MAV_CMD_NAV_WAYPOINT,
                             (0.0, 0.0, 0.0, 0.0), x, y, z))
    return items


def format_wpl(items: Iterable[WplItem]) -> str:
    """QGC WPL 110 text (degrees with 8 decimals: about a millimetre)."""
    out = [HEADER]
    for it in items:
        cols = [str(it.index), str(it.current), str(it.frame), str(it.command),
                *(f"{p:.6f}" for p in it.params), f"{it.x:.8f}", f"{it.y:.8f}", f"{it.z:.6f}",
                str(it.autocontinue)]  # fmt: skip
        out.append("\t".join(cols))
    return "\n".join(out) + "\n"

"""Live state of a running mission from the vehicles' telemetry, and the status line drawn
from it (simulated time, real-time factor, worst cross-track and formation errors).

:class:`LiveState` is a :class:`~gcs_tools.link.client.VehicleLink` datagram listener (it reads
the few fields it needs from the raw frames, no message objects): it keeps each vehicle's
latest simulated time (``time_boot_ms``) and its reported ``e_y``, ``e_z`` and ``xi``
(``NAMED_VALUE_FLOAT``, autopilot/telemetry.py). The receive threads only hold each datagram
(the newest :data:`HELD` per vehicle); the reader's first question reads them: the status line
and the end-of-run check ask a few times a second, the telemetry comes a hundred times a second
per vehicle, and reading it in the receive threads cost the lockstep 1.8 % of its speed
(bench/README.md, "sixth session"). The figures of the run report are computed from the tlog
afterwards.

On a terminal the line is redrawn in place about once a second of wall time; otherwise
(a log file, a pipe) a plain line is printed each time the simulated time passes another
tenth of the scenario's duration, so a log gets about ten of them.
"""

from __future__ import annotations

import math
import struct
import threading
import time
from collections import deque
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import TextIO

from pymavlink.dialects.v20 import common as mavlink

from gcs_tools.link.tlog import SIM_TIME_IDS

TTY_PERIOD = 1.0  # wall s between redraws on a terminal
RATE_WINDOW = 5.0  # wall s over which the real-time factor is measured
LINES = 10  # plain lines per run when not on a terminal
_NVF_ID = mavlink.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT
_VALUE = struct.Struct("<f")  # NAMED_VALUE_FLOAT's value, after its time_boot_ms
_WATCHED = {b"e_y": "e_y", b"e_z": "e_z", b"xi": "xi"}


@dataclass
class VehicleState:
    t: float = math.nan  # latest simulated time seen, s
    e_y: float = math.nan
    e_z: float = math.nan
    xi: float = math.nan
    wall_advanced: float = math.nan  # monotonic wall s when t last increased
    # Recent (time_boot_ms, xi): the formation error compares samples of one instant (at
    # 2 m/s, samples 0.1 s apart differ by 0.2 m), and the vehicles' arrive interleaved.
    xi_history: deque[tuple[int, float]] = field(default_factory=lambda: deque(maxlen=50))


HELD = 32
"""Datagrams held per vehicle until the state is read (older ones are dropped unread: the state
is the newest telemetry's, the xi history what these held)."""


@dataclass
class LiveState:
    """Latest telemetry of every vehicle (held by the links' receive threads, read by the
    first question after: module docstring)."""

    ids: Iterable[int]
    clock: Callable[[], float] = time.monotonic
    _vehicles: dict[int, VehicleState] = field(init=False)

    def __post_init__(self) -> None:
        self._vehicles = {j: VehicleState() for j in self.ids}
        # (wall s it came, datagram, its frames): deque appends and pops are atomic
        self._held: dict[int, deque[tuple[float, bytes, list[tuple[int, int, int]]]]] = {
            j: deque(maxlen=HELD) for j in self._vehicles}
        self._lock = threading.Lock()

    @property
    def vehicles(self) -> dict[int, VehicleState]:
        """Each vehicle's state, with every datagram held so far read."""
        self._absorb()
        return self._vehicles

    def on_datagram(self, sysid: int, data: bytes, spans: list[tuple[int, int, int]]) -> None:
        """Hold one datagram of vehicle ``sysid`` (the transport's datagram listener, in its
        receive thread): read at the next question."""
        held = self._held.get(sysid)
        if held is not None:
            held.append((self.clock(), data, spans))

    def _absorb(self) -> None:
        with self._lock:
            for sysid, held in self._held.items():
                v = self._vehicles[sysid]
                while held:
                    self._read(v, *held.popleft())

    @staticmethod
    def _read(v: VehicleState, wall: float, data: bytes,
              spans: list[tuple[int, int, int]]) -> None:
        """One datagram into ``v``: the newest time of its streams that carry one
        (``time_boot_ms`` leads their payload), the watched NAMED_VALUE_FLOATs in order."""
        newest = -1
        for a, _b, msg_id in spans:
            if msg_id not in SIM_TIME_IDS:
                continue
            n = data[a + 1]  # payload length, trailing zero bytes cut (MAVLink 2)
            t_ms = int.from_bytes(data[a + 10:a + 10 + min(n, 4)], "little")
            if t_ms > newest:
                newest = t_ms
            if msg_id == _NVF_ID and n > 8:  # a named one: its value is whole
                name = _WATCHED.get(data[a + 18:a + 10 + n].rstrip(b"\0"))
                if name is not None:
                    value = _VALUE.unpack_from(data, a + 14)[0]
                    setattr(v, name, value)
                    if name == "xi":
                        v.xi_history.append((t_ms, value))
        if newest >= 0:
            t = newest * 1e-3
            if not t <= v.t:  # also when v.t is still NaN
                v.t = t
                v.wall_advanced = wall

    def sim_time(self) -> float:
        """The latest simulated time any vehicle reported (NaN before any)."""
        ts = [v.t for v in self.vehicles.values() if not math.isnan(v.t)]
        return max(ts) if ts else math.nan

    def last_advance(self) -> float:
        """Wall time (monotonic) at which the simulated time last advanced (NaN: never)."""
        ws = [v.wall_advanced for v in self.vehicles.values() if not math.isnan(v.wall_advanced)]
        return max(ws) if ws else math.nan

    def worst_cross_track(self, skip: Iterable[int] = ()) -> tuple[float, int | None]:
        """(max |(e_y, e_z)|, its vehicle) over the vehicles that reported one."""
        worst, who = math.nan, None
        for j, v in self.vehicles.items():
            e = math.hypot(v.e_y, v.e_z)
            if j not in skip and not math.isnan(e) and not e <= worst:
                worst, who = e, j
        return worst, who

    def formation_error(self, skip: Iterable[int] = ()) -> float:
        """Spread of xi_j at the latest instant every vehicle has reported (NaN with fewer
        than two vehicles, or no common instant yet)."""
        vehicles = self.vehicles
        with self._lock:
            hist = [dict(v.xi_history) for j, v in vehicles.items()
                    if j not in skip and v.xi_history]  # fmt: skip
        if len(hist) < 2:
            return math.nan
        common = set(hist[0]).intersection(*hist[1:])
        if not common:
            return math.nan
        latest = max(common)
        xi = [h[latest] for h in hist]
        return max(xi) - min(xi)


class StatusLine:
    """Draws the status of a :class:`LiveState` on ``stream`` (see the module docstring)."""

    def __init__(self, state: LiveState, duration: float, stream: TextIO,
                 tty: bool | None = None, clock: Callable[[], float] = time.monotonic,
                 skip: set[int] | None = None) -> None:
        self.state = state
        self.duration = duration
        self.stream = stream
        self.tty = stream.isatty() if tty is None else tty
        self.clock = clock
        # the vehicles lost mid-run (the runner's LossPolicy.lost_ids: this very set)
        self.skip: set[int] = set() if skip is None else skip
        self.alert = ""  # shown at the end of the line, e.g. the plant's separation violations
        self._rates: deque[tuple[float, float]] = deque()
        self._next_draw = 0.0
        self._next_line = duration / LINES
        self._drawn = False

    def real_time_factor(self) -> float:
        """Simulated s per wall s over the last ``RATE_WINDOW`` s (NaN until measurable)."""
        if len(self._rates) < 2:
            return math.nan
        (w0, t0), (w1, t1) = self._rates[0], self._rates[-1]
        return (t1 - t0) / (w1 - w0) if w1 > w0 else math.nan

    def text(self) -> str:
        t = self.state.sim_time()
        rtf = self.real_time_factor()
        worst, who = self.state.worst_cross_track(self.skip)
        form = self.state.formation_error(self.skip)
        parts = [
            f"t {'-' if math.isnan(t) else format(t, '6.1f')}/{self.duration:g} s",
            f"x{rtf:4.1f}" if not math.isnan(rtf) else "x  - ",
            f"worst |e| {worst:6.2f} m (vehicle {who})" if who is not None else "worst |e|   -",
        ]
        if not math.isnan(form):
            parts.append(f"formation error {form:6.2f} m")
        if self.alert:
            parts.append(self.alert)
        return "  ".join(parts)

    def update(self) -> None:
        """Call often (e.g. every 0.1 s): redraws or prints when due."""
        now = self.clock()
        t = self.state.sim_time()
        if not math.isnan(t):
            self._rates.append((now, t))
            while len(self._rates) > 2 and now - self._rates[0][0] > RATE_WINDOW:
                self._rates.popleft()
        if self.tty:
            if now >= self._next_draw:
                self._next_draw = now + TTY_PERIOD
                self.stream.write("\r" + self.text() + "\x1b[K")
                self.stream.flush()
                self._drawn = True
        elif not math.isnan(t) and t >= self._next_line - 1e-9:
            while self._next_line <= t + 1e-9:
                self._next_line += self.duration / LINES
            self.stream.write(self.text() + "\n")
            self.stream.flush()

    def clear(self) -> None:
        """Remove the redrawn line (before other output, and at the end)."""
        if self.tty and self._drawn:
            self.stream.write("\r\x1b[K")
            self.stream.flush()
            self._drawn = False

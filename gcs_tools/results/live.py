"""The live view: the replay page (:mod:`gcs_tools.results.replay`) served on
``http://127.0.0.1:PORT/`` while a run goes on, fed by what the ground station receives.

``mission.py SCENARIO --live [PORT]`` (default 8765) and ``python -m gcs_tools.fleet SCENARIO
--live [PORT]`` start it. :class:`LiveFeed` is a frame listener of the GCS links
(:meth:`gcs_tools.link.transport.MavlinkTransport.add_frame_listener`): it keeps each vehicle's
``LOCAL_POSITION_NED`` samples (one per ``STEP_MS`` of simulated time, at most
``MAX_SAMPLES`` per vehicle: the oldest go first), its link counters (``lnk_*``) and the
STATUSTEXTs, bounded likewise. :class:`LiveServer` (stdlib ``http.server`` in a daemon thread)
answers ``/`` with the page and ``/data.json`` with the data of the page, computed from the
feed by the report's own analysis (:func:`gcs_tools.results.analysis.track_of`) and
:func:`gcs_tools.results.replay_data.replay_data`, at most once per ``MIN_PERIOD`` wall s whoever
asks; the page polls it every second. The server is closed with the run.
"""

from __future__ import annotations

import json
import struct
import threading
import time
from collections import deque
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from gcs_tools.results.analysis import RawSamples, RunLog, reference_path, track_of
from gcs_tools.results.replay import page
from gcs_tools.results.replay_data import replay_data
from scenario.model import Scenario

DEFAULT_PORT = 8765
LOOPBACK = "127.0.0.1"
TYPES = ("LOCAL_POSITION_NED", "NAMED_VALUE_FLOAT", "STATUSTEXT")
STEP_MS = 200  # simulated ms between the position samples kept (5 Hz, as the replay's)
MAX_SAMPLES = 10_000  # per vehicle and stream: 33 min of simulated time at 5 Hz
MAX_TEXTS = 500
MIN_PERIOD = 0.5  # wall s: the data is computed again at most this often
_LPN = struct.Struct("<I6f")  # LOCAL_POSITION_NED in wire order: time_boot_ms, x..vz
_NVF = struct.Struct("<If10s")  # NAMED_VALUE_FLOAT: time_boot_ms, value, name
_POS_ID = mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED
_NVF_ID = mavlink.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT
_TEXT_ID = mavlink.MAVLINK_MSG_ID_STATUSTEXT
_KEPT = frozenset({"xi", "lnk_sent", "lnk_rx", "lnk_lost", "lnk_late", "lnk_snr", "lnk_col",
                   "lnk_hd", "lnk_blk", "lnk_oor"})


def _bounded_put(d: dict[int, Any], key: int, value: Any) -> None:
    d[key] = value
    if len(d) > MAX_SAMPLES:
        del d[next(iter(d))]  # insertion order: the oldest


class LiveFeed:
    """Bounded samples of every vehicle of ``sc`` as the GCS receives them (thread-safe:
    the links' receive threads write, the server's threads read)."""

    def __init__(self, sc: Scenario, clock: Any = time.time) -> None:
        self.scenario = sc
        self.clock = clock
        self.path = reference_path(sc)
        self.raw = {v.id: RawSamples() for v in sc.vehicles}
        self.texts: deque[tuple[float, int, int, str]] = deque(maxlen=MAX_TEXTS)
        self.done = False  # the run has ended: the page stops polling
        self._lock = threading.Lock()
        self._version = 0
        self._cache: tuple[int, float, dict[str, Any]] | None = None
        self._first = self._last = float("nan")

    def on_frame(self, sysid: int, msg_id: int, payload: bytes) -> None:
        """One message of vehicle ``sysid`` (its full-length wire-order payload)."""
        r = self.raw.get(sysid)
        if r is None:
            return
        now = self.clock()
        with self._lock:
            if msg_id == _POS_ID:
                ms, *state = _LPN.unpack_from(payload)
                last = next(reversed(r.pos), None)
                if last is None or ms // STEP_MS != last // STEP_MS:
                    _bounded_put(r.pos, ms, (now, *state))
            elif msg_id == _NVF_ID:
                ms, value, raw = _NVF.unpack_from(payload)
                name = raw.rstrip(b"\0").decode("ascii", "replace")
                if name in _KEPT:
                    _bounded_put(r.named.setdefault(name, {}), ms, value)
            elif msg_id == _TEXT_ID:
                text = payload[1:51].rstrip(b"\0").decode("utf-8", "replace")
                self.texts.append((now, sysid, payload[0], text))
            else:
                return
            if self._first != self._first:  # NaN: the first message
                self._first = now
            self._last = now
            self._version += 1

    def run_log(self) -> RunLog:
        """The feed so far as the analysis' RunLog (tracks against the scenario's path)."""
        with self._lock:
            raws = {j: RawSamples(dict(r.pos), {}, {n: dict(v) for n, v in r.named.items()})
                    for j, r in self.raw.items()}  # fmt: skip
            texts = list(self.texts)
            span = (self._first, self._last)
        tracks = {v.id: track_of(v.id, raws[v.id], self.path, v.offset)
                  for v in self.scenario.vehicles}
        return RunLog(tracks, texts, span)

    def data(self) -> dict[str, Any]:
        """The page's data (replay_data of :meth:`run_log`), at most once per MIN_PERIOD."""
        now = time.monotonic()
        cache = self._cache
        if cache is not None and (cache[0] == self._version or now - cache[1] < MIN_PERIOD):
            return {**cache[2], "done": self.done}
        version = self._version
        data = replay_data(self.run_log(), self.scenario)
        data["live"] = "data.json"
        self._cache = (version, now, data)
        return {**data, "done": self.done}


class _Handler(BaseHTTPRequestHandler):
    feed: LiveFeed  # set on the subclass LiveServer makes

    def do_GET(self) -> None:  # noqa: N802 - http.server's name
        route = self.path.split("?", 1)[0]
        if route in ("/", "/index.html"):
            body = page(self.feed.data(), f"live: {self.feed.scenario.name}").encode()
            kind = "text/html; charset=utf-8"
        elif route == "/data.json":
            body = json.dumps(self.feed.data(), separators=(",", ":"),
                              allow_nan=False).encode()
            kind = "application/json"
        else:
            self.send_error(404, "the live view has / and /data.json")
            return
        self.send_response(200)
        self.send_header("Content-Type", kind)
        self.send_header("Content-Length", str(len(body)))
        self.send_header("Cache-Control", "no-store")
        self.end_headers()
        self.wfile.write(body)

    def log_message(self, format: str, *args: Any) -> None:  # noqa: A002 - the base's name
        pass  # requests are not the run's log


class LiveServer:
    """The page and its data on http://HOST:PORT/ (``port`` 0: a free one) in a daemon
    thread; :meth:`close` stops it (a context manager too). OSError if the port is taken."""

    def __init__(self, feed: LiveFeed, port: int = DEFAULT_PORT, host: str = LOOPBACK) -> None:
        self.feed = feed
        handler = type("LiveHandler", (_Handler,), {"feed": feed})
        self.httpd = ThreadingHTTPServer((host, port), handler)
        self.httpd.daemon_threads = True
        self._thread = threading.Thread(target=self.httpd.serve_forever, kwargs={
            "poll_interval": 0.2}, name="live-view", daemon=True)
        self._thread.start()

    @property
    def url(self) -> str:
        host, port = self.httpd.server_address[:2]
        return f"http://{host}:{port}/"

    def close(self) -> None:
        """Stop serving (again: nothing)."""
        if self.feed.done and not self._thread.is_alive():
            return
        self.feed.done = True
        self.httpd.shutdown()
        self.httpd.server_close()
        self._thread.join(timeout=5.0)

    def __enter__(self) -> LiveServer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def start_live(sc: Scenario, port: int) -> LiveServer:
    """A feed for ``sc`` and its server on ``port`` of the loopback address."""
    return LiveServer(LiveFeed(sc), port)


class LiveListener:
    """``fleet --live``: a ground station that only listens, for the live view of vehicles
    another ground station flies. The server binds first (:meth:`__init__`: OSError if the
    port is taken, before anything starts); :meth:`attach` then opens one link per vehicle
    that heartbeats to its GCS address (the autopilot streams its telemetry to every station
    that does, docs/INTERFACES.md) and feeds the server; :meth:`close` closes all."""

    def __init__(self, sc: Scenario, port: int) -> None:
        self.server = start_live(sc, port)
        self.links: list[Any] = []

    def attach(self, gcs: dict[int, tuple[str, int]]) -> None:
        from gcs_tools.link.client import VehicleLink

        for j, (host, gcs_port) in gcs.items():
            link = VehicleLink(j, LOOPBACK if host == "0.0.0.0" else host, gcs_port)
            link.add_frame_listener(self.server.feed.on_frame, TYPES)
            self.links.append(link.start())

    @property
    def url(self) -> str:
        return self.server.url

    def close(self) -> None:
        for link in self.links:
            link.close()
        self.server.close()

"""A small pymavlink GCS client for one vehicle (MAVLink 2, common dialect).

The autopilot binds its GCS port and answers whoever sends to it, so the link
works like pymavlink's ``udpout:HOST:PORT``: an unbound UDP socket sends to the
vehicle and receives the replies on the ephemeral port the OS gave it.  The GCS
speaks first (a HEARTBEAT at once, then one a second, as QGroundControl does).

The protocols follow https://mavlink.io/en/services/ (mission, parameter and
command microservices), with timeouts and retries; every failure is raised as a
:class:`LinkError` naming the vehicle and the step.

The dialect module is used directly (not ``mavutil``): ``mavutil`` picks MAVLink
1 or 2 from a process-wide environment variable and its parser state is not
meant to be shared between a receive thread and callers.

Receiving (issue 5): the tlog gets every frame as received; a message is decoded into a
pymavlink object only if something reads it (HEARTBEAT, STATUSTEXT, the types a protocol
exchange waits for, listeners that name their types, every message if a listener or a tap
does not). Frame listeners (:meth:`VehicleLink.add_frame_listener`) get the raw payload of the
message types they name, without an object. In a running mission nothing reads most of the
telemetry: decoding and dispatching all of it cost the SITL a seventh of its speed (the paper
mission at 46.7-48.9x with the ground station skipping its telemetry, 40.7-42.4x with it).
Datagrams that are not all whole, unsigned, CRC-valid MAVLink 2 frames of the dialect, and
every datagram of a link that checks signatures, take pymavlink's parser and are all decoded.
"""

from __future__ import annotations

import contextlib
import ipaddress
import logging
import math
import queue
import socket
import struct
import threading
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from types import TracebackType

from pymavlink.dialects.v20 import common as mavlink

from autopilot.mission_store import MissionItem
from comms import mavframe
from comms.mavudp import new_mavlink, parse_datagram
from gcs_tools.tlog import TlogWriter

log = logging.getLogger("mission")

GCS_SYSID = 255
GCS_COMPID = mavlink.MAV_COMP_ID_MISSIONPLANNER  # 190
AUTOPILOT_COMPID = mavlink.MAV_COMP_ID_AUTOPILOT1  # 1

# Scale of MISSION_ITEM_INT x/y: local frames carry metres * 1e4, global frames degrees * 1e7
# (MAVLink common.xml, MISSION_ITEM_INT).
LOCAL_INT_SCALE = 1e4
GLOBAL_INT_SCALE = 1e7
GLOBAL_FRAMES = frozenset(
    {
        mavlink.MAV_FRAME_GLOBAL,
        mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT,
        mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT,
        mavlink.MAV_FRAME_GLOBAL_INT,
        mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
        mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT,
    }
)
MISSION_TYPE = mavlink.MAV_MISSION_TYPE_MISSION
LOOPBACK_HOST = "127.0.0.1"
STATUSTEXT_LEN = 50  # bytes of text in one STATUSTEXT

DEFAULT_TIMEOUT = 1.0  # s to wait for one reply before resending
DEFAULT_RETRIES = 5  # resends before giving up
STATUSTEXT_GRACE = 0.3  # s to wait for a STATUSTEXT that explains a refusal


class LinkError(RuntimeError):
    """A GCS step failed for one vehicle."""

    def __init__(self, sysid: int, what: str) -> None:
        self.sysid = sysid
        self.what = what
        super().__init__(f"vehicle {sysid}: {what}")


class LinkTimeout(LinkError):
    """No (matching) reply within the timeout and retries."""


class MissionError(LinkError):
    """The vehicle refused a mission transfer (``result`` is the MAV_MISSION_RESULT)."""

    def __init__(self, sysid: int, what: str, result: int | None = None) -> None:
        self.result = result
        super().__init__(sysid, what)


class ParamRefused(LinkError):
    """PARAM_VALUE came back with a value other than the one set."""

    def __init__(self, sysid: int, what: str, statustexts: Sequence[str]) -> None:
        self.statustexts = list(statustexts)
        super().__init__(sysid, what)


class CommandError(LinkError):
    """COMMAND_ACK with a result other than MAV_RESULT_ACCEPTED."""

    def __init__(self, sysid: int, what: str, result: int) -> None:
        self.result = result
        super().__init__(sysid, what)


def enum_name(enum: str, value: int) -> str:
    """Symbolic name of a MAVLink enum value, e.g. MAV_MISSION_INVALID_PARAM5_X."""
    entry = mavlink.enums.get(enum, {}).get(value)
    return entry.name if entry is not None else f"{enum} {value}"


def float32(value: float) -> float:
    """``value`` rounded to IEEE single precision, as PARAM_VALUE carries it."""
    return struct.unpack("<f", struct.pack("<f", value))[0]


def receive_datagrams(sock: socket.socket, stop: threading.Event) -> Iterator[bytes]:
    """Datagrams from ``sock`` (which has a receive timeout) until ``stop`` is set; a timeout
    or an ICMP "refused" from a peer not up yet is not an error."""
    while not stop.is_set():
        try:
            yield sock.recv(65535)
        except (TimeoutError, ConnectionRefusedError):
            continue
        except OSError:
            if stop.is_set():
                return


class _UdpOut:
    """The ``file`` pymavlink's MAVLink object writes frames to."""

    def __init__(self, sock: socket.socket, address: tuple[str, int]) -> None:
        self.sock = sock
        self.address = address

    def write(self, buf: bytes | bytearray) -> None:
        # ECONNREFUSED (ICMP port unreachable) until the autopilot has bound its port.
        with contextlib.suppress(OSError):
            self.sock.sendto(bytes(buf), self.address)


class _Subscription:
    """Messages of some types from the vehicle, queued from the receive thread."""

    def __init__(self, types: frozenset[str]) -> None:
        self.types = types
        self.queue: queue.Queue[mavlink.MAVLink_message] = queue.Queue()

    def get(self, timeout: float) -> mavlink.MAVLink_message | None:
        try:
            return self.queue.get(timeout=max(0.0, timeout))
        except queue.Empty:
            return None


Listener = Callable[[mavlink.MAVLink_message], None]
FrameListener = Callable[[int, int, bytes], None]  # (sysid, msg_id, zero-padded payload)
_ALWAYS_DECODED = frozenset({mavlink.MAVLINK_MSG_ID_HEARTBEAT, mavlink.MAVLINK_MSG_ID_STATUSTEXT})
MSG_IDS = {cls.msgname: msg_id for msg_id, cls in mavlink.mavlink_map.items()}


def message_ids(types: Iterable[str]) -> frozenset[int]:
    """MAVLink message ids of message type names ("ATTITUDE", ...); unknown names raise."""
    try:
        return frozenset(MSG_IDS[t] for t in types)
    except KeyError as e:
        raise ValueError(f"unknown MAVLink message type {e.args[0]!r}") from None


class VehicleLink:
    """GCS side of the MAVLink link to the autopilot of vehicle ``sysid``.

    Every received message (from any sender) is appended to ``tlog``; messages
    from ``sysid`` also go to the protocol helpers and to registered listeners.
    """

    def __init__(
        self,
        sysid: int,
        host: str,
        port: int,
        tlog: TlogWriter | None = None,
        *,
        timeout: float = DEFAULT_TIMEOUT,
        retries: int = DEFAULT_RETRIES,
        heartbeat_period: float = 1.0,
        signing_key: bytes | None = None,
        signing_link_id: int = 0,
    ) -> None:
        self.sysid = sysid
        self.address = (host, port)
        self.tlog = tlog
        self.timeout = timeout
        self.retries = retries
        self.heartbeat_period = heartbeat_period
        self.last_heartbeat: mavlink.MAVLink_message | None = None
        self.statustexts: list[tuple[float, int, str]] = []  # (wall time, severity, text)
        self.received = 0
        self.last_rx = time.monotonic()  # of the last message from the vehicle
        self.listener_errors = 0
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.settimeout(0.1)
        if _is_loopback(host):  # replies only from this machine (an unbound socket: any address)
            self._sock.bind((LOOPBACK_HOST, 0))
        # Robust parsing: garbage becomes BAD_DATA, not an exception. With a signing key
        # (comms.mavudp) every message sent is signed and only signed ones are taken in
        # (HEARTBEAT excepted). Separate codecs for the sending threads and the receive thread:
        # both update the signing timestamp, and a lost update would repeat one (a "replay").
        self._mav = new_mavlink(GCS_SYSID, GCS_COMPID, signing_key, link_id=signing_link_id,
                                file=_UdpOut(self._sock, self.address))
        self._rx = new_mavlink(GCS_SYSID, GCS_COMPID, signing_key, link_id=signing_link_id)
        self._chunks: dict[int, list[str]] = {}  # STATUSTEXT id -> chunks so far
        self._send_lock = threading.Lock()
        self._subs_lock = threading.Lock()
        self._subs: list[_Subscription] = []
        self._listeners: list[tuple[Listener, frozenset[int] | None]] = []
        self._frame_listeners: list[tuple[FrameListener, frozenset[int]]] = []
        self._frame_ids: frozenset[int] = frozenset()  # what the frame listeners take
        self._taps: list[Listener] = []
        self._heartbeat_seen = threading.Event()
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []

    # ---- lifecycle -------------------------------------------------------------------------

    def start(self) -> VehicleLink:
        """Send the first HEARTBEAT and start the receive and heartbeat threads."""
        if self._threads:
            return self
        self.send_heartbeat()  # binds the socket's ephemeral port before recv
        for target, name in ((self._receive_loop, "rx"), (self._heartbeat_loop, "hb")):
            thread = threading.Thread(
                target=target, name=f"vehicle{self.sysid}-{name}", daemon=True
            )
            thread.start()
            self._threads.append(thread)
        return self

    def close(self) -> None:
        self._stop.set()
        for thread in self._threads:
            thread.join(timeout=2.0)
        self._threads.clear()
        self._sock.close()

    def __enter__(self) -> VehicleLink:
        return self.start()

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    def add_listener(self, listener: Listener, types: Iterable[str] | None = None) -> None:
        """Call ``listener(msg)`` (in the receive thread) for every message from the vehicle,
        or only those of ``types`` (then the others need not be decoded)."""
        self._listeners.append((listener, None if types is None else message_ids(types)))

    def add_frame_listener(self, listener: FrameListener, types: Iterable[str]) -> None:
        """Call ``listener(sysid, msg_id, payload)`` (in the receive thread) for every message
        of ``types`` from the vehicle: the payload zero-padded to its full length, in wire order
        (pymavlink's ``unpacker`` layout), with no message object built."""
        ids = message_ids(types)
        self._frame_listeners.append((listener, ids))
        self._frame_ids = self._frame_ids | ids

    def add_tap(self, tap: Listener) -> None:
        """Call ``tap(msg)`` (in the receive thread) for every message received, from any
        sender, as the tlog gets it (e.g. to forward it to another ground station)."""
        self._taps.append(tap)

    # ---- threads ---------------------------------------------------------------------------

    def send(self, msg: mavlink.MAVLink_message) -> None:
        with self._send_lock:  # MAVLink.send increments the sequence number
            self._mav.send(msg)

    def send_raw(self, frame: bytes | bytearray) -> None:
        """Send a frame as it is (another GCS's message relayed to the vehicle)."""
        with self._send_lock:
            self._mav.file.write(frame)

    def send_heartbeat(self) -> None:
        self.send(
            self._mav.heartbeat_encode(
                mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, mavlink.MAV_STATE_ACTIVE
            )
        )

    def _heartbeat_loop(self) -> None:
        while not self._stop.wait(self.heartbeat_period):
            self.send_heartbeat()

    def _receive_loop(self) -> None:
        fast = self._rx.signing.secret_key is None
        for data in receive_datagrams(self._sock, self._stop):
            now = time.time()
            spans = mavframe.frame_spans(data) if fast else None
            if spans is not None:
                self._take_frames(data, spans, now)
                continue
            for msg in parse_datagram(self._rx, data):
                self._dispatch(msg, now)
                if (msg.get_type() != "BAD_DATA" and msg.get_srcSystem() == self.sysid
                        and msg.get_msgId() in self._frame_ids):
                    self._call_frame_listeners(msg.get_msgId(), mavframe.payload_of(msg))

    def _wanted(self) -> frozenset[int] | None:
        """The message ids someone reads as objects now (None: every message)."""
        if self._taps or any(ids is None for _, ids in self._listeners):
            return None
        with self._subs_lock:
            waited = {MSG_IDS.get(t, -1) for sub in self._subs for t in sub.types}
        return _ALWAYS_DECODED.union(waited, *(ids for _, ids in self._listeners))

    def _take_frames(self, data: bytes, spans: list[tuple[int, int, int]], now: float) -> None:
        """A datagram of whole, valid, unsigned frames: tlog them as they are, decode only
        the messages someone reads (module docstring)."""
        if self.tlog is not None:
            self.tlog.write_frames([data[a:b] for a, b, _ in spans], now)
        wanted = self._wanted()
        for a, b, msg_id in spans:
            if wanted is None or msg_id in wanted:
                self._dispatch(mavframe.decode_frame(data, a, b, msg_id), now, logged=True)
            else:
                self.received += 1
                if data[a + 5] == self.sysid:
                    self.last_rx = time.monotonic()
            if msg_id in self._frame_ids and data[a + 5] == self.sysid:
                self._call_frame_listeners(msg_id, mavframe.padded_payload(data, a, b, msg_id))

    def _call_frame_listeners(self, msg_id: int, payload: bytes) -> None:
        for listener, ids in self._frame_listeners:
            if msg_id in ids:
                try:
                    listener(self.sysid, msg_id, payload)
                except Exception:
                    self.listener_errors += 1
                    if self.listener_errors == 1:
                        log.exception("vehicle %d: frame listener %r failed on message %d",
                                      self.sysid, listener, msg_id)

    def _dispatch(self, msg: mavlink.MAVLink_message, now: float, logged: bool = False) -> None:
        mtype = msg.get_type()
        if mtype == "BAD_DATA":
            return
        self.received += 1
        if self.tlog is not None and not logged:
            self.tlog.write(msg, now)
        for tap in self._taps:
            self._call(tap, msg)
        if msg.get_srcSystem() != self.sysid:
            return
        self.last_rx = time.monotonic()
        if mtype == "HEARTBEAT" and msg.get_srcComponent() == AUTOPILOT_COMPID:
            self.last_heartbeat = msg
            self._heartbeat_seen.set()
        elif mtype == "STATUSTEXT":
            text = self._statustext(msg)
            if text is not None:
                self.statustexts.append((now, msg.severity, text))
        with self._subs_lock:
            subs = [s for s in self._subs if mtype in s.types]
        for sub in subs:
            sub.queue.put(msg)
        msg_id = msg.get_msgId()
        for listener, ids in self._listeners:
            if ids is None or msg_id in ids:
                self._call(listener, msg)

    def _call(self, listener: Listener, msg: mavlink.MAVLink_message) -> None:
        """A failing listener must not stop the receive thread (and with it the tlog)."""
        try:
            listener(msg)
        except Exception:
            self.listener_errors += 1
            if self.listener_errors == 1:
                log.exception("vehicle %d: listener %r failed on %s", self.sysid, listener,
                              msg.get_type())

    def _statustext(self, msg: mavlink.MAVLink_message) -> str | None:
        """The text of a STATUSTEXT, or of the chunked one it completes (MAVLink 2: chunks of
        one ``id`` != 0 in ``chunk_seq`` order, the last shorter than 50 bytes); None while
        incomplete."""
        text_id = getattr(msg, "id", 0)
        if not text_id:
            return msg.text
        parts = self._chunks.setdefault(text_id, [])
        if msg.chunk_seq != len(parts):  # a chunk was lost: show what arrived, marked
            parts.append("...")
        parts.append(msg.text)
        if len(msg.text.encode("utf-8", "replace")) < STATUSTEXT_LEN:
            return "".join(self._chunks.pop(text_id))
        return None

    @contextlib.contextmanager
    def _subscribe(self, types: Iterable[str]) -> Iterator[_Subscription]:
        sub = _Subscription(frozenset(types))
        with self._subs_lock:
            self._subs.append(sub)
        try:
            yield sub
        finally:
            with self._subs_lock:
                self._subs.remove(sub)

    def _for_us(self, msg: mavlink.MAVLink_message) -> bool:
        """A reply addressed to this GCS (or broadcast) about the mission list."""
        target = getattr(msg, "target_system", 0)
        if target not in (0, GCS_SYSID):
            return False
        return getattr(msg, "mission_type", MISSION_TYPE) == MISSION_TYPE

    def _texts_since(self, t0: float) -> list[str]:
        return [text for (t, _sev, text) in list(self.statustexts) if t >= t0]

    def _explain(self, t0: float) -> tuple[list[str], str]:
        """STATUSTEXTs since ``t0`` (after a short wait for them) and ' (a; b)' or ''."""
        time.sleep(STATUSTEXT_GRACE)  # the explanation may follow the refusal
        texts = self._texts_since(t0)
        return texts, (f" ({'; '.join(texts)})" if texts else "")

    def _why(self, t0: float) -> str:
        return self._explain(t0)[1]

    # ---- heartbeat -------------------------------------------------------------------------

    def wait_heartbeat(self, timeout: float = 30.0) -> mavlink.MAVLink_message:
        """Block until a HEARTBEAT from the vehicle's autopilot has arrived."""
        if not self._heartbeat_seen.wait(timeout):
            raise LinkTimeout(
                self.sysid,
                f"no HEARTBEAT within {timeout:g} s on UDP {self.address[0]}:{self.address[1]}",
            )
        assert self.last_heartbeat is not None
        return self.last_heartbeat

    # ---- mission protocol ------------------------------------------------------------------

    def _item(self, seq: int, point: Sequence[float], legacy: bool) -> mavlink.MAVLink_message:
        """Waypoint ``seq`` in MAV_FRAME_LOCAL_NED: MISSION_ITEM_INT (x, y in m * 1e4) or, for a
        vehicle that asked with the legacy MISSION_REQUEST, MISSION_ITEM (x, y in m)."""
        north, east, down = point
        if legacy:
            x, y, encode = float(north), float(east), self._mav.mission_item_encode
        else:
            x, y = round(north * LOCAL_INT_SCALE), round(east * LOCAL_INT_SCALE)
            encode = self._mav.mission_item_int_encode
        return encode(self.sysid, AUTOPILOT_COMPID, seq, mavlink.MAV_FRAME_LOCAL_NED,
                      mavlink.MAV_CMD_NAV_WAYPOINT, 1 if seq == 0 else 0, 1,
                      0.0, 0.0, 0.0, 0.0, x, y, float(down), MISSION_TYPE)

    def upload_mission(self, waypoints_ned: Sequence[Sequence[float]]) -> None:
        """Upload NED waypoints (metres) as MAV_CMD_NAV_WAYPOINT items in MAV_FRAME_LOCAL_NED.

        MISSION_COUNT, then answer each MISSION_REQUEST_INT with MISSION_ITEM_INT (and a
        legacy MISSION_REQUEST with MISSION_ITEM) until MISSION_ACK.  Fails on a result
        other than MAV_MISSION_ACCEPTED, naming it.
        """
        points = [tuple(float(c) for c in p) for p in waypoints_ned]
        for p in points:
            if len(p) != 3 or not all(math.isfinite(c) for c in p):
                raise ValueError(f"waypoint {p} is not three finite numbers")
        n = len(points)
        last = self._mav.mission_count_encode(self.sysid, AUTOPILOT_COMPID, n, MISSION_TYPE)
        tries = 0
        sent_upto = -1
        t0 = time.time()
        with self._subscribe(("MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK")) as sub:
            self.send(last)
            while True:
                msg = sub.get(self.timeout)
                if msg is None:
                    tries += 1
                    if tries > self.retries:
                        stage = "MISSION_COUNT" if sent_upto < 0 else f"item {sent_upto}"
                        raise LinkTimeout(
                            self.sysid,
                            f"mission upload stalled after {stage} of {n}: no reply "
                            f"in {tries} tries of {self.timeout:g} s",
                        )
                    self.send(last)
                    continue
                if not self._for_us(msg):
                    continue
                if msg.get_type() == "MISSION_ACK":
                    if msg.type != mavlink.MAV_MISSION_ACCEPTED:
                        raise MissionError(
                            self.sysid,
                            "mission upload refused: "
                            f"{enum_name('MAV_MISSION_RESULT', msg.type)}{self._why(t0)}",
                            msg.type,
                        )
                    if sent_upto < n - 1:
                        raise MissionError(
                            self.sysid,
                            f"mission upload: MISSION_ACK after only {sent_upto + 1} of {n} items",
                        )
                    return
                seq = msg.seq
                if not 0 <= seq < n:
                    raise MissionError(self.sysid, f"mission upload: item {seq} requested of {n}")
                legacy = msg.get_type() == "MISSION_REQUEST"
                last = self._item(seq, points[seq], legacy)
                sent_upto = max(sent_upto, seq)
                tries = 0
                self.send(last)

    def download_mission(self) -> list[MissionItem]:
        """Read the vehicle's mission back (MISSION_REQUEST_LIST ... MISSION_ACK)."""
        types = ("MISSION_COUNT", "MISSION_ITEM_INT", "MISSION_ITEM", "MISSION_ACK")
        with self._subscribe(types) as sub:
            count = self._exchange(
                sub,
                self._mav.mission_request_list_encode(self.sysid, AUTOPILOT_COMPID, MISSION_TYPE),
                lambda m: m.get_type() == "MISSION_COUNT",
                "MISSION_COUNT in reply to MISSION_REQUEST_LIST",
            ).count
            items: list[MissionItem] = []
            for seq in range(count):
                msg = self._exchange(
                    sub,
                    self._mav.mission_request_int_encode(
                        self.sysid, AUTOPILOT_COMPID, seq, MISSION_TYPE
                    ),
                    lambda m, seq=seq: m.get_type() != "MISSION_COUNT" and m.seq == seq,
                    f"mission item {seq} of {count}",
                )
                items.append(_decode_item(msg))
            self.send(
                self._mav.mission_ack_encode(
                    self.sysid, AUTOPILOT_COMPID, mavlink.MAV_MISSION_ACCEPTED, MISSION_TYPE
                )
            )
        return items

    def _exchange(
        self,
        sub: _Subscription,
        request: mavlink.MAVLink_message,
        match: Callable[[mavlink.MAVLink_message], bool],
        what: str,
    ) -> mavlink.MAVLink_message:
        """Send ``request`` until a matching mission message arrives (MISSION_ACK errors raise)."""
        for _ in range(self.retries + 1):
            self.send(request)
            deadline = time.monotonic() + self.timeout
            while (msg := sub.get(deadline - time.monotonic())) is not None:
                if not self._for_us(msg):
                    continue
                if msg.get_type() == "MISSION_ACK":
                    if msg.type != mavlink.MAV_MISSION_ACCEPTED:
                        raise MissionError(
                            self.sysid,
                            f"mission download refused while waiting for {what}: "
                            f"{enum_name('MAV_MISSION_RESULT', msg.type)}",
                            msg.type,
                        )
                    continue
                if match(msg):
                    return msg
        raise LinkTimeout(
            self.sysid, f"no {what} after {self.retries + 1} tries of {self.timeout:g} s"
        )

    # ---- parameter protocol ----------------------------------------------------------------

    def _param_exchange(
        self, request: mavlink.MAVLink_message, name: str, what: str
    ) -> tuple[mavlink.MAVLink_message, list[str]]:
        """Send ``request`` until PARAM_VALUE for ``name``; also return STATUSTEXTs seen."""
        t0 = time.time()
        with self._subscribe(("PARAM_VALUE",)) as sub:
            for _ in range(self.retries + 1):
                self.send(request)
                deadline = time.monotonic() + self.timeout
                while (msg := sub.get(deadline - time.monotonic())) is not None:
                    if msg.param_id == name:
                        return msg, self._texts_since(t0)
        raise LinkTimeout(
            self.sysid,
            f"{what}: no PARAM_VALUE after {self.retries + 1} tries of {self.timeout:g} s",
        )

    def set_param(self, name: str, value: float) -> float:
        """PARAM_SET a REAL32 parameter and check the PARAM_VALUE echo; returns the value.

        A refusal (the echo keeps another value) raises :class:`ParamRefused` with any
        STATUSTEXT the vehicle sent to explain it.
        """
        if not math.isfinite(value):
            raise ValueError(f"{name} = {value}: parameter values must be finite")
        if len(name.encode("ascii")) > 16:
            raise ValueError(f"parameter name {name!r} is longer than 16 characters")
        request = self._mav.param_set_encode(
            self.sysid,
            AUTOPILOT_COMPID,
            name.encode("ascii"),
            float(value),
            mavlink.MAV_PARAM_TYPE_REAL32,
        )
        t0 = time.time()
        reply, _ = self._param_exchange(request, name, f"set {name} = {value:g}")
        if reply.param_value != float32(value):
            texts, why = self._explain(t0)
            raise ParamRefused(
                self.sysid,
                f"set {name} = {value:g} refused: still {reply.param_value:g}{why}",
                texts,
            )
        return reply.param_value

    def get_param(self, name: str) -> float:
        """PARAM_REQUEST_READ by name; the PARAM_VALUE's value."""
        request = self._mav.param_request_read_encode(
            self.sysid, AUTOPILOT_COMPID, name.encode("ascii"), -1
        )
        reply, _ = self._param_exchange(request, name, f"read {name}")
        return reply.param_value

    # ---- command protocol ------------------------------------------------------------------

    def command_long(self, command: int, *params: float, what: str | None = None) -> None:
        """COMMAND_LONG -> COMMAND_ACK (resent with confirmation+1 on timeout)."""
        what = what or enum_name("MAV_CMD", command)
        p = [float(x) for x in params] + [0.0] * (7 - len(params))
        t0 = time.time()
        with self._subscribe(("COMMAND_ACK",)) as sub:
            for confirmation in range(self.retries + 1):
                self.send(
                    self._mav.command_long_encode(
                        self.sysid, AUTOPILOT_COMPID, command, confirmation, *p
                    )
                )
                deadline = time.monotonic() + self.timeout
                while (msg := sub.get(deadline - time.monotonic())) is not None:
                    if msg.command != command:
                        continue
                    if msg.result == mavlink.MAV_RESULT_IN_PROGRESS:
                        deadline = time.monotonic() + self.timeout
                        continue
                    if msg.result == mavlink.MAV_RESULT_ACCEPTED:
                        return
                    raise CommandError(
                        self.sysid,
                        f"{what} refused: {enum_name('MAV_RESULT', msg.result)}{self._why(t0)}",
                        msg.result,
                    )
        raise LinkTimeout(
            self.sysid,
            f"{what}: no COMMAND_ACK after {self.retries + 1} tries of {self.timeout:g} s",
        )

    def arm(self) -> None:
        self.command_long(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0, what="arm")

    def disarm(self) -> None:
        self.command_long(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0.0, what="disarm")

    def start_mission(self) -> None:
        # param1 = param2 = 0: from the first item to the last (PX4 and ArduPilot read 0 so).
        self.command_long(mavlink.MAV_CMD_MISSION_START, 0.0, 0.0, what="start mission")


def _is_loopback(host: str) -> bool:
    try:
        return ipaddress.ip_address(socket.gethostbyname(host)).is_loopback
    except (OSError, ValueError):
        return False


def _decode_item(msg: mavlink.MAVLink_message) -> MissionItem:
    x, y = float(msg.x), float(msg.y)
    if msg.get_type() == "MISSION_ITEM_INT":
        scale = GLOBAL_INT_SCALE if msg.frame in GLOBAL_FRAMES else LOCAL_INT_SCALE
        x, y = x / scale, y / scale
    return MissionItem(
        msg.seq,
        msg.frame,
        msg.command,
        x,
        y,
        float(msg.z),
        (msg.param1, msg.param2, msg.param3, msg.param4),
    )

"""The GCS side of the UDP MAVLink link to one vehicle: the transport under the protocol
clients (:mod:`gcs_tools.link.protocols`), which :class:`gcs_tools.link.client.VehicleLink` joins.

The autopilot binds its GCS port and answers whoever sends to it, so the link
works like pymavlink's ``udpout:HOST:PORT``: an unbound UDP socket sends to the
vehicle and receives the replies on the ephemeral port the OS gave it.  The GCS
speaks first (a HEARTBEAT at once, then one a second as QGroundControl does; every
:data:`FIRST_CONTACT_PERIOD` until the vehicle's first HEARTBEAT, which the autopilot sends as
soon as it hears a new ground station).

The dialect module is used directly (not ``mavutil``): ``mavutil`` picks MAVLink
1 or 2 from a process-wide environment variable and its parser state is not
meant to be shared between a receive thread and callers.

Receiving: the tlog gets every frame as received; a message is decoded into a pymavlink
object only if something reads it (HEARTBEAT, STATUSTEXT, the types a protocol exchange
waits for, listeners that name their types, every message if a listener or a tap does not).
Frame listeners (:meth:`MavlinkTransport.add_frame_listener`) get the raw payload of the
message types they name, without an object: in a running mission nothing reads most of the
telemetry, and decoding all of it would cost the SITL a noticeable part of its speed
(bench/README.md). Datagrams that are not all whole, unsigned, CRC-valid MAVLink 2 frames of
the dialect, and every datagram of a link that checks signatures, take pymavlink's parser and
are all decoded.
"""

from __future__ import annotations

import contextlib
import ipaddress
import logging
import queue
import socket
import threading
import time
from collections.abc import Callable, Iterable, Iterator
from types import TracebackType
from typing import TypeVar

from pymavlink.dialects.v20 import common as mavlink

from comms import mavframe
from comms.mavudp import new_mavlink, parse_datagram
from gcs_tools.link.tlog import TlogWriter

log = logging.getLogger("mission")

GCS_SYSID = 255
GCS_COMPID = mavlink.MAV_COMP_ID_MISSIONPLANNER  # 190
AUTOPILOT_COMPID = mavlink.MAV_COMP_ID_AUTOPILOT1  # 1
LOOPBACK_HOST = "127.0.0.1"
STATUSTEXT_LEN = 50  # bytes of text in one STATUSTEXT

DEFAULT_TIMEOUT = 1.0  # s to wait for one reply before resending
DEFAULT_RETRIES = 5  # resends before giving up
STATUSTEXT_GRACE = 0.3  # s to wait for a STATUSTEXT that explains a refusal
FIRST_CONTACT_PERIOD = 0.2  # s between heartbeats until the vehicle's first
RECEIVE_BUFFER = 4 << 20  # bytes of socket receive buffer asked for (the kernel may cap it)


class LinkError(RuntimeError):
    """A GCS step failed for one vehicle."""

    def __init__(self, sysid: int, what: str) -> None:
        self.sysid = sysid
        self.what = what
        super().__init__(f"vehicle {sysid}: {what}")


class LinkTimeout(LinkError):
    """No (matching) reply within the timeout and retries."""


def enum_name(enum: str, value: int) -> str:
    """Symbolic name of a MAVLink enum value, e.g. MAV_MISSION_INVALID_PARAM5_X."""
    entry = mavlink.enums.get(enum, {}).get(value)
    return entry.name if entry is not None else f"{enum} {value}"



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


class Subscription:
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
# (sysid, datagram, its MAVLink 2 frames from the vehicle as (start, end, msg_id) spans)
DatagramListener = Callable[[int, bytes, list[tuple[int, int, int]]], None]
_ALWAYS_DECODED = frozenset({mavlink.MAVLINK_MSG_ID_HEARTBEAT, mavlink.MAVLINK_MSG_ID_STATUSTEXT})
MSG_IDS = {cls.msgname: msg_id for msg_id, cls in mavlink.mavlink_map.items()}


def message_ids(types: Iterable[str]) -> frozenset[int]:
    """MAVLink message ids of message type names ("ATTITUDE", ...); unknown names raise."""
    try:
        return frozenset(MSG_IDS[t] for t in types)
    except KeyError as e:
        raise ValueError(f"unknown MAVLink message type {e.args[0]!r}") from None


_Link = TypeVar("_Link", bound="MavlinkTransport")


class MavlinkTransport:
    """The UDP link to the autopilot of vehicle ``sysid``: socket, heartbeats, the receive
    thread, the tlog, listeners, and waiting for replies (:meth:`subscribe`).

    Every received message (from any sender) is appended to ``tlog``; messages
    from ``sysid`` also go to the protocol clients and to registered listeners.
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
        # A lockstep run at 50x sends a lot while this process may be descheduled on a busy
        # machine: a datagram dropped for a full buffer would be a row missing from the report.
        with contextlib.suppress(OSError):
            self._sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RECEIVE_BUFFER)
        if _is_loopback(host):  # replies only from this machine (an unbound socket: any address)
            self._sock.bind((LOOPBACK_HOST, 0))
        # Robust parsing: garbage becomes BAD_DATA, not an exception. With a signing key
        # (comms.mavudp) every message sent is signed and only signed ones are taken in
        # (HEARTBEAT excepted). Separate codecs for the sending threads and the receive thread:
        # both update the signing timestamp, and a lost update would repeat one (a "replay").
        self.mav = new_mavlink(GCS_SYSID, GCS_COMPID, signing_key, link_id=signing_link_id,
                                file=_UdpOut(self._sock, self.address))
        self._rx = new_mavlink(GCS_SYSID, GCS_COMPID, signing_key, link_id=signing_link_id)
        self._chunks: dict[int, list[str]] = {}  # STATUSTEXT id -> chunks so far
        self._send_lock = threading.Lock()
        self._subs_lock = threading.Lock()
        self._subs: list[Subscription] = []
        self._listeners: list[tuple[Listener, frozenset[int] | None]] = []
        self._frame_listeners: list[tuple[FrameListener, frozenset[int]]] = []
        self._frame_ids: frozenset[int] = frozenset()  # what the frame listeners take
        self._datagram_listeners: list[DatagramListener] = []
        self._taps: list[Listener] = []
        self._heartbeat_seen = threading.Event()
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []

    # ---- lifecycle -------------------------------------------------------------------------

    def start(self: _Link) -> _Link:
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

    def __enter__(self: _Link) -> _Link:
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

    def add_datagram_listener(self, listener: DatagramListener) -> None:
        """Call ``listener(sysid, data, spans)`` (in the receive thread) once per datagram
        with the vehicle's MAVLink 2 frames in it, ``spans`` their (start, end, msg_id) in
        ``data`` (payload at start + 10, its length at start + 1, trailing zeros cut). One
        call a datagram instead of one a frame: for a reader of most of the telemetry, the
        frame listener's per-frame cost was a thirtieth of the lockstep's wall time
        (bench/README.md, "sixth session")."""
        self._datagram_listeners.append(listener)

    def add_tap(self, tap: Listener) -> None:
        """Call ``tap(msg)`` (in the receive thread) for every message received, from any
        sender, as the tlog gets it (e.g. to forward it to another ground station)."""
        self._taps.append(tap)

    # ---- threads ---------------------------------------------------------------------------

    def send(self, msg: mavlink.MAVLink_message) -> None:
        with self._send_lock:  # MAVLink.send increments the sequence number
            self.mav.send(msg)

    def send_raw(self, frame: bytes | bytearray) -> None:
        """Send a frame as it is (another GCS's message relayed to the vehicle)."""
        with self._send_lock:
            self.mav.file.write(frame)

    def send_heartbeat(self) -> None:
        self.send(
            self.mav.heartbeat_encode(
                mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, mavlink.MAV_STATE_ACTIVE
            )
        )

    def _heartbeat_loop(self) -> None:
        # Until the vehicle answers, a HEARTBEAT every FIRST_CONTACT_PERIOD: an autopilot still
        # starting misses the first, and it knows a ground station only from its heartbeats.
        while not self._stop.wait(self.heartbeat_period if self._heartbeat_seen.is_set()
                                  else min(FIRST_CONTACT_PERIOD, self.heartbeat_period)):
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
                if msg.get_type() == "BAD_DATA" or msg.get_srcSystem() != self.sysid:
                    continue
                if msg.get_msgId() in self._frame_ids:
                    self._call_frame_listeners(msg.get_msgId(), mavframe.payload_of(msg))
                if self._datagram_listeners:
                    frame = bytes(msg.get_msgbuf())
                    if frame[:1] == b"\xfd":  # MAVLink 2 (a signed one keeps its header)
                        self._call_datagram_listeners(frame, [(0, len(frame), msg.get_msgId())])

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
            self.tlog.write_datagram(data, spans, now)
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
        if self._datagram_listeners:
            sysid = self.sysid
            own = [s for s in spans if data[s[0] + 5] == sysid]
            if own:
                self._call_datagram_listeners(data, own)

    def _call_datagram_listeners(self, data: bytes, spans: list[tuple[int, int, int]]) -> None:
        for listener in self._datagram_listeners:
            try:
                listener(self.sysid, data, spans)
            except Exception:
                self.listener_errors += 1
                if self.listener_errors == 1:
                    log.exception("vehicle %d: datagram listener %r failed", self.sysid,
                                  listener)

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
    def subscribe(self, types: Iterable[str]) -> Iterator[Subscription]:
        """Queue the messages of ``types`` from the vehicle while the ``with`` block runs
        (a protocol exchange waits on the queue for its reply)."""
        sub = Subscription(frozenset(types))
        with self._subs_lock:
            self._subs.append(sub)
        try:
            yield sub
        finally:
            with self._subs_lock:
                self._subs.remove(sub)

    def replies(
        self, sub: Subscription, request: mavlink.MAVLink_message
    ) -> Iterator[mavlink.MAVLink_message]:
        """Send ``request`` and yield what ``sub`` receives, sending it again after each
        ``timeout`` without a message, ``retries`` times; ends when the tries are spent."""
        for _ in range(self.retries + 1):
            self.send(request)
            deadline = time.monotonic() + self.timeout
            while (msg := sub.get(deadline - time.monotonic())) is not None:
                yield msg

    def texts_since(self, t0: float) -> list[str]:
        """The STATUSTEXTs received since wall time ``t0``."""
        return [text for (t, _sev, text) in list(self.statustexts) if t >= t0]

    def explain(self, t0: float) -> tuple[list[str], str]:
        """STATUSTEXTs since ``t0`` (after a short wait for them) and ' (a; b)' or ''."""
        time.sleep(STATUSTEXT_GRACE)  # the explanation may follow the refusal
        texts = self.texts_since(t0)
        return texts, (f" ({'; '.join(texts)})" if texts else "")

    def why(self, t0: float) -> str:
        """' (a; b)' of the STATUSTEXTs since ``t0`` (after a short wait), or ''."""
        return self.explain(t0)[1]


def _is_loopback(host: str) -> bool:
    try:
        return ipaddress.ip_address(socket.gethostbyname(host)).is_loopback
    except (OSError, ValueError):
        return False


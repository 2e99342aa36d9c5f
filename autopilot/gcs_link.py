"""The autopilot's MAVLink link to ground stations (UDP, bound on the GCS port).

The autopilot binds its GCS port and answers whoever sends to it, as PX4's SITL does: a
reply goes to the address of the request; the telemetry and ``STATUSTEXT`` go to every
ground station, i.e. every address that sent a ``HEARTBEAT`` of ``MAV_TYPE_GCS`` (as
mission.py, MAVProxy and QGroundControl do once a second) in the last ``PEER_TIMEOUT``
seconds, so several can listen at once (at most ``MAX_PEERS``: the least recently heard
one makes room for a new one). Only heartbeats make a peer: telemetry streams at the
simulated rate, 50 times faster than real time in lockstep, and must not be sent to
whatever address sent a datagram once.

Messages addressed to another system (``target_system`` not this vehicle's id and not 0,
the broadcast id) or another component (``target_component`` not 1 and not 0) are ignored,
so on a shared network a command for vehicle 2 never moves vehicle 3. This module speaks
the parameter protocol itself, hands the mission protocol to
:class:`~autopilot.mission_store.MissionServer` and commands to the vehicle.

Bad input: each datagram is parsed on its own (comms.mavudp.parse_datagram); garbage, bad
CRCs, truncated frames and unknown message ids are counted (``bad_packets``, reported as
``SYS_STATUS.errors_comm``) and otherwise ignored; at most ``MAX_DATAGRAMS_PER_POLL``
datagrams are read per call, so a flood cannot starve the plant socket of the same loop;
``STATUSTEXT`` is rate-limited (``STATUSTEXT_RATE``) so refusals triggered by a flood do not
flood the ground stations in turn.

Telemetry (:meth:`GcsLink.send_telemetry`): the streams due at a control step go out packed in
as few datagrams as ``BATCH_BYTES`` allows (as PX4 does; a MAVLink receiver takes any number of
frames per datagram). While the 10 Hz telemetry ticks come faster than one per
``TELEMETRY_HOLD`` of wall time (lockstep faster than real time), a tick's frames are held and
the next ticks' added, and the datagram leaves when it is full or its oldest frame is
``TELEMETRY_HOLD`` old: at 40x real time three ticks share a datagram. Slower (real time), each
tick leaves at once. Any other message sent first flushes what is held, so the frames keep
their sequence order on the wire (a ground station counts a sequence gap as lost packets).
Why batch: each datagram wakes the ground station, and the loopback send runs its receive path
on the sender's CPU (measured: bench/README.md).

Signing (``key``): every outgoing message is signed; incoming messages other than HEARTBEAT
must carry a valid signature with a fresh timestamp (comms.mavudp), otherwise they are
dropped, counted in ``refused_unsigned`` and reported (log and ``STATUSTEXT``) at most once
every ``REFUSED_REPORT_PERIOD`` s. With a key, only signed messages count as contact with a
ground station (``last_contact``, used by the GCS-loss failsafe): an unsigned heartbeat may
watch but does not vouch for the operator's link.
"""

from __future__ import annotations

import logging
import math
import socket
from collections.abc import Callable
from typing import Protocol

from pymavlink.dialects.v20 import common as mavlink2

from autopilot.mission_store import MissionServer
from autopilot.params import ParamStore
from comms import mavframe
from comms.mavudp import is_bad, new_mavlink, parse_datagram

M = mavlink2
PEER_TIMEOUT = 10.0  # wall s: a ground-station address is a network matter, not a simulated one
MAX_PEERS = 16
MAX_DATAGRAMS_PER_POLL = 16  # ~0.5 ms of parsing: the control step waits no longer
STATUSTEXT_RATE = 20.0  # per wall s, with a burst of as many
Outgoing = mavlink2.MAVLink_message | mavframe.Packed
REFUSED_REPORT_PERIOD = 5.0  # wall s between reports of refused unsigned messages
STATUSTEXT_LEN = 50  # bytes of text per STATUSTEXT
_MAX_DATAGRAM = 65535
BATCH_BYTES = 1200  # datagram payload limit: fits any Ethernet path MTU with IP/UDP headers
TELEMETRY_HOLD = 0.02  # wall s a telemetry frame may wait for the next ticks' (module docstring)
_PARAM_TYPE = M.MAV_PARAM_TYPE_REAL32
_OWN_COMPONENTS = (0, 1)


class Commands(Protocol):
    """What a GCS may ask of the vehicle (implemented by :class:`autopilot.vehicle.Vehicle`)."""

    def command(self, cmd: int, params: tuple[float, ...]) -> tuple[int, str | None]: ...

    def set_origin(self, lat: float, lon: float, alt: float) -> str | None: ...

    def param_changed(self, name: str) -> None: ...

    def client_message(self, msg: mavlink2.MAVLink_message) -> tuple[int, str | None] | None:
        """SET_MODE, MISSION_SET_CURRENT (autopilot.client_requests): a result to acknowledge
        as MAV_CMD_DO_SET_MODE, or None."""
        ...

    def greeting(self) -> list[mavlink2.MAVLink_message]:
        """What a newly heard ground station gets at once (e.g. the origin, once known)."""
        ...


class _TokenBucket:
    """At most ``rate`` events per second on average, ``rate`` at once (wall clock)."""

    def __init__(self, rate: float) -> None:
        self.rate = rate
        self.tokens = rate
        self.t = -math.inf

    def take(self, now: float) -> bool:
        self.tokens = min(self.rate, self.tokens + (now - self.t) * self.rate)
        self.t = now
        if self.tokens < 1.0:
            return False
        self.tokens -= 1.0
        return True


class GcsLink:
    """Parameter protocol, command dispatch and telemetry fan-out on one UDP socket."""

    def __init__(
        self,
        sysid: int,
        sock: socket.socket,
        params: ParamStore,
        mission_factory: Callable[[GcsLink], MissionServer],
        log: logging.Logger,
        key: bytes | None = None,
    ) -> None:
        self.sysid = sysid
        self.sock = sock
        self.mav = new_mavlink(sysid, 1, key)
        self.signed = key is not None
        self.params = params
        self.log = log
        self.peers: dict[object, float] = {}
        self.commands: Commands | None = None
        self.mission = mission_factory(self)
        self.bad_packets = 0
        self.refused_unsigned = 0
        self.ignored_other_target = 0
        self.dropped_statustext = 0
        self.last_contact: float | None = None  # wall s of the last message from a GCS
        self._wall = 0.0
        self._param_stream: list[int] = []
        self._param_addr: object = None
        self._text_bucket = _TokenBucket(STATUSTEXT_RATE)
        self._text_id = 0
        self._refused_reported = 0
        self._next_refused_report = 0.0
        self._held: list[bytes] = []  # telemetry frames not sent yet (send_telemetry)
        self._held_bytes = 0
        self._held_since = 0.0  # wall s of the oldest held frame
        self._last_tick = -math.inf  # wall s of the last send_telemetry
        self._told_no_streams: set[object] = set()  # addresses told REQUEST_DATA_STREAM is off

    # ------------------------------------------------------------------ sending
    def pack(self, msg: Outgoing) -> bytes:
        """Frame ``msg`` (signed when the link signs) with the next sequence number; pymavlink's
        pack() alone leaves it at 0, which breaks a GCS's packet-loss count. Unsigned frames
        take comms.mavframe (the same bytes, a quarter of the cost: telemetry is the
        autopilot's biggest sender); the telemetry streams come already serialized
        (mavframe.Packed), and become pymavlink messages only to be signed."""
        mav = self.mav
        if isinstance(msg, mavframe.Packed):
            if self.signed:
                data = mavframe.message_of(msg).pack(mav)
            else:
                data = mavframe.frame(mav.seq, mav.srcSystem, mav.srcComponent, msg.msg_id,
                                      msg.crc_extra, msg.payload)
        elif self.signed:
            data = msg.pack(mav)
        else:
            data = mavframe.frame_message(msg, mav.seq, mav.srcSystem, mav.srcComponent)
        mav.seq = (mav.seq + 1) % 256
        return data

    def send_to(self, msg: Outgoing, addr: object) -> None:
        self.flush_telemetry()
        try:
            self.sock.sendto(self.pack(msg), addr)
        except OSError as e:  # a GCS that went away must not stop the vehicle
            self.log.debug("send to %s failed: %s", addr, e)

    def broadcast(self, msg: Outgoing) -> None:
        if not self.peers:
            return
        self.flush_telemetry()
        self._to_peers(self.pack(msg))

    def _to_peers(self, data: bytes) -> None:
        for addr in list(self.peers):
            try:
                self.sock.sendto(data, addr)
            except OSError:
                pass

    def send_telemetry(self, msgs: list[Outgoing], wall: float) -> None:
        """One control step's due streams to every ground station, batched (module docstring).
        ``wall``: monotonic wall time now."""
        if not self.peers:
            self._held.clear()
            self._held_bytes = 0
            return
        fast = wall - self._last_tick < TELEMETRY_HOLD
        self._last_tick = wall
        for msg in msgs:
            frame = self.pack(msg)
            if self._held_bytes + len(frame) > BATCH_BYTES:
                self.flush_telemetry()
            if not self._held:
                self._held_since = wall
            self._held.append(frame)
            self._held_bytes += len(frame)
        if not fast or wall - self._held_since >= TELEMETRY_HOLD:
            self.flush_telemetry()

    def flush_telemetry(self, wall: float | None = None) -> None:
        """Send the held telemetry frames; with ``wall``, only if the oldest is
        ``TELEMETRY_HOLD`` old (called once per loop, so a paused run holds nothing long)."""
        if not self._held or (wall is not None and wall - self._held_since < TELEMETRY_HOLD):
            return
        data = b"".join(self._held)
        self._held.clear()
        self._held_bytes = 0
        self._to_peers(data)

    def statustext(self, severity: int, text: str) -> None:
        """Send ``text`` to every peer; longer than 50 bytes, as MAVLink 2 chunks (same non-zero
        ``id``, ``chunk_seq`` 0, 1, ..., the last chunk shorter than 50 bytes)."""
        if not self._text_bucket.take(self._wall):
            self.dropped_statustext += 1  # logged in the stats, not line by line: a flood
            self.log.debug("STATUSTEXT (over the rate limit) %s", text)
            return
        self.log.info("STATUSTEXT %s", text)
        raw = text.encode("utf-8", "replace")
        if len(raw) <= STATUSTEXT_LEN:
            self.broadcast(self.mav.statustext_encode(severity, raw))
            return
        self._text_id = self._text_id % 0xFFFF + 1
        chunks = [raw[k:k + STATUSTEXT_LEN] for k in range(0, len(raw), STATUSTEXT_LEN)]
        if len(chunks[-1]) == STATUSTEXT_LEN:
            chunks.append(b"")  # tells the receiver the text ends here
        for seq, chunk in enumerate(chunks[:256]):
            self.broadcast(self.mav.statustext_encode(severity, chunk, self._text_id, seq))

    def log_stats(self) -> None:
        self.log.info("GCS link: %d bad packets (%d refused for their signature), %d for other "
                      "targets, %d STATUSTEXT over the rate limit, %d peers", self.bad_packets,
                      self.refused_unsigned, self.ignored_other_target, self.dropped_statustext,
                      len(self.peers))

    # ------------------------------------------------------------------ receiving
    def poll(self, wall: float) -> None:
        """Read the pending datagrams (at most MAX_DATAGRAMS_PER_POLL) and act on them."""
        self._wall = wall
        for _ in range(MAX_DATAGRAMS_PER_POLL):
            try:
                data, addr = self.sock.recvfrom(_MAX_DATAGRAM)
            except (BlockingIOError, InterruptedError):
                break
            except OSError as e:
                self.log.debug("recv failed: %s", e)
                break
            for msg in parse_datagram(self.mav, data):
                if is_bad(msg):
                    self.bad_packets += 1
                    continue
                if (msg.get_msgId() == M.MAVLINK_MSG_ID_HEARTBEAT
                        and msg.type == M.MAV_TYPE_GCS):
                    self._add_peer(addr, wall)
                if not self.signed or msg._signed:
                    self.last_contact = wall
                self._dispatch(msg, addr)
        self._report_refused(wall)
        self._stream_params()
        self.mission.tick(wall)
        for addr, seen in list(self.peers.items()):
            if wall - seen > PEER_TIMEOUT:
                del self.peers[addr]

    def add_static_peer(self, addr: object) -> None:
        """A ground station that gets the telemetry from the start and is never dropped
        (``--gcs-out``: QGroundControl waiting on UDP 14550 for a vehicle to speak first)."""
        self.peers[addr] = math.inf

    def _add_peer(self, addr: object, wall: float) -> None:
        if self.peers.get(addr) == math.inf:
            return  # a static peer stays one
        new = addr not in self.peers
        if new and len(self.peers) >= MAX_PEERS:
            del self.peers[min(self.peers, key=self.peers.__getitem__)]
        self.peers[addr] = wall
        if new and self.commands is not None:
            # The origin goes out once when it becomes known; a station that starts listening
            # later (or whose first heartbeat came just after) would otherwise never get it.
            for msg in self.commands.greeting():
                self.send_to(msg, addr)

    def _report_refused(self, wall: float) -> None:
        refused = self.mav.signing.reject_count
        if refused == self.refused_unsigned:
            return
        self.refused_unsigned = refused  # also counted in bad_packets: they parse as BAD_DATA
        if wall >= self._next_refused_report:
            self._next_refused_report = wall + REFUSED_REPORT_PERIOD
            new = refused - self._refused_reported
            self._refused_reported = refused
            self.log.warning("refused %d unsigned or badly signed message(s) (total %d)",
                             new, refused)
            self.statustext(M.MAV_SEVERITY_WARNING,
                            f"Refused {new} unsigned/badly signed msg(s)")

    def _dispatch(self, msg: mavlink2.MAVLink_message, addr: object) -> None:
        target = getattr(msg, "target_system", None)
        if target is not None and target not in (0, self.sysid):
            self.ignored_other_target += 1
            return
        component = getattr(msg, "target_component", None)
        if component is not None and component not in _OWN_COMPONENTS:
            self.ignored_other_target += 1
            return
        mid = msg.get_msgId()
        if mid == M.MAVLINK_MSG_ID_PARAM_REQUEST_LIST:
            self._param_stream = list(range(len(self.params)))
            self._param_addr = addr
        elif mid == M.MAVLINK_MSG_ID_PARAM_REQUEST_READ:
            self._on_param_read(msg, addr)
        elif mid == M.MAVLINK_MSG_ID_PARAM_SET:
            self._on_param_set(msg, addr)
        elif mid in (M.MAVLINK_MSG_ID_COMMAND_LONG, M.MAVLINK_MSG_ID_COMMAND_INT):
            self._on_command(msg, addr)
        elif mid == M.MAVLINK_MSG_ID_SET_GPS_GLOBAL_ORIGIN:
            self._on_set_origin(msg)
        elif mid in _CLIENT_MESSAGES:
            self._on_client_message(msg, addr)
        else:
            self.mission.handle(msg, addr, self._wall)

    # ------------------------------------------------------------------ parameters
    def _param_value(self, name: str) -> mavlink2.MAVLink_message:
        return self.mav.param_value_encode(
            name.encode(), self.params[name], _PARAM_TYPE, len(self.params), self.params.index(name)
        )

    def _stream_params(self) -> None:
        # A whole list at once would overflow a slow GCS's socket buffer; 50 a poll is plenty.
        for _ in range(min(50, len(self._param_stream))):
            name = self.params.name_at(self._param_stream.pop(0))
            if name is not None:
                self.send_to(self._param_value(name), self._param_addr)

    def _on_param_read(self, msg: mavlink2.MAVLink_message, addr: object) -> None:
        name = _param_name(msg.param_id)
        if msg.param_index >= 0:
            name = self.params.name_at(msg.param_index) or f"#{msg.param_index}"
        if self.params.known(name):
            self.send_to(self._param_value(name), addr)
        else:
            self.statustext(M.MAV_SEVERITY_WARNING, f"unknown parameter {name!r}")

    def _on_param_set(self, msg: mavlink2.MAVLink_message, addr: object) -> None:
        name = _param_name(msg.param_id)
        if not self.params.known(name):
            self.statustext(M.MAV_SEVERITY_WARNING, f"unknown parameter {name!r}")
            return
        reason = self.params.set(name, float(msg.param_value))
        if reason is not None:
            self.statustext(M.MAV_SEVERITY_WARNING, f"Param refused: {reason}")
            # The unchanged value to the requester only: a refused set changes nothing the
            # other ground stations must hear of, and a flood of them is not amplified.
            self.send_to(self._param_value(name), addr)
            return
        self.log.info("param %s = %g", name, self.params[name])
        if self.commands is not None:
            self.commands.param_changed(name)
        # The protocol answers with the new value to everyone listening.
        self.broadcast(self._param_value(name))
        if addr not in self.peers:
            self.send_to(self._param_value(name), addr)

    # ------------------------------------------------------------------ commands
    def _on_command(self, msg: mavlink2.MAVLink_message, addr: object) -> None:
        params = (msg.param1, msg.param2, msg.param3, msg.param4,
                  float(msg.x if hasattr(msg, "x") else msg.param5),
                  float(msg.y if hasattr(msg, "y") else msg.param6),
                  float(msg.z if hasattr(msg, "z") else msg.param7))
        if self.commands is None:
            result, reason = M.MAV_RESULT_TEMPORARILY_REJECTED, "vehicle not ready"
        else:
            result, reason = self.commands.command(msg.command, params)
        if reason:
            sev = M.MAV_SEVERITY_INFO if result == M.MAV_RESULT_ACCEPTED else M.MAV_SEVERITY_WARNING
            self.statustext(sev, reason)
        self.send_to(
            self.mav.command_ack_encode(
                msg.command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()
            ),
            addr,
        )

    def announce_param(self, name: str) -> None:
        """A parameter the vehicle changed on a command (DO_CHANGE_SPEED), to every GCS."""
        self.broadcast(self._param_value(name))

    def _on_client_message(self, msg: mavlink2.MAVLink_message, addr: object) -> None:
        if msg.get_msgId() == M.MAVLINK_MSG_ID_REQUEST_DATA_STREAM:
            if addr not in self._told_no_streams:  # once per address: MAVProxy repeats it
                if len(self._told_no_streams) >= 4 * MAX_PEERS:
                    self._told_no_streams.clear()  # bounded, whatever sends it
                self._told_no_streams.add(addr)
                self.statustext(M.MAV_SEVERITY_WARNING, "REQUEST_DATA_STREAM ignored: set rates "
                                "with MAV_CMD_SET_MESSAGE_INTERVAL")
            return
        if self.commands is None:
            return
        answer = self.commands.client_message(msg)
        if answer is None:
            return
        result, reason = answer
        if reason:
            self.statustext(M.MAV_SEVERITY_INFO if result == M.MAV_RESULT_ACCEPTED
                            else M.MAV_SEVERITY_WARNING, reason)
        self.send_to(self.mav.command_ack_encode(M.MAV_CMD_DO_SET_MODE, result, 0, 0,
                                                 msg.get_srcSystem(), msg.get_srcComponent()),
                     addr)

    def _on_set_origin(self, msg: mavlink2.MAVLink_message) -> None:
        if self.commands is None:
            return
        reason = self.commands.set_origin(msg.latitude * 1e-7, msg.longitude * 1e-7,
                                          msg.altitude * 1e-3)
        if reason:
            self.statustext(M.MAV_SEVERITY_WARNING, f"Origin refused: {reason}")


_CLIENT_MESSAGES = (M.MAVLINK_MSG_ID_SET_MODE, M.MAVLINK_MSG_ID_MISSION_SET_CURRENT,
                    M.MAVLINK_MSG_ID_REQUEST_DATA_STREAM)


def _param_name(raw: object) -> str:
    if isinstance(raw, bytes):
        raw = raw.decode("ascii", "replace")
    return str(raw).split("\x00", 1)[0].strip()

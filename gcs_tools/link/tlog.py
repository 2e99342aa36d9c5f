"""Telemetry log writer in the MAVProxy / QGroundControl ``.tlog`` format.

A tlog is a plain concatenation of records, one per MAVLink message: an 8-byte
big-endian unsigned integer holding a time in microseconds since the Unix epoch,
followed by the message's raw MAVLink frame (v1 or v2, exactly as received).  pymavlink
reads it with ``mavutil.mavlink_connection("x.tlog")`` and ``mavlogdump.py``; this is the
same layout ``mavutil.mavfile.post_message`` writes for ``logfile``.

Which time (``TlogWriter(clock=...)``): ``"wall"`` stamps each record with the wall-clock time
it was received (MAVProxy's way). ``"sim"`` (what gcs_tools/mission.py writes) stamps it with
the *simulated* time: :data:`SIM_EPOCH` plus the latest ``time_boot_ms`` the run's telemetry
carried (every stream's time is simulated time since the start), so MAVExplorer,
``mavsummarize.py`` and ``mavflighttime.py`` show the mission's true duration (a lockstep
run of 300 s takes some 7 s of wall time), and the same run gives the same stamps at any
speed. The wall clock is not lost: at most every :data:`WALL_MARK_PERIOD` the writer adds a
``SYSTEM_TIME`` record from the ground station itself (system 255, component 190) whose
``time_unix_usec`` is the wall time and ``time_boot_ms`` the simulated one;
:func:`read_tlog_wall` gives each record the wall time of the mark before it (the run report
puts it in telemetry.csv's ``wall_s`` column and computes the real-time factor from it).

:func:`read_tlog` reads one back about ten times faster than ``mavutil``: it walks the
records by their length fields and decodes only the message ids asked for (the run report
reads a 300 s, three-vehicle tlog of ~90,000 messages in well under a second).
"""

from __future__ import annotations

import math
import struct
import threading
import time
from collections.abc import Callable, Collection, Iterator, Mapping, Sequence
from pathlib import Path
from types import TracebackType
from typing import Protocol, TypeVar

from pymavlink.dialects.v20 import common as mavlink

from comms import mavframe

_STAMP = struct.Struct(">Q")
SIM_EPOCH = 946_684_800.0  # 2000-01-01T00:00:00Z: "sim" stamps are this + simulated time
WALL_MARK_PERIOD = 0.01  # wall s between SYSTEM_TIME marks of a "sim" tlog (at most)
MARK_SYSID, MARK_COMPID = 255, 190  # the ground station's own ids (gcs_tools.link.transport)
SIM_TIME_STREAMS = ("ATTITUDE", "LOCAL_POSITION_NED", "NAMED_VALUE_FLOAT", "GLOBAL_POSITION_INT")
"""The streams whose payload leads with time_boot_ms (uint32, wire order), the simulated time:
the "sim" stamps of a tlog and the runner's live state read it (NAV_CONTROLLER_OUTPUT has no
time; tests/protocol/test_gcs_receive.py checks the order)."""
SIM_TIME_IDS = frozenset(getattr(mavlink, f"MAVLINK_MSG_ID_{t}") for t in SIM_TIME_STREAMS)
_V2, _V1 = 0xFD, 0xFE  # MAVLink start-of-frame bytes
_V2_HEADER, _V1_HEADER, _CRC, _SIGNATURE = 10, 6, 2, 13


class _HasMsgbuf(Protocol):
    def get_msgbuf(self) -> bytes | bytearray: ...


class TlogWriter:
    """Thread-safe tlog writer shared by every vehicle link of a run; ``clock``: "wall" or
    "sim" (module docstring)."""

    def __init__(self, path: Path | str, flush_interval: float = 1.0,
                 clock: str = "wall") -> None:
        if clock not in ("wall", "sim"):
            raise ValueError(f"clock must be 'wall' or 'sim', got {clock!r}")
        self.sim = clock == "sim"
        self._sim_ms = 0  # the latest time_boot_ms seen ("sim")
        self._last_mark = -math.inf  # wall s of the last SYSTEM_TIME mark ("sim")
        self._mark_mav = mavlink.MAVLink(None, MARK_SYSID, MARK_COMPID)
        self.path = Path(path)
        self._file = open(self.path, "wb")  # closed by close()
        self._lock = threading.Lock()
        self._flush_interval = flush_interval
        self._last_flush = time.monotonic()
        self.count = 0

    def write(
        self, message: _HasMsgbuf | bytes | bytearray, timestamp: float | None = None
    ) -> None:
        """Append one frame: a pymavlink message (its received bytes) or raw frame bytes.

        ``timestamp`` is wall-clock seconds since the epoch (default: now).
        """
        frame = message if isinstance(message, bytes | bytearray) else message.get_msgbuf()
        self.write_frames([bytes(frame)], timestamp)

    def write_frames(self, frames: Sequence[bytes], timestamp: float | None = None) -> None:
        """Append raw frames (e.g. all of one datagram) with one timestamp, in one write.
        ``timestamp``: wall-clock s since the epoch they were received (default: now)."""
        latest = None
        if self.sim:
            times = [ms for f in frames if (ms := _time_boot_ms(f)) is not None]
            latest = max(times) if times else None
        self._write(frames, latest, timestamp)

    def write_datagram(self, data: bytes, spans: Sequence[tuple[int, int, int]],
                       timestamp: float | None = None) -> None:
        """:meth:`write_frames` of the MAVLink 2 frames of one datagram, ``spans`` their
        (start, end, msg_id) (comms.mavframe.frame_spans): with the ids known, only the
        streams' frames are read for the simulated time (a ground station tlogs every
        telemetry datagram of a run, on a CPU the lockstep needs)."""
        latest = None
        if self.sim:
            for start, _end, msg_id in spans:
                if msg_id in SIM_TIME_IDS:
                    ms = _head_ms(data, start + _V2_HEADER, data[start + 1])
                    if latest is None or ms > latest:
                        latest = ms
        self._write([data[a:b] for a, b, _ in spans], latest, timestamp)

    def _write(self, frames: Sequence[bytes], latest_ms: int | None,
               timestamp: float | None) -> None:
        """The records of ``frames`` (``latest_ms``: the newest time_boot_ms among them, for
        a "sim" tlog), after a wall mark if one is due, in one write."""
        wall = time.time() if timestamp is None else timestamp
        with self._lock:
            if self._file.closed:
                return  # a receive thread may outlive the run by one message
            mark = b""
            if self.sim:
                if latest_ms is not None and latest_ms > self._sim_ms:
                    self._sim_ms = latest_ms
                stamp = _STAMP.pack(int(SIM_EPOCH * 1e6) + self._sim_ms * 1000)
                if wall - self._last_mark >= WALL_MARK_PERIOD:
                    self._last_mark = wall
                    msg = self._mark_mav.system_time_encode(int(wall * 1e6), self._sim_ms)
                    mark = stamp + bytes(msg.pack(self._mark_mav))
            else:
                stamp = _STAMP.pack(int(wall * 1e6))
            self._file.write(mark + stamp + stamp.join(frames) if frames else mark)
            self.count += len(frames)
            now = time.monotonic()
            if now - self._last_flush >= self._flush_interval:
                self._file.flush()
                self._last_flush = now

    def flush(self) -> None:
        with self._lock:
            if not self._file.closed:
                self._file.flush()

    def close(self) -> None:
        with self._lock:
            if not self._file.closed:
                self._file.close()

    def __enter__(self) -> TlogWriter:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()


def _time_boot_ms(frame: bytes) -> int | None:
    """time_boot_ms of a frame of one of the streams (:data:`SIM_TIME_IDS`), else None. MAVLink 2
    cuts a payload's trailing zero bytes: what is missing of the field is zero."""
    if len(frame) < _V1_HEADER + _CRC:
        return None
    if frame[0] == _V2 and len(frame) >= _V2_HEADER:
        msgid, head = frame[7] | frame[8] << 8 | frame[9] << 16, _V2_HEADER
    elif frame[0] == _V1:
        msgid, head = frame[5], _V1_HEADER
    else:
        return None
    if msgid not in SIM_TIME_IDS:
        return None
    return _head_ms(frame, head, frame[1])


def _head_ms(data: bytes, payload_at: int, plen: int) -> int:
    """The uint32 that leads a payload of ``plen`` bytes at ``data[payload_at]`` (the
    streams' time_boot_ms): MAVLink 2 cuts trailing zeros, so what is missing of it is zero."""
    return int.from_bytes(data[payload_at:payload_at + min(plen, 4)], "little")


def _frame_length(data: bytes, at: int) -> tuple[int, int] | None:
    """(frame length, message id) of the frame starting at ``data[at]``, None if none does."""
    if at + 2 > len(data):
        return None
    magic, plen = data[at], data[at + 1]
    if magic == _V2:
        if at + _V2_HEADER > len(data):
            return None
        signed = _SIGNATURE if data[at + 2] & mavlink.MAVLINK_IFLAG_SIGNED else 0
        msgid = data[at + 7] | data[at + 8] << 8 | data[at + 9] << 16
        return _V2_HEADER + plen + _CRC + signed, msgid
    if magic == _V1:
        if at + _V1_HEADER > len(data):
            return None
        return _V1_HEADER + plen + _CRC, data[at + 5]
    return None


def _decode(mav: mavlink.MAVLink, frame: bytes) -> mavlink.MAVLink_message | None:
    """The message of a frame, None if its CRC fails or its id is not in the dialect.

    An unsigned MAVLink 2 frame of the dialect (what the SITL's links send) is decoded by
    comms.mavframe, into the message pymavlink's decode() builds, for about a quarter of the
    cost: the run report and the tests read every tlog whole. Anything else (MAVLink 1,
    signed, a bad CRC) takes pymavlink's decoder, which also judges it."""
    spans = mavframe.frame_spans(frame)
    if spans is not None and len(spans) == 1:
        start, end, msg_id = spans[0]
        return mavframe.decode_frame(frame, start, end, msg_id)
    try:
        msg = mav.decode(bytearray(frame))
    except mavlink.MAVError:
        return None
    return None if isinstance(msg, mavlink.MAVLink_unknown) else msg


def _judge() -> mavlink.MAVLink:
    """pymavlink's decoder for the frames the fast paths leave to it (:func:`_decode`)."""
    mav = mavlink.MAVLink(None)
    mav.robust_parsing = True
    return mav


_Decoded = TypeVar("_Decoded")


def _scan(data: bytes, wanted: frozenset[int] | None,
          decode: Callable[[int, int, int], _Decoded | None]) -> Iterator[tuple[int, _Decoded]]:
    """(stamp in us, ``decode(start, end, msg_id)``) of every record of a tlog's bytes whose
    message id is ``wanted`` (all when None), in file order: the rules of :func:`read_tlog`.
    ``decode`` gives None for a frame that does not decode (bad CRC, an id outside the
    dialect)."""
    at, end = 0, len(data)
    aligned = True  # False after garbage: each candidate must prove itself by its CRC
    while at + _STAMP.size < end:
        start = at + _STAMP.size
        frame = _frame_length(data, start)
        if frame is None or start + frame[0] > end:
            if frame is not None and aligned:
                return  # the truncated last record
            aligned = False
            at += 1
            continue
        length, msgid = frame
        value = None
        if not aligned or wanted is None or msgid in wanted:
            value = decode(start, start + length, msgid)
            if value is None and not aligned:
                at += 1
                continue
        aligned = True
        if value is not None and (wanted is None or msgid in wanted):
            yield _STAMP.unpack_from(data, at)[0], value
        at = start + length


def read_tlog(
    path: Path | str, msg_ids: Collection[int] | None = None
) -> Iterator[tuple[float, mavlink.MAVLink_message]]:
    """(wall time s, message) for every record of a tlog, in file order.

    Only messages whose id is in ``msg_ids`` are decoded (all when None); a record that
    does not decode (bad CRC, an id outside the common dialect) is skipped. After bytes that
    are no record (garbage) the reader moves on byte by byte and takes up again at the first
    record whose frame decodes; a truncated last record (a run killed while writing) ends it.
    """
    data, mav = Path(path).read_bytes(), _judge()
    wanted = None if msg_ids is None else frozenset(msg_ids)
    for stamp, msg in _scan(data, wanted, lambda a, b, _id: _decode(mav, data[a:b])):
        yield stamp * 1e-6, msg


def read_tlog_wall(
    path: Path | str, msg_ids: Collection[int] | None = None
) -> Iterator[tuple[float, float, mavlink.MAVLink_message]]:
    """(stamp s, wall s, message) for every record of a tlog (:func:`read_tlog`'s selection):
    the wall time of a "sim" tlog's record is that of the SYSTEM_TIME mark before it; in a
    "wall" tlog (no marks) it is the stamp. The marks themselves are not yielded."""
    ids = None if msg_ids is None else {*msg_ids, mavlink.MAVLINK_MSG_ID_SYSTEM_TIME}
    wall_of_mark: float | None = None
    for stamp, msg in read_tlog(path, ids):
        msg_id = msg.get_msgId()
        if _is_mark(msg_id, msg.get_srcSystem(), msg.get_srcComponent()):
            wall_of_mark = msg.time_unix_usec * 1e-6
        elif msg_ids is None or msg_id in msg_ids:
            yield stamp, stamp if wall_of_mark is None else wall_of_mark, msg


def _is_mark(msg_id: int, sysid: int, compid: int) -> bool:
    """A wall-time mark of a "sim" tlog (module docstring)."""
    return (msg_id == mavlink.MAVLINK_MSG_ID_SYSTEM_TIME and sysid == MARK_SYSID
            and compid == MARK_COMPID)


Record = tuple[float, int, int, int, tuple]
"""(wall s, system id, component id, message id, field values) of one record
(:func:`read_tlog_fields`)."""


def read_tlog_fields(path: Path | str, fields: Mapping[int, Sequence[str]]) -> Iterator[Record]:
    """:func:`read_tlog_wall`'s records of the message ids in ``fields``, each as its wall
    time, system and component id, message id and the values of the fields named there (in
    that order, as pymavlink's message holds them), read without a pymavlink message per
    record: about half the cost (the run report reads every position, attitude and formation
    value of a run). Frames the fast path does not take (MAVLink 1, signed) go through
    pymavlink. SYSTEM_TIME is not among the ids: its records are the marks."""
    data, mav = Path(path).read_bytes(), _judge()
    mark = mavlink.MAVLINK_MSG_ID_SYSTEM_TIME
    if mark in fields:
        raise ValueError("SYSTEM_TIME records are the wall-time marks: read them with read_tlog")
    names = {**fields, mark: ("time_unix_usec",)}
    picks = {i: mavframe.field_picker(i, n) for i, n in names.items()}
    unpack = mavframe.unpack_frame

    def decode(a: int, b: int, msg_id: int) -> tuple[int, int, int, tuple] | None:
        t = unpack(data, a, b, msg_id)
        if t is not None:  # unsigned MAVLink 2, what the SITL's links send
            return msg_id, data[a + 5], data[a + 6], picks[msg_id](t)
        msg = _decode(mav, data[a:b])
        if msg is None:
            return None
        return (msg_id, msg.get_srcSystem(), msg.get_srcComponent(),
                tuple(getattr(msg, n) for n in names[msg_id]))

    wall_of_mark: float | None = None
    for stamp, (msg_id, sysid, compid, values) in _scan(data, frozenset(names), decode):
        if _is_mark(msg_id, sysid, compid):
            wall_of_mark = values[0] * 1e-6
        elif msg_id in fields:
            yield (stamp * 1e-6 if wall_of_mark is None else wall_of_mark, sysid, compid,
                   msg_id, values)

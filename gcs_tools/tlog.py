"""Telemetry log writer in the MAVProxy / QGroundControl ``.tlog`` format.

A tlog is a plain concatenation of records, one per MAVLink message: an 8-byte
big-endian unsigned integer holding the wall-clock time in microseconds since
the Unix epoch at which the message was received, followed by the message's raw
MAVLink frame (v1 or v2, exactly as received).  pymavlink reads it with
``mavutil.mavlink_connection("x.tlog")`` and ``mavlogdump.py``; this is the
same layout ``mavutil.mavfile.post_message`` writes for ``logfile``.

:func:`read_tlog` reads one back about ten times faster than ``mavutil``: it walks the
records by their length fields and decodes only the message ids asked for (the run report
reads a 300 s, three-vehicle tlog of ~90,000 messages in well under a second).
"""

from __future__ import annotations

import struct
import threading
import time
from collections.abc import Collection, Iterator, Sequence
from pathlib import Path
from types import TracebackType
from typing import Protocol

from pymavlink.dialects.v20 import common as mavlink

_STAMP = struct.Struct(">Q")
_V2, _V1 = 0xFD, 0xFE  # MAVLink start-of-frame bytes
_V2_HEADER, _V1_HEADER, _CRC, _SIGNATURE = 10, 6, 2, 13


class _HasMsgbuf(Protocol):
    def get_msgbuf(self) -> bytes | bytearray: ...


class TlogWriter:
    """Thread-safe tlog writer shared by every vehicle link of a run."""

    def __init__(self, path: Path | str, flush_interval: float = 1.0) -> None:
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
        """Append raw frames (e.g. all of one datagram) with one timestamp, in one write."""
        stamp = _STAMP.pack(int((time.time() if timestamp is None else timestamp) * 1e6))
        data = b"".join(stamp + f for f in frames)
        with self._lock:
            if self._file.closed:
                return  # a receive thread may outlive the run by one message
            self._file.write(data)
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
    """The message of a frame, None if its CRC fails or its id is not in the dialect."""
    try:
        msg = mav.decode(bytearray(frame))
    except mavlink.MAVError:
        return None
    return None if isinstance(msg, mavlink.MAVLink_unknown) else msg


def read_tlog(
    path: Path | str, msg_ids: Collection[int] | None = None
) -> Iterator[tuple[float, mavlink.MAVLink_message]]:
    """(wall time s, message) for every record of a tlog, in file order.

    Only messages whose id is in ``msg_ids`` are decoded (all when None); a record that
    does not decode (bad CRC, an id outside the common dialect) is skipped. After bytes that
    are no record (garbage) the reader moves on byte by byte and takes up again at the first
    record whose frame decodes; a truncated last record (a run killed while writing) ends it.
    """
    data = Path(path).read_bytes()
    mav = mavlink.MAVLink(None)
    mav.robust_parsing = True
    wanted = None if msg_ids is None else frozenset(msg_ids)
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
        msg = None
        if not aligned or wanted is None or msgid in wanted:
            msg = _decode(mav, data[start : start + length])
            if msg is None and not aligned:
                at += 1
                continue
        aligned = True
        if msg is not None and (wanted is None or msgid in wanted):
            yield _STAMP.unpack_from(data, at)[0] * 1e-6, msg
        at = start + length

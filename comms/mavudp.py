"""MAVLink 2 over UDP datagrams: per-datagram parsing and message signing.

Shared by the autopilot's GCS port, the plant's vehicle ports and the GCS tools.

**Per-datagram parsing.** Over UDP a datagram holds whole MAVLink frames, so each datagram is
parsed on its own (:func:`parse_datagram`): a truncated frame from one sender cannot swallow the
first bytes of the next datagram (another sender's, on a shared socket), as it would with
pymavlink's stream parser, whose buffer outlives a ``parse_buffer`` call.

**Signing** (MAVLink 2 message signing, https://mavlink.io/en/guide/message_signing.html): a
32-byte secret shared by the vehicle and its ground stations. Every outgoing frame carries a
48-bit timestamp (10 us units since 2015-01-01 00:00 UTC) and the first 6 bytes of
SHA-256(secret + frame). A receiver keyed with the secret accepts a signed frame only if the
signature matches and its timestamp is newer than the last one accepted on the same stream
(link id, system id, component id), so a replayed frame is refused; a stream it has not seen
before must not be more than one minute behind its own clock. Unsigned frames are refused except
the message ids in ``allow_unsigned`` (HEARTBEAT: a ground station without the key may watch).

:class:`SigningMAVLink` fixes one flaw of pymavlink 2.4.50's ``check_signature``: it stores a
frame's timestamp for the stream *before* checking the signature, so one forged frame with a
timestamp far in the future would lock the genuine sender out for good. Here the timestamp is
stored only for a frame whose signature is valid.

Limitation (as in the MAVLink spec): after a receiver restarts it knows no stream, so a frame
captured less than a minute before can be replayed once to it.
"""

from __future__ import annotations

import hashlib
import hmac
import time
from collections.abc import Iterable
from pathlib import Path

from pymavlink.dialects.v20 import common as mavlink2

from comms import mavframe

KEY_BYTES = 32
SIGNING_EPOCH = 1420070400  # 2015-01-01 00:00:00 UTC, the MAVLink signing epoch
NEW_STREAM_WINDOW = 60 * 100_000  # 1 min in 10 us units: the spec's limit for a new stream


def load_signing_key(path: str | Path) -> bytes:
    """The 32-byte secret from FILE: 32 raw bytes, or 64 hex digits (whitespace ignored).

    Raises ValueError naming the problem (the file's content is never echoed).
    """
    data = Path(path).read_bytes()
    if len(data) == KEY_BYTES:
        return data
    text = data.decode("ascii", "replace").strip()
    if len(text) == 2 * KEY_BYTES:
        try:
            return bytes.fromhex(text)
        except ValueError:
            pass
    raise ValueError(f"{path}: expected a {KEY_BYTES}-byte secret (32 raw bytes or 64 hex "
                     f"digits), got {len(data)} bytes")


def signing_timestamp(now: float | None = None) -> int:
    """The MAVLink signing timestamp of wall time ``now`` (default: the current time)."""
    return int(((time.time() if now is None else now) - SIGNING_EPOCH) * 100_000)


class SigningMAVLink(mavlink2.MAVLink):
    """pymavlink's MAVLink 2 codec with robust parsing and the fixed signature check."""

    def check_signature(self, msgbuf: bytearray, srcSystem: int, srcComponent: int) -> bool:  # noqa: N803
        signing = self.signing
        assert signing.secret_key is not None
        digest = hashlib.sha256(signing.secret_key + bytes(msgbuf[:-6])).digest()[:6]
        if not hmac.compare_digest(digest, bytes(msgbuf[-6:])):
            return False
        tlow, thigh = self.mav_sign_unpacker.unpack(msgbuf[-12:-6])
        timestamp = tlow + (thigh << 32)
        stream = (msgbuf[-13], srcSystem, srcComponent)
        last = signing.stream_timestamps.get(stream)
        if last is not None:
            if timestamp <= last:
                return False  # a replay, or an old frame overtaken by a newer one
        elif timestamp + NEW_STREAM_WINDOW < signing.timestamp:
            return False  # a new stream that starts more than a minute in the past
        signing.stream_timestamps[stream] = timestamp
        signing.timestamp = max(signing.timestamp, timestamp)
        return True


def new_mavlink(sysid: int, compid: int, key: bytes | None = None, *, link_id: int = 0,
                allow_unsigned: Iterable[int] = (mavlink2.MAVLINK_MSG_ID_HEARTBEAT,),
                file: object = None) -> SigningMAVLink:
    """A MAVLink 2 codec that never raises on garbage (it yields BAD_DATA); with ``key``, it signs
    every frame it packs and accepts only validly signed frames, plus ``allow_unsigned`` ids."""
    mav = SigningMAVLink(file, srcSystem=sysid, srcComponent=compid)
    mav.robust_parsing = True
    if key is not None:
        if len(key) != KEY_BYTES:
            raise ValueError(f"signing key must be {KEY_BYTES} bytes, got {len(key)}")
        allowed = frozenset(allow_unsigned)
        mav.signing.secret_key = bytes(key)
        mav.signing.link_id = link_id
        mav.signing.sign_outgoing = True
        mav.signing.timestamp = signing_timestamp()
        mav.signing.allow_unsigned_callback = lambda _mav, msg_id: msg_id in allowed
    return mav


def is_bad(msg: mavlink2.MAVLink_message) -> bool:
    """True for BAD_DATA (garbage, bad CRC, refused signature) and unknown message ids (which
    pymavlink returns before checking the CRC or the signature)."""
    return msg.get_msgId() < 0


def parse_datagram(mav: mavlink2.MAVLink, data: bytes) -> list[mavlink2.MAVLink_message]:
    """Every frame of one UDP datagram (BAD_DATA included), parsed independently of earlier
    datagrams; a truncated frame at the end is returned as one BAD_DATA.

    Datagrams of whole, valid, unsigned MAVLink 2 frames take comms.mavframe's decoder when
    ``mav`` does not check signatures (the same messages, a quarter of the cost); anything
    else, pymavlink's parser."""
    if mav.signing.secret_key is None:
        fast = mavframe.decode_datagram(data)
        if fast is not None:
            return fast
    mav.buf = bytearray()
    mav.buf_index = 0
    mav.expected_length = mavlink2.HEADER_LEN_V1 + 2
    mav.have_prefix_error = False
    msgs = mav.parse_buffer(data) or []
    if mav.buf_len() > 0:
        msgs.append(mavlink2.MAVLink_bad_data(bytes(mav.buf[mav.buf_index:]), "truncated frame"))
        mav.buf = bytearray()
        mav.buf_index = 0
        mav.expected_length = mavlink2.HEADER_LEN_V1 + 2
    return msgs

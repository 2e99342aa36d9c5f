"""MAVLink 2 frames without pymavlink's generic packer: header, payload, CRC.

pymavlink's ``MAVLink_message.pack`` builds a header object, a bytearray and a CRC object per
message (about 3 us a message warm here, 3-4 times that in the running SITL, issue 5). The
SITL sends tens of thousands of telemetry messages a second at speed, so the links that do not
sign (the default) frame them here: the same bytes (MAVLink 2 serialization: trailing zeros of
the payload cut down to one byte, CRC-16/MCRF4XX over header and payload then CRC_EXTRA,
https://mavlink.io/en/guide/serialization.html), checked byte for byte against pymavlink in
tests/test_hil_codec.py. Signed frames always take pymavlink's path (comms.mavudp).
"""

from __future__ import annotations

import struct

from pymavlink.dialects.v20 import common as mavlink2

try:  # pymavlink's own fast CRC-16/MCRF4XX (fastcrc: a dependency of pymavlink 2.4.50), in C
    from fastcrc.crc16 import mcrf4xx as crc16
except ImportError:  # pragma: no cover - pymavlink's pure-Python fallback
    def crc16(data: bytes, crc: int = 0xFFFF) -> int:
        acc = mavlink2.x25crc()
        acc.crc = crc
        acc.accumulate(data)
        return acc.crc

STX_V2 = 0xFD
HEADER = struct.Struct("<BBBBBBBHB")  # magic len incompat compat seq sysid compid msgid(24)
HEADER_LEN = 10
CRC_LEN = 2


def frame(seq: int, sysid: int, compid: int, msg_id: int, crc_extra: bytes,
          payload: bytes) -> bytes:
    """One unsigned MAVLink 2 frame of a full-length serialized payload."""
    payload = payload.rstrip(b"\0") or b"\0"
    body = HEADER.pack(STX_V2, len(payload), 0, 0, seq, sysid, compid, msg_id & 0xFFFF,
                       msg_id >> 16) + payload
    return body + crc16(crc_extra, crc16(body[1:])).to_bytes(2, "little")


def _payload_only(_mav: object, _crc_extra: int, payload: bytes,
                  force_mavlink1: bool = False) -> bytes:
    return payload


def payload_of(msg: mavlink2.MAVLink_message) -> bytes:
    """The full-length serialized payload of a pymavlink message.

    Each generated ``pack`` serializes the fields in wire order and hands the payload to
    ``self._pack`` (pymavlink 2.4.50); shadowing ``_pack`` on this one object returns the
    payload instead of framing it, so the field order is pymavlink's, not retyped here.
    """
    msg._pack = _payload_only  # type: ignore[method-assign]
    return msg.pack(None)


def frame_message(msg: mavlink2.MAVLink_message, seq: int, sysid: int, compid: int) -> bytes:
    """``msg`` as one unsigned MAVLink 2 frame, as ``msg.pack`` would send it."""
    # get_msgId(), not .id: some messages (RAW_IMU, STATUSTEXT...) have a field named "id".
    return frame(seq, sysid, compid, msg.get_msgId(), bytes((msg.crc_extra,)), payload_of(msg))


def unframe(data: bytes, known: dict[int, tuple[bytes, int]]
            ) -> list[tuple[int, int, int, bytes]] | None:
    """(msg_id, sysid, compid, payload zero-padded to full length) of every frame.

    ``known`` maps the accepted message ids to (CRC_EXTRA as one byte, full payload length).
    None unless ``data`` is one or more whole, CRC-valid, unsigned MAVLink 2 frames of those
    ids (the caller then falls back on pymavlink's parser).
    """
    out = []
    i, n = 0, len(data)
    while i < n:
        if n - i < HEADER_LEN + CRC_LEN or data[i] != STX_V2 or data[i + 2] != 0:
            return None  # not a frame start, or incompatibility flags (e.g. signed)
        plen = data[i + 1]
        end = i + HEADER_LEN + plen + CRC_LEN
        msg_id = data[i + 7] | data[i + 8] << 8 | data[i + 9] << 16
        entry = known.get(msg_id)
        if end > n or entry is None or plen > entry[1]:
            return None
        crc_extra, full = entry
        if crc16(crc_extra, crc16(data[i + 1:end - CRC_LEN])) != data[end - 2] | data[end - 1] << 8:
            return None
        payload = data[i + HEADER_LEN:end - CRC_LEN]
        if plen < full:
            payload += bytes(full - plen)
        out.append((msg_id, data[i + 5], data[i + 6], payload))
        i = end
    return out or None


def known_messages(*classes: type[mavlink2.MAVLink_message]) -> dict[int, tuple[bytes, int]]:
    """The ``known`` table of :func:`unframe` for some pymavlink message classes."""
    return {cls.id: (bytes((cls.crc_extra,)), cls.unpacker.size) for cls in classes}

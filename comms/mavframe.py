"""MAVLink 2 frames without pymavlink's generic packer: header, payload, CRC.

pymavlink's ``MAVLink_message.pack`` builds a header object, a bytearray and a CRC object per
message (its cost: bench/README.md, "Telemetry framing"). The
SITL sends tens of thousands of telemetry messages a second at speed, so the links that do not
sign (the default) frame them here: the same bytes (MAVLink 2 serialization: trailing zeros of
the payload cut down to one byte, CRC-16/MCRF4XX over header and payload then CRC_EXTRA,
https://mavlink.io/en/guide/serialization.html), checked byte for byte against pymavlink in
tests/protocol/test_hil_codec.py. Signed frames always take pymavlink's path (comms.mavudp).
"""

from __future__ import annotations

import operator
import struct
from collections.abc import Callable, Sequence
from typing import NamedTuple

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


class HeadFrame:
    """Unsigned MAVLink 2 frames of one sender and message type whose payload is a head of
    changing fields and a constant tail: the same bytes as :func:`frame`, with one ``struct``
    call for the header and the head together.

    The tail must hold a nonzero byte, so the trailing-zero cut never reaches the head: the
    cut tail and the payload length are then constants (the plant's ODOMETRY and
    HIGHRES_IMU, sent for every vehicle every control period).
    """

    def __init__(self, sysid: int, compid: int, msg_id: int, crc_extra: bytes,
                 head: struct.Struct, tail: bytes) -> None:
        self._tail = tail.rstrip(b"\0")
        if not self._tail:
            raise ValueError("the constant tail must hold a nonzero byte")
        # The header after the magic byte: len incompat compat | seq | sysid compid msgid(24).
        self._before_seq = bytes((head.size + len(self._tail), 0, 0))
        self._after_seq = struct.pack("<BBHB", sysid, compid, msg_id & 0xFFFF, msg_id >> 16)
        self._pack = struct.Struct("<3sB5s" + head.format.lstrip("<=")).pack
        self._crc_extra = crc_extra

    def __call__(self, seq: int, *head: object) -> bytes:
        """The frame with sequence number ``seq`` of the head fields ``head``."""
        body = self._pack(self._before_seq, seq, self._after_seq, *head) + self._tail
        return b"\xfd" + body + crc16(self._crc_extra, crc16(body)).to_bytes(2, "little")


class Packed(NamedTuple):
    """A message serialized without a pymavlink object: id, CRC_EXTRA (one byte) and the
    full-length payload in wire order (:class:`Encoder`)."""

    msg_id: int
    crc_extra: bytes
    payload: bytes


class Encoder:
    """Serialize one message type from its fields in the argument order of pymavlink's
    ``<name>_encode`` (declaration order), without making a pymavlink message.

    Telemetry is the autopilot's busiest sender: making the object and having
    pymavlink pack it cost about twice what one ``struct`` call on the reordered fields costs.
    The layout, field order and CRC_EXTRA come from pymavlink's class, not retyped; checked
    byte for byte against pymavlink in tests/protocol/test_hil_codec.py. Types without array fields
    only (char arrays are single ``bytes`` fields, as in pymavlink).
    """

    def __init__(self, cls: type[mavlink2.MAVLink_message]) -> None:
        if any(n != 1 for n in cls.lengths):
            raise ValueError(f"{cls.__name__} has array fields: use pymavlink's encoder")
        self.msg_id = cls.id
        self.crc_extra = bytes((cls.crc_extra,))
        # cls.orders[declaration index] = wire index; the struct wants wire order.
        perm = [cls.orders.index(w) for w in range(len(cls.orders))]
        self._wire_order = (None if perm == sorted(perm) else operator.itemgetter(*perm))
        self._pack = cls.unpacker.pack

    def __call__(self, *fields: object) -> Packed:
        order = self._wire_order
        return Packed(self.msg_id, self.crc_extra,
                      self._pack(*fields) if order is None else self._pack(*order(fields)))


def message_of(packed: Packed) -> mavlink2.MAVLink_message:
    """The pymavlink message of a :class:`Packed` one (e.g. to sign it)."""
    return _message(packed.msg_id, packed.payload)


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
    try:
        return msg.pack(None)
    finally:
        del msg._pack  # the object packs normally again (e.g. signed, for another link)


def frame_message(msg: mavlink2.MAVLink_message, seq: int, sysid: int, compid: int) -> bytes:
    """``msg`` as one unsigned MAVLink 2 frame, as ``msg.pack`` would send it."""
    # get_msgId(), not .id: some messages (RAW_IMU, STATUSTEXT...) have a field named "id".
    return frame(seq, sysid, compid, msg.get_msgId(), bytes((msg.crc_extra,)), payload_of(msg))


def frame_spans_of(data: bytes, known: dict[int, tuple[bytes, int]]
                   ) -> list[tuple[int, int, int]] | None:
    """(start, end, msg_id) of every frame of ``data``; None unless it is nothing but whole,
    CRC-valid, unsigned MAVLink 2 frames of the ids in ``known`` (see :func:`unframe`)."""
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
        if crc16(entry[0], crc16(data[i + 1:end - CRC_LEN])) != data[end - 2] | data[end - 1] << 8:
            return None
        out.append((i, end, msg_id))
        i = end
    return out or None


def is_whole_frame(data: bytes, msg_id: int, entry: tuple[bytes, int]) -> bool:
    """True if ``data`` is exactly one CRC-valid, unsigned MAVLink 2 frame of ``msg_id`` with
    its full-length payload (nothing cut), ``entry`` being its (CRC_EXTRA, full length): a
    datagram :func:`frame_spans_of` takes as that one frame, checked without the general
    scan (the plant takes one such HIL_ACTUATOR_CONTROLS per vehicle and control period)."""
    n = len(data)
    return (n == HEADER_LEN + entry[1] + CRC_LEN and data[0] == STX_V2 and data[1] == entry[1]
            and data[2] == 0 and data[7] | data[8] << 8 | data[9] << 16 == msg_id
            and crc16(entry[0], crc16(data[1:n - CRC_LEN])) == data[n - 2] | data[n - 1] << 8)


def unframe(data: bytes, known: dict[int, tuple[bytes, int]]
            ) -> list[tuple[int, int, int, bytes]] | None:
    """(msg_id, sysid, compid, payload zero-padded to full length) of every frame.

    ``known`` maps the accepted message ids to (CRC_EXTRA as one byte, full payload length).
    None unless ``data`` is one or more whole, CRC-valid, unsigned MAVLink 2 frames of those
    ids (the caller then falls back on pymavlink's parser).
    """
    frames = frame_spans_of(data, known)
    if frames is None:
        return None
    return [(msg_id, data[i + 5], data[i + 6], _padded(data, i, end, known[msg_id][1]))
            for i, end, msg_id in frames]


def unpack_head(head: struct.Struct, data: bytes, start: int, end: int) -> tuple:
    """The first ``head.size`` bytes of the payload of the frame ``data[start:end]``, unpacked
    in place unless the frame's trailing-zero cut reached into them."""
    if end - CRC_LEN - start - HEADER_LEN >= head.size:
        return head.unpack_from(data, start + HEADER_LEN)
    return head.unpack_from(_padded(data, start, end, head.size))


def _padded(data: bytes, start: int, end: int, full: int) -> bytes:
    """The payload of the frame ``data[start:end]`` zero-padded to ``full`` bytes (MAVLink 2 cuts
    the trailing zeros), ready for ``struct`` unpacking in wire order."""
    payload = data[start + HEADER_LEN:end - CRC_LEN]
    return payload + bytes(full - len(payload)) if len(payload) < full else payload


def known_messages(*classes: type[mavlink2.MAVLink_message]) -> dict[int, tuple[bytes, int]]:
    """The ``known`` table of :func:`unframe` for some pymavlink message classes."""
    return {cls.id: (bytes((cls.crc_extra,)), cls.unpacker.size) for cls in classes}


# Every message of the dialect: CRC_EXTRA, full payload length; and, for decoding, where each
# constructor argument (declaration order) sits in the unpacked wire-order tuple: pymavlink's
# decode() rule (index of the first item, number of items: 1 for scalars and char arrays).
_ALL = known_messages(*mavlink2.mavlink_map.values())
_FIELDS: dict[int, tuple[type[mavlink2.MAVLink_message], list[tuple[int, int]]]] = {
    cls.id: (cls, [(sum(cls.lengths[:order]), cls.lengths[order]) for order in cls.orders])
    for cls in mavlink2.mavlink_map.values()
}


def _message(msg_id: int, payload: bytes) -> mavlink2.MAVLink_message:
    """The message of a full-length payload, with the fields pymavlink's decode() gives it."""
    cls, fields = _FIELDS[msg_id]
    t = cls.unpacker.unpack(payload)
    args = []
    for tip, n in fields:
        field = t[tip]
        if n == 1:
            args.append(field.rstrip(b"\0") if type(field) is bytes else field)
        else:
            args.append(list(t[tip:tip + n]))
    return cls(*args)


def frame_spans(data: bytes) -> list[tuple[int, int, int]] | None:
    """(start, end, msg_id) of every frame of ``data``, or None unless the datagram is nothing
    but whole, CRC-valid, unsigned MAVLink 2 frames of messages of the dialect."""
    return frame_spans_of(data, _ALL)


def field_picker(msg_id: int, names: Sequence[str]) -> Callable[[tuple], tuple]:
    """A function from the wire-order tuple of a ``msg_id`` payload (:func:`unpack_frame`) to
    the values of its fields ``names``, as pymavlink's message holds them (a char array cut
    at its first NUL and decoded as ASCII, as the dialect's generated constructors do).
    Only scalar and char-array fields: ``ValueError`` names another (or an unknown id)."""
    if msg_id not in _FIELDS:
        raise ValueError(f"message id {msg_id} is not in the common dialect")
    cls, fields = _FIELDS[msg_id]
    picks = []
    for name in names:
        if name not in cls.fieldnames:
            raise ValueError(f"{cls.msgname} has no field {name!r}")
        order = cls.fieldnames.index(name)
        tip, n = fields[order]
        if n != 1:
            raise ValueError(f"{cls.msgname}.{name} is an array: not picked")
        picks.append((tip, cls.fieldtypes[order] == "char"))

    getter = operator.itemgetter(*(tip for tip, _ in picks))
    plain = getter if len(picks) > 1 else lambda t: (getter(t),)
    texts = [k for k, (_, text) in enumerate(picks) if text]
    if not texts:
        return plain
    decoded: dict[bytes, str] = {}  # a stream's names repeat: each decoded once

    def pick(t: tuple) -> tuple:
        values = list(plain(t))
        for k in texts:
            raw = values[k]
            text = decoded.get(raw)
            if text is None:
                text = decoded[raw] = raw.split(b"\0", 1)[0].decode("ascii", errors="replace")
            values[k] = text
        return tuple(values)

    return pick


def unpack_frame(data: bytes, start: int, end: int, msg_id: int) -> tuple | None:
    """The wire-order payload tuple of the frame ``data[start:end]`` of ``msg_id`` (one frame
    of a tlog record, say), or None unless it is a whole, CRC-valid, unsigned MAVLink 2 frame
    of that message of the dialect (the caller then takes pymavlink's decoder)."""
    entry = _ALL.get(msg_id)
    if (entry is None or end - start < HEADER_LEN + CRC_LEN or data[start] != STX_V2
            or data[start + 2] != 0 or data[start + 1] > entry[1]
            or end != start + HEADER_LEN + data[start + 1] + CRC_LEN):
        return None
    if crc16(entry[0], crc16(data[start + 1:end - CRC_LEN])) != data[end - 2] | data[end - 1] << 8:
        return None
    return _FIELDS[msg_id][0].unpacker.unpack(_padded(data, start, end, entry[1]))


def decode_frame(data: bytes, start: int, end: int, msg_id: int) -> mavlink2.MAVLink_message:
    """The message of the frame ``data[start:end]`` (a span of :func:`frame_spans`), built as
    pymavlink's ``MAVLink.decode`` builds it (same class, fields, header, ``get_msgbuf()``)."""
    msg = _message(msg_id, _padded(data, start, end, _ALL[msg_id][1]))
    msgbuf = bytearray(data[start:end])
    msg._signed = False
    msg._msgbuf = msgbuf
    msg._payload = msgbuf[6:-CRC_LEN]  # sic: what pymavlink 2.4.50 stores
    msg._crc = data[end - 2] | data[end - 1] << 8
    msg._header = mavlink2.MAVLink_header(msg_id, 0, data[start + 3], data[start + 1],
                                          data[start + 4], data[start + 5], data[start + 6])
    return msg


def padded_payload(data: bytes, start: int, end: int, msg_id: int) -> bytes:
    """The payload of the frame ``data[start:end]`` (a span of :func:`frame_spans`),
    zero-padded to its full length, in wire order."""
    return _padded(data, start, end, _ALL[msg_id][1])


def decode_datagram(data: bytes) -> list[mavlink2.MAVLink_message] | None:
    """The messages of one datagram, built as pymavlink's ``MAVLink.decode`` builds them
    (same classes, fields, header, ``get_msgbuf()``), or None unless the datagram is nothing
    but whole, CRC-valid, unsigned MAVLink 2 frames of messages of the dialect: then the
    caller uses pymavlink's parser, which also reports what is wrong (comms.mavudp).

    About a quarter of the cost of pymavlink's parser (the GCS decodes every telemetry message
    of every vehicle). Checked against pymavlink in tests/protocol/test_hil_codec.py.
    """
    spans = frame_spans(data)
    if spans is None:
        return None
    return [decode_frame(data, start, end, msg_id) for start, end, msg_id in spans]

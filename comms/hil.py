"""The plant <-> autopilot MAVLink link (simulated sensors and actuators).

Both sides import this module, so the message layout is written down once:

* plant -> autopilot, once per control period, one UDP datagram holding
  ``ODOMETRY`` (``MAV_FRAME_LOCAL_NED`` position, body->NED quaternion, body-frame
  velocity over ground and body rates; covariances unknown: NaN first element) followed by
  ``HIGHRES_IMU`` (accelerometer specific force in body axes and the gyro rates,
  ``fields_updated`` = the six of them). Both carry the simulated time in ``time_usec``.
* autopilot -> plant: ``HIL_ACTUATOR_CONTROLS`` with ``time_usec`` echoing the state it
  answers, ``controls`` in PX4 actuator-group-0 order (1 = pitch / stern planes,
  2 = yaw / rudder, 3 = thrust; normalized to [-1, 1]), ``mode`` carrying the
  ``MAV_MODE_FLAG`` bits (the plant starts the clock once every vehicle is armed and in
  AUTO) and ``flags`` = ``HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP``.
* ``GPS_GLOBAL_ORIGIN`` (plant -> autopilot): the scenario's origin of the local frame.
* The medium's counts (:func:`count_frame`, :func:`split_count`), one ``NAMED_VALUE_INT`` put
  in front of a datagram when the run has a medium (plant_sim.medium_link): ``modem_rx``
  before the state (records the medium has sent this vehicle by that step) and ``modem_tx``
  before the answer (packets this vehicle has handed to its modem, that step's included). The
  lockstep is exact on both: the plant steps on once the medium holds every announced packet,
  and a vehicle's step waits until it holds every announced record (comms.modem).
* ``STATUSTEXT`` ``held: <ids>`` (plant -> autopilot, every few seconds while the clock is held
  at t = 0, to each vehicle already armed and in AUTO): the vehicles the clock waits for, as
  ranges (``held: 2-3,5``; :func:`held_text`, :func:`parse_held`), which the autopilot reports
  to its ground stations.

The plant is MAVLink system 200, component 1; vehicle *j* is system *j*.

Hot path. pymavlink's generic encoder and parser are slow per message (an object per message,
a byte-by-byte state machine; bench/README.md, "Where the time goes"); these three messages go
both ways 100 times a simulated second per vehicle, so they have a struct-based MAVLink 2 codec
here (:class:`Framer`, :func:`unframe`; the framing itself is comms.mavframe's, which the
other links use too), tested byte for byte against pymavlink
(tests/protocol/test_hil_codec.py). The wire format stays standard MAVLink 2 (the ``common``
dialect's message ids, field order, CRC_EXTRA and trailing-zero truncation: MAVLink 2
serialization, https://mavlink.io/en/guide/serialization.html); the layouts and CRC_EXTRA
are read from pymavlink's message classes, not retyped. Anything else (other messages,
signed frames, garbage, partial frames) takes pymavlink's robust parser
(:func:`new_mavlink`): :func:`unframe` accepts a datagram only if it is nothing but whole,
valid, unsigned frames of the hot messages, and returns None otherwise.

Waiting for the datagrams: comms.busy_wait.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Sequence
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink2

from comms import mavframe

PLANT_SYSID = 200
PLANT_COMPID = 1
AUTOPILOT_COMPID = 1

ARMED_AUTO = mavlink2.MAV_MODE_FLAG_SAFETY_ARMED | mavlink2.MAV_MODE_FLAG_AUTO_ENABLED
_IMU_FIELDS = 0b111111  # xacc..zgyro updated


_ODO = mavlink2.MAVLink_odometry_message
_IMU = mavlink2.MAVLink_highres_imu_message
_ACT = mavlink2.MAVLink_hil_actuator_controls_message
ODOMETRY_ID = _ODO.id
HIGHRES_IMU_ID = _IMU.id
HIL_ACTUATOR_CONTROLS_ID = _ACT.id

_NVI = mavlink2.MAVLink_named_value_int_message
NAMED_VALUE_INT_ID = _NVI.id
_NVI_ENTRY = mavframe.known_messages(_NVI)
_NVI_HEAD = struct.Struct("<Ii10s")  # time_boot_ms, value, name (wire order)
RX_COUNT = b"modem_rx"
TX_COUNT = b"modem_tx"

# msg id -> (CRC_EXTRA as one byte, full payload length incl. extensions)
_HOT = mavframe.known_messages(_ODO, _IMU, _ACT)

# ODOMETRY, wire order: time_usec, x, y, z, q[4], vx, vy, vz, rollspeed, pitchspeed,
# yawspeed | pose_covariance[21], velocity_covariance[21], frame_id, child_frame_id,
# reset_counter, estimator_type, quality. The part after "|" is the same in every sample.
_ODO_HEAD = struct.Struct("<Q13f")
_COV_UNKNOWN = (math.nan,) + (0.0,) * 20  # MAVLink: NaN in the first element = unknown
_ODO_TAIL = struct.pack("<21f21fBBBBb", *_COV_UNKNOWN, *_COV_UNKNOWN,
                        mavlink2.MAV_FRAME_LOCAL_NED, mavlink2.MAV_FRAME_BODY_FRD, 0, 0, 0)
# HIGHRES_IMU, wire order: time_usec, xacc, yacc, zacc, xgyro, ygyro, zgyro | xmag, ymag,
# zmag, abs_pressure, diff_pressure, pressure_alt, temperature, fields_updated, id.
_IMU_HEAD = struct.Struct("<Q6f")
_IMU_TAIL = struct.pack("<7fHB", *(0.0,) * 7, _IMU_FIELDS, 0)
# HIL_ACTUATOR_CONTROLS, wire order: time_usec, flags, controls[16], mode.
_ACT_HEAD = struct.Struct("<QQ4x3f")  # controls[0] (roll) = 0, then pitch, yaw, thrust
_ACT_ZEROS = bytes(4 * 12)  # controls[4..15]
_ACT_READ = struct.Struct("<Q8x4x3f48xB")
for _s, _cls in ((_ODO_HEAD.size + len(_ODO_TAIL), _ODO), (_IMU_HEAD.size + len(_IMU_TAIL), _IMU),
                 (_ACT_HEAD.size + len(_ACT_ZEROS) + 1, _ACT), (_ACT_READ.size, _ACT)):
    assert _s == _cls.unpacker.size, f"{_cls.__name__} layout"  # the dialect changed
del _s, _cls


@dataclass(slots=True)
class SensorSample:
    """What the plant's ideal navigation system reports for one vehicle at one instant."""

    time_usec: int
    pos: tuple[float, float, float]
    quat: tuple[float, float, float, float]
    vel_body: tuple[float, float, float]
    rates: tuple[float, float, float]
    specific_force: tuple[float, float, float]

    @classmethod
    def from_row(cls, time_usec: int, r: Sequence[float]) -> SensorSample:
        """The sample of a navigation row: x y z, q_w q_x q_y q_z, u v w, p q r, f_x f_y f_z."""
        return cls(time_usec, (r[0], r[1], r[2]), (r[3], r[4], r[5], r[6]), (r[7], r[8], r[9]),
                   (r[10], r[11], r[12]), (r[13], r[14], r[15]))

    def row(self) -> tuple[float, ...]:
        """The navigation row of this sample (:meth:`from_row`'s order)."""
        return (*self.pos, *self.quat, *self.vel_body, *self.rates, *self.specific_force)


@dataclass(slots=True)
class ActuatorSample:
    """One ``HIL_ACTUATOR_CONTROLS`` as the plant reads it."""

    time_usec: int
    pitch: float
    yaw: float
    thrust: float
    mode: int


def new_mavlink(sysid: int, compid: int = 1) -> mavlink2.MAVLink:
    """A pymavlink MAVLink 2 encoder/decoder that never raises on garbage (BAD_DATA)."""
    mav = mavlink2.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    mav.robust_parsing = True
    return mav


class Framer:
    """MAVLink 2 framing for one sender: header with its own sequence number, CRC.

    ``seq`` counts every frame this sender sends on the link (MAVLink 2 serialization), so a
    receiver can count losses; :meth:`pack` frames pymavlink messages in the same sequence.
    """

    def __init__(self, sysid: int, compid: int) -> None:
        self.sysid = sysid
        self.compid = compid
        self.seq = 0
        self._mav = new_mavlink(sysid, compid)
        self._odometry = mavframe.HeadFrame(sysid, compid, ODOMETRY_ID, _HOT[ODOMETRY_ID][0],
                                            _ODO_HEAD, _ODO_TAIL)
        self._imu = mavframe.HeadFrame(sysid, compid, HIGHRES_IMU_ID, _HOT[HIGHRES_IMU_ID][0],
                                       _IMU_HEAD, _IMU_TAIL)

    def frame(self, msg_id: int, crc_extra: bytes, payload: bytes) -> bytes:
        """One unsigned frame of a serialized payload (trailing zeros cut, at least 1 byte)."""
        seq, self.seq = self.seq, (self.seq + 1) & 0xFF
        return mavframe.frame(seq, self.sysid, self.compid, msg_id, crc_extra, payload)

    def pack(self, msg: mavlink2.MAVLink_message) -> bytes:
        """Frame any pymavlink message (the slow, general path) in this sender's sequence."""
        self._mav.seq = self.seq
        self.seq = (self.seq + 1) & 0xFF
        return msg.pack(self._mav)

    def state(self, time_usec: int, r: Sequence[float]) -> bytes:
        """The ODOMETRY + HIGHRES_IMU datagram of one navigation row (SensorSample.from_row's
        order; the plant sends its rows without making samples of them, a sample is
        ``state(s.time_usec, s.row())``)."""
        seq = self.seq
        self.seq = (seq + 2) & 0xFF
        return (self._odometry(seq, time_usec, *r[:13])
                + self._imu((seq + 1) & 0xFF, time_usec, r[13], r[14], r[15], r[10], r[11], r[12]))

    def actuators(self, time_usec: int, pitch: float, yaw: float, thrust: float,
                  mode: int) -> bytes:
        """HIL_ACTUATOR_CONTROLS answering the state of ``time_usec``."""
        payload = (_ACT_HEAD.pack(time_usec, mavlink2.HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP,
                                  pitch, yaw, thrust) + _ACT_ZEROS + bytes((mode & 0xFF,)))
        return self.frame(HIL_ACTUATOR_CONTROLS_ID, _HOT[HIL_ACTUATOR_CONTROLS_ID][0], payload)

    def origin(self, lat: float, lon: float, alt: float) -> bytes:
        """GPS_GLOBAL_ORIGIN (degrees, metres; rare, so through pymavlink)."""
        return self.pack(self._mav.gps_global_origin_encode(
            int(round(lat * 1e7)), int(round(lon * 1e7)), int(round(alt * 1000))))


def count_frame(framer: Framer, name: bytes, time_usec: int, value: int) -> bytes:
    """The ``NAMED_VALUE_INT`` ``name`` = ``value`` of the medium's counts (module docstring)."""
    return framer.frame(NAMED_VALUE_INT_ID, _NVI_ENTRY[NAMED_VALUE_INT_ID][0],
                        _NVI_HEAD.pack((time_usec // 1000) & 0xFFFFFFFF, value, name))


def split_count(data: bytes, name: bytes) -> tuple[int | None, bytes]:
    """(value, the rest) if ``data`` starts with a valid count frame ``name``, else
    (None, data) untouched."""
    if len(data) < mavframe.HEADER_LEN + mavframe.CRC_LEN or data[0] != mavframe.STX_V2:
        return None, data
    if data[7] | data[8] << 8 | data[9] << 16 != NAMED_VALUE_INT_ID:
        return None, data
    end = mavframe.HEADER_LEN + data[1] + mavframe.CRC_LEN
    if mavframe.frame_spans_of(data[:end], _NVI_ENTRY) is None:
        return None, data
    _t, value, got = mavframe.unpack_head(_NVI_HEAD, data, 0, end)
    if got.rstrip(b"\0") != name:
        return None, data
    return value, data[end:]


def unframe(data: bytes) -> list[tuple[int, int, int, bytes]] | None:
    """(msg_id, sysid, compid, payload zero-padded to full length) of every frame.

    None unless ``data`` is one or more whole, CRC-valid, unsigned MAVLink 2 frames of
    ODOMETRY, HIGHRES_IMU or HIL_ACTUATOR_CONTROLS (then the caller uses pymavlink's parser).
    """
    return mavframe.unframe(data, _HOT)


def decode_sensors(data: bytes) -> SensorSample | None:
    """The sample of one ODOMETRY + HIGHRES_IMU datagram of the same instant, else None."""
    spans = mavframe.frame_spans_of(data, _HOT)
    if spans is None or len(spans) != 2:
        return None
    (odo_start, odo_end, odo_id), (imu_start, imu_end, imu_id) = spans
    if odo_id != ODOMETRY_ID or imu_id != HIGHRES_IMU_ID:
        return None
    # Only the heads are read: unpacked in place (no payload copies).
    t, x, y, z, qw, qx, qy, qz, u, v, w, p, q, r = mavframe.unpack_head(
        _ODO_HEAD, data, odo_start, odo_end)
    t_imu, fx, fy, fz = mavframe.unpack_head(_IMU_HEAD, data, imu_start, imu_end)[:4]
    if t_imu != t:
        return None
    return SensorSample(t, (x, y, z), (qw, qx, qy, qz), (u, v, w), (p, q, r), (fx, fy, fz))


def decode_actuators_datagram(data: bytes) -> list[tuple[int, ActuatorSample]] | None:
    """(sender sysid, sample) of each HIL_ACTUATOR_CONTROLS of a datagram holding only those."""
    if mavframe.is_whole_frame(data, HIL_ACTUATOR_CONTROLS_ID, _HOT[HIL_ACTUATOR_CONTROLS_ID]):
        # The usual answer (mode != 0: nothing cut), read in place.
        t, pitch, yaw, thrust, mode = _ACT_READ.unpack_from(data, mavframe.HEADER_LEN)
        return [(data[5], ActuatorSample(t, pitch, yaw, thrust, mode))]
    frames = unframe(data)
    if frames is None:
        return None
    out = []
    for msg_id, sysid, _compid, payload in frames:
        if msg_id != HIL_ACTUATOR_CONTROLS_ID:
            return None
        t, pitch, yaw, thrust, mode = _ACT_READ.unpack(payload)
        out.append((sysid, ActuatorSample(t, pitch, yaw, thrust, mode)))
    return out


class SensorAssembler:
    """Joins the ODOMETRY and HIGHRES_IMU of one time step parsed by pymavlink (slow path)."""

    def __init__(self) -> None:
        self._odo: mavlink2.MAVLink_odometry_message | None = None

    def feed(self, msg: mavlink2.MAVLink_message) -> SensorSample | None:
        mid = msg.get_msgId()
        if mid == mavlink2.MAVLINK_MSG_ID_ODOMETRY:
            self._odo = msg
            return None
        if mid != mavlink2.MAVLINK_MSG_ID_HIGHRES_IMU or self._odo is None:
            return None
        odo, self._odo = self._odo, None
        if odo.time_usec != msg.time_usec:
            return None
        return SensorSample(
            odo.time_usec,
            (odo.x, odo.y, odo.z),
            (odo.q[0], odo.q[1], odo.q[2], odo.q[3]),
            (odo.vx, odo.vy, odo.vz),
            (odo.rollspeed, odo.pitchspeed, odo.yawspeed),
            (msg.xacc, msg.yacc, msg.zacc),
        )


def decode_actuators(msg: mavlink2.MAVLink_message) -> ActuatorSample | None:
    """A pymavlink-parsed HIL_ACTUATOR_CONTROLS (slow path), else None."""
    if msg.get_msgId() != mavlink2.MAVLINK_MSG_ID_HIL_ACTUATOR_CONTROLS:
        return None
    c = msg.controls
    return ActuatorSample(msg.time_usec, c[1], c[2], c[3], msg.mode)


HELD_PREFIX = "held: "


def held_text(ids: Sequence[int]) -> bytes:
    """The plant's ``held: <ids>`` STATUSTEXT text; ids as ranges, so that any set of
    vehicle ids 1..32 fits one 50-byte STATUSTEXT."""
    parts: list[str] = []
    ordered = sorted(set(ids))
    k = 0
    while k < len(ordered):
        end = k
        while end + 1 < len(ordered) and ordered[end + 1] == ordered[end] + 1:
            end += 1
        parts.append(str(ordered[k]) if end == k else f"{ordered[k]}-{ordered[end]}")
        k = end + 1
    return (HELD_PREFIX + ",".join(parts)).encode()


def parse_held(text: str) -> list[int] | None:
    """The ids of a ``held: <ids>`` text, or None if it is not one."""
    if not text.startswith(HELD_PREFIX):
        return None
    ids: list[int] = []
    try:
        for part in text[len(HELD_PREFIX):].split(","):
            lo, _, hi = part.partition("-")
            ids.extend(range(int(lo), int(hi or lo) + 1))
    except ValueError:
        return None
    return ids

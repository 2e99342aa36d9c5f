"""The hand-written MAVLink 2 codec of the plant link (comms.hil) against pymavlink, byte for
byte: same frames out, same values in, and anything unusual left to pymavlink's parser."""

from __future__ import annotations

import math
import random
import struct

import pytest
from pymavlink.dialects.v20 import common as mavlink2

from comms import hil, mavudp

_COV = [math.nan] + [0.0] * 20


def _f32(x: float) -> float:
    return struct.unpack("<f", struct.pack("<f", x))[0]


def _sample(rng: random.Random, t_usec: int) -> hil.SensorSample:
    def vec(n: int, scale: float) -> tuple[float, ...]:
        return tuple(rng.uniform(-scale, scale) for _ in range(n))

    return hil.SensorSample(t_usec, vec(3, 3000.0), vec(4, 1.0), vec(3, 3.0), vec(3, 1.0),
                            vec(3, 20.0))


def _pymavlink_sensors(mav: mavlink2.MAVLink, s: hil.SensorSample) -> bytes:
    """The datagram as pymavlink packs it (the reference)."""
    odo = mav.odometry_encode(
        s.time_usec, mavlink2.MAV_FRAME_LOCAL_NED, mavlink2.MAV_FRAME_BODY_FRD,
        *s.pos, list(s.quat), *s.vel_body, *s.rates, _COV, _COV)
    imu = mav.highres_imu_encode(s.time_usec, *s.specific_force, *s.rates,
                                 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0b111111)
    out = odo.pack(mav)
    mav.seq = (mav.seq + 1) % 256
    out += imu.pack(mav)
    mav.seq = (mav.seq + 1) % 256
    return out


def _sensor_datagram(framer: hil.Framer, s: hil.SensorSample) -> bytes:
    """What the plant sends for sample ``s``: its navigation row framed (Framer.state)."""
    return framer.state(s.time_usec, s.row())


def _pymavlink_actuators(mav: mavlink2.MAVLink, t: int, pitch: float, yaw: float,
                         thrust: float, mode: int) -> bytes:
    controls = [0.0, pitch, yaw, thrust] + [0.0] * 12
    out = mav.hil_actuator_controls_encode(
        t, controls, mode, mavlink2.HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP).pack(mav)
    mav.seq = (mav.seq + 1) % 256
    return out


def test_sensor_datagram_matches_pymavlink_byte_for_byte():
    rng = random.Random(5)
    ref = hil.new_mavlink(hil.PLANT_SYSID, hil.PLANT_COMPID)
    framer = hil.Framer(hil.PLANT_SYSID, hil.PLANT_COMPID)
    for k in range(300):  # past one wrap of the sequence number
        s = _sample(rng, k * 10_000)
        assert _sensor_datagram(framer, s) == _pymavlink_sensors(ref, s), k
    assert framer.seq == ref.seq == 600 % 256


def test_sensor_datagram_edge_values_match_pymavlink():
    ref = hil.new_mavlink(hil.PLANT_SYSID, hil.PLANT_COMPID)
    framer = hil.Framer(hil.PLANT_SYSID, hil.PLANT_COMPID)
    for s in (hil.SensorSample(0, (0.0,) * 3, (1.0, 0.0, 0.0, 0.0), (0.0,) * 3, (0.0,) * 3,
                               (0.0, 0.0, -9.81)),
              hil.SensorSample(2**63, (math.inf, -math.inf, math.nan), (0.0,) * 4, (1e30,) * 3,
                               (-0.0,) * 3, (0.0,) * 3)):
        assert _sensor_datagram(framer, s) == _pymavlink_sensors(ref, s)


def test_decoder_reads_heads_cut_by_trailing_zero_truncation():
    """Another sender's HIGHRES_IMU with zero rates and no fields_updated: MAVLink 2 cuts its
    payload into the part the decoder reads in place, which then reads as zeros."""
    mav = hil.new_mavlink(hil.PLANT_SYSID, hil.PLANT_COMPID)
    s = hil.SensorSample(40_000, (1.0, 2.0, 3.0), (1.0, 0.0, 0.0, 0.0), (1.5, 0.0, 0.0),
                         (0.0, 0.0, 0.0), (0.5, 0.0, 0.0))
    odo = mav.odometry_encode(
        s.time_usec, mavlink2.MAV_FRAME_LOCAL_NED, mavlink2.MAV_FRAME_BODY_FRD,
        *s.pos, list(s.quat), *s.vel_body, *s.rates, _COV, _COV).pack(mav)
    imu = mav.highres_imu_encode(s.time_usec, *s.specific_force, *s.rates,
                                 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0).pack(mav)
    assert imu[1] < 12 + 12  # the payload length: time_usec and xacc only
    got = hil.decode_sensors(odo + imu)
    assert got == s


@pytest.mark.parametrize("mode", [0, 1, hil.ARMED_AUTO | 1])
def test_actuator_frame_matches_pymavlink_byte_for_byte(mode):
    rng = random.Random(mode)
    ref = hil.new_mavlink(7, hil.AUTOPILOT_COMPID)
    framer = hil.Framer(7, hil.AUTOPILOT_COMPID)
    cases = [(0, 0.0, 0.0, 0.0)] + [
        (k * 10_000, rng.uniform(-1, 1), rng.uniform(-1, 1), rng.uniform(-1, 1))
        for k in range(1, 50)]
    for t, pitch, yaw, thrust in cases:  # (0, 0, 0, 0) with mode 0 is all zeros: 1 byte left
        assert (framer.actuators(t, pitch, yaw, thrust, mode)
                == _pymavlink_actuators(ref, t, pitch, yaw, thrust, mode))


def test_pack_shares_the_sequence_and_matches_pymavlink():
    ref = hil.new_mavlink(3, 1)
    framer = hil.Framer(3, 1)
    framer.actuators(0, 0.1, 0.2, 0.3, 1)
    hb = ref.heartbeat_encode(mavlink2.MAV_TYPE_SUBMARINE, mavlink2.MAV_AUTOPILOT_GENERIC, 0, 0, 0)
    ref.seq = 1
    assert framer.pack(hb) == hb.pack(ref)
    assert framer.seq == 2
    origin = framer.origin(63.44, 10.4, -1.5)
    msg = ref.parse_buffer(origin)[0]
    assert (msg.latitude, msg.longitude, msg.altitude) == (634400000, 104000000, -1500)
    assert msg.get_seq() == 2


def test_decoders_read_what_pymavlink_writes():
    rng = random.Random(11)
    ref = hil.new_mavlink(hil.PLANT_SYSID, hil.PLANT_COMPID)
    for k in range(50):
        s = _sample(rng, k * 10_000 + 1)
        got = hil.decode_sensors(_pymavlink_sensors(ref, s))
        assert got is not None
        assert got.time_usec == s.time_usec
        for a, b in ((got.pos, s.pos), (got.quat, s.quat), (got.vel_body, s.vel_body),
                     (got.rates, s.rates), (got.specific_force, s.specific_force)):
            assert a == tuple(_f32(x) for x in b)
    act = hil.new_mavlink(4, 1)
    data = _pymavlink_actuators(act, 123, 0.25, -0.5, 0.75, hil.ARMED_AUTO)
    [(sysid, a)] = hil.decode_actuators_datagram(data)
    assert sysid == 4
    assert a == hil.ActuatorSample(123, 0.25, -0.5, 0.75, hil.ARMED_AUTO)
    # Truncated trailing zeros (mode 0, thrust 0) are restored before unpacking.
    data = _pymavlink_actuators(act, 5, 0.5, 0.0, 0.0, 0)
    assert hil.decode_actuators_datagram(data)[0][1] == hil.ActuatorSample(5, 0.5, 0.0, 0.0, 0)


def test_fast_decoder_agrees_with_pymavlink_parser():
    """What the fast path decodes is what the slow path (pymavlink + assembler) decodes."""
    rng = random.Random(2)
    framer = hil.Framer(hil.PLANT_SYSID, hil.PLANT_COMPID)
    parser = hil.new_mavlink(1)
    for k in range(50):
        data = _sensor_datagram(framer, _sample(rng, k))
        asm = hil.SensorAssembler()
        slow = [asm.feed(m) for m in parser.parse_buffer(data)][-1]
        assert hil.decode_sensors(data) == slow


def test_anything_unusual_is_left_to_pymavlink():
    framer = hil.Framer(hil.PLANT_SYSID, hil.PLANT_COMPID)
    good = _sensor_datagram(framer, _sample(random.Random(1), 10))
    assert hil.decode_sensors(good) is not None
    bad_crc = good[:-1] + bytes([good[-1] ^ 1])
    flipped = bytearray(good)
    flipped[40] ^= 0x10
    signed = bytearray(good)
    signed[2] = mavlink2.MAVLINK_IFLAG_SIGNED
    cases = [b"", b"\xfd", good[:-1], good[:100], bad_crc, bytes(flipped), bytes(signed),
             good + b"\x00", framer.origin(1.0, 2.0, 3.0),
             framer.pack(hil.new_mavlink(200).heartbeat_encode(1, 2, 3, 4, 5)),
             bytes(random.Random(3).getrandbits(8) for _ in range(300))]
    for data in cases:
        assert hil.unframe(data) is None, data[:12]
        assert hil.decode_sensors(data) is None
        assert hil.decode_actuators_datagram(data) is None
    # Two samples in a row, or a lone ODOMETRY, are valid frames but not one sensor datagram.
    assert hil.decode_sensors(good + good) is None
    assert hil.decode_sensors(good[:good.index(b"\xfd", 1)]) is None
    assert hil.decode_actuators_datagram(good) is None


def test_actuator_decoder_agrees_with_pymavlink_on_altered_datagrams():
    """The one-whole-frame shortcut (comms.mavframe.is_whole_frame) takes exactly what the
    general scan takes: every single-bit flip, every cut, two frames in one datagram."""
    act = hil.new_mavlink(3, 1)
    good = _pymavlink_actuators(act, 77, 0.25, -0.5, 0.75, hil.ARMED_AUTO)
    cut = _pymavlink_actuators(act, 78, 0.5, 0.0, 0.0, 0)  # trailing zeros cut
    cases = [good, cut, good + cut, good[:-1], good + b"\x00"]
    cases += [good[:i] + bytes([good[i] ^ (1 << b)]) + good[i + 1:]
              for i in range(len(good)) for b in range(8)]
    for data in cases:
        parser = hil.new_mavlink(200)
        msgs = parser.parse_buffer(data) or []
        ok = bool(msgs) and all(m.get_type() == "HIL_ACTUATOR_CONTROLS" for m in msgs)
        want = ([(m.get_srcSystem(), hil.decode_actuators(m)) for m in msgs]
                if ok and sum(len(m.get_msgbuf()) for m in msgs) == len(data) else None)
        assert hil.decode_actuators_datagram(data) == want, data.hex()


def test_mismatched_sample_times_are_refused():
    framer = hil.Framer(hil.PLANT_SYSID, hil.PLANT_COMPID)
    rng = random.Random(4)
    a, b = _sensor_datagram(framer, _sample(rng, 10)), _sensor_datagram(framer, _sample(rng, 20))
    split_a, split_b = a.index(b"\xfd", 1), b.index(b"\xfd", 1)
    assert hil.decode_sensors(a[:split_a] + b[split_b:]) is None


def test_world_command_mapping_follows_the_actuator_table():
    """World.set_command: clip to [-1, 1], NaN/inf -> 0 (and say so), T = thrust T_max,
    delta_s = -pitch delta_max, delta_r = -yaw delta_max (its docstring's table)."""
    from plant_sim.world import World
    from scenario.loader import parse_scenario

    world = World(parse_scenario({"path": [[0, 0, 10], [100, 0, 10]], "speed": 1.5,
                                  "vehicles": [{"id": 1}]}))
    rng = random.Random(9)
    values = [0.0, 1.0, -1.0, 1.5, -7.0, math.nan, math.inf, -math.inf, 1e-300]
    for _ in range(300):
        pitch, yaw, thrust = (rng.choice(values) if rng.random() < 0.3 else rng.uniform(-2, 2)
                              for _ in range(3))
        bad = world.set_command(0, pitch, yaw, thrust)
        clipped = [0.0 if not math.isfinite(c) else max(-1.0, min(1.0, c))
                   for c in (thrust, pitch, yaw)]
        t_max, delta_max = world.vehicle.T_max, world.vehicle.delta_max
        assert world.cmd[0].tolist() == [clipped[0] * t_max, -clipped[1] * delta_max,
                                         -clipped[2] * delta_max]
        assert bad == (not all(math.isfinite(c) for c in (pitch, yaw, thrust)))


def _random_message(cls: type, rng: random.Random) -> mavlink2.MAVLink_message:
    """An instance of ``cls`` with random field values of the right types (some zero, so
    trailing-zero truncation is exercised)."""
    return cls(*_random_args(cls, rng))


def _random_args(cls: type, rng: random.Random) -> list[object]:
    """Random constructor arguments of ``cls`` (declaration order), see _random_message."""
    lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths, strict=True))
    args = []
    for name, ftype in zip(cls.fieldnames, cls.fieldtypes, strict=True):
        n = lengths[name]

        def value(ftype: str = ftype) -> float | int:
            if rng.random() < 0.3:
                return 0
            if ftype in ("float", "double"):
                return rng.uniform(-1e4, 1e4)
            bits = int("".join(c for c in ftype if c.isdigit()) or 8)
            if ftype.startswith("u") or ftype == "char":
                return rng.randrange(0, 2 ** bits)
            return rng.randrange(-2 ** (bits - 1), 2 ** (bits - 1))

        if ftype == "char":
            args.append(bytes(rng.randrange(32, 127) for _ in range(rng.randrange(0, n + 1))))
        elif n:
            args.append([value() for _ in range(n)])
        else:
            args.append(value())
    return args


def test_mavframe_frames_every_common_message_like_pymavlink() -> None:
    """comms.mavframe.frame_message (the autopilot's unsigned GCS link) gives pymavlink's bytes
    for every message of the common dialect, random values, any sequence number and ids."""
    from comms import mavframe

    rng = random.Random(5)
    mav = mavlink2.MAVLink(None, srcSystem=7, srcComponent=1)
    checked = 0
    for cls in mavlink2.mavlink_map.values():
        for _ in range(3):
            msg = _random_message(cls, rng)
            mav.seq = rng.randrange(256)
            mav.srcSystem, mav.srcComponent = rng.randrange(1, 255), rng.randrange(256)
            want = msg.pack(mav)
            assert mavframe.frame_message(msg, mav.seq, mav.srcSystem, mav.srcComponent) == \
                want, cls.__name__
            assert msg.pack(mav) == want  # still packs through pymavlink afterwards
            checked += 1
    assert checked >= 3 * 200  # the common dialect has ~230 messages


def test_mavframe_encoder_serializes_like_pymavlink() -> None:
    """comms.mavframe.Encoder (the telemetry streams) gives pymavlink's payload for every
    message of the common dialect without array fields, and refuses the others; framed by the
    GCS link, the bytes are pymavlink's, and signed, a keyed receiver takes the same fields."""
    from autopilot.gcs_link import GcsLink
    from comms import mavframe

    class _Sock:
        def sendto(self, data: bytes, addr: object) -> None: ...

    key = bytes(range(32))
    plain = GcsLink(4, _Sock(), None, lambda link: None, None)  # type: ignore[arg-type]
    signed = GcsLink(4, _Sock(), None, lambda link: None, None, key=key)  # type: ignore[arg-type]
    ref = mavlink2.MAVLink(None, srcSystem=4, srcComponent=1)
    rx = mavudp.new_mavlink(200, 1, key)
    rng = random.Random(8)
    checked = refused = 0
    for cls in mavlink2.mavlink_map.values():
        if any(n != 1 for n in cls.lengths):
            with pytest.raises(ValueError, match="array fields"):
                mavframe.Encoder(cls)
            refused += 1
            continue
        encode = mavframe.Encoder(cls)
        for _ in range(3):
            args = _random_args(cls, rng)
            packed = encode(*args)
            assert packed.payload == mavframe.payload_of(cls(*args)), cls.__name__
            ref.seq = plain.mav.seq
            want_bytes = cls(*args).pack(ref)
            assert plain.pack(packed) == want_bytes, cls.__name__
            got = [m for m in rx.parse_buffer(signed.pack(packed)) or [] if not mavudp.is_bad(m)]
            assert len(got) == 1 and got[0]._signed, cls.__name__
            (want,) = mavlink2.MAVLink(None).parse_buffer(want_bytes)  # the wire's values
            for name in cls.fieldnames:
                assert _same(getattr(got[0], name), getattr(want, name)), (cls.__name__, name)
            checked += 1
    assert checked >= 3 * 140 and refused >= 20  # 145 and 65 in pymavlink 2.4.50


def _same(a: object, b: object) -> bool:
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    return type(a) is type(b) and a == b


def test_mavframe_decodes_every_common_message_like_pymavlink() -> None:
    """comms.mavframe.decode_datagram builds the messages pymavlink's parser builds (class,
    every field, header, raw frame, CRC) for datagrams of random messages of every kind."""
    from comms import mavframe

    rng = random.Random(11)
    tx = mavlink2.MAVLink(None, srcSystem=3, srcComponent=1)
    rx = hil.new_mavlink(255, 190)
    classes = list(mavlink2.mavlink_map.values())
    for k in range(0, len(classes), 3):
        data = b""
        for cls in classes[k:k + 3]:
            tx.seq, tx.srcSystem, tx.srcComponent = (rng.randrange(256), rng.randrange(1, 255),
                                                     rng.randrange(256))
            data += _random_message(cls, rng).pack(tx)
        fast = mavframe.decode_datagram(data)
        slow = _pymavlink_parse(rx, data)
        assert fast is not None and len(fast) == len(slow)
        for f, s in zip(fast, slow, strict=True):
            assert type(f) is type(s), s.get_type()
            for name in s.get_fieldnames():
                assert _same(getattr(f, name), getattr(s, name)), (s.get_type(), name)
            assert f.get_msgbuf() == s.get_msgbuf() and f.get_payload() == s.get_payload()
            assert (f.get_crc(), f.get_seq(), f.get_srcSystem(), f.get_srcComponent(),
                    f.get_msgId(), f.get_signed()) == (s.get_crc(), s.get_seq(),
                                                      s.get_srcSystem(), s.get_srcComponent(),
                                                      s.get_msgId(), s.get_signed())
            assert vars(f.get_header()) == vars(s.get_header())


def _pymavlink_parse(mav: mavlink2.MAVLink, data: bytes) -> list[mavlink2.MAVLink_message]:
    mav.buf, mav.buf_index = bytearray(), 0
    return mav.parse_buffer(data) or []


def test_mavframe_leaves_anything_unusual_to_pymavlink() -> None:
    from comms import mavframe

    mav = mavlink2.MAVLink(None, srcSystem=3, srcComponent=1)
    good = mav.heartbeat_encode(1, 2, 3, 4, 5).pack(mav)
    signed = bytearray(good)
    signed[2] = mavlink2.MAVLINK_IFLAG_SIGNED
    v1 = mav.heartbeat_encode(1, 2, 3, 4, 5).pack(mav, force_mavlink1=True)
    unknown = bytearray(good)
    unknown[7] = 0xEE  # an id outside the dialect (CRC then wrong too)
    for data in (b"", good[:-1], good + b"\x00", bytes(signed), v1, bytes(unknown),
                 good[:-1] + bytes([good[-1] ^ 0x55])):
        assert mavframe.decode_datagram(data) is None, data
    assert [m.get_type() for m in mavframe.decode_datagram(good + good)] == ["HEARTBEAT"] * 2

"""Timing of the plant link's hand-written MAVLink 2 codec (comms.hil) against pymavlink's.

The codec exists to be cheap: the plant frames every vehicle's sensor datagram and every
autopilot decodes one each control step. The suite checks that it is byte-for-byte right
(tests/protocol/test_hil_codec.py); how fast it is belongs here, where a busy machine makes a
figure noisy instead of a test flaky.
"""

from __future__ import annotations

import random
import timeit
from typing import Any

from pymavlink.dialects.v20 import common as mavlink2

from comms import hil

_COV = [float("nan")] + [0.0] * 20


def _sample(seed: int = 0) -> hil.SensorSample:
    rng = random.Random(seed)

    def vec(n: int, scale: float) -> tuple[float, ...]:
        return tuple(rng.uniform(-scale, scale) for _ in range(n))

    return hil.SensorSample(10, vec(3, 3000.0), vec(4, 1.0), vec(3, 3.0), vec(3, 1.0),
                            vec(3, 20.0))


def _best_us(fn, number: int = 200, repeat: int = 30) -> float:
    """Best of ``repeat`` batches: on a loaded machine some batch runs unpreempted."""
    return round(min(timeit.repeat(fn, number=number, repeat=repeat)) / number * 1e6, 2)


def codec_timing() -> dict[str, Any]:
    """Microseconds per sensor datagram (ODOMETRY + HIGHRES_IMU) encoded and decoded, by the
    project's codec and by pymavlink's generic packer and parser."""
    framer = hil.Framer(hil.PLANT_SYSID, hil.PLANT_COMPID)
    s = _sample()
    data = framer.state(s.time_usec, s.row())
    mav = mavlink2.MAVLink(None, srcSystem=hil.PLANT_SYSID, srcComponent=hil.PLANT_COMPID)

    def pymavlink_encode() -> bytes:
        odo = mav.odometry_encode(s.time_usec, mavlink2.MAV_FRAME_LOCAL_NED,
                                  mavlink2.MAV_FRAME_BODY_FRD, *s.pos, list(s.quat),
                                  *s.vel_body, *s.rates, _COV, _COV)
        imu = mav.highres_imu_encode(s.time_usec, *s.specific_force, *s.rates,
                                     0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0b111111)
        return odo.pack(mav) + imu.pack(mav)

    def pymavlink_decode() -> None:
        parser = mavlink2.MAVLink(None)
        parser.parse_buffer(data)

    return {
        "encode_us": _best_us(lambda: framer.state(s.time_usec, s.row())),
        "decode_us": _best_us(lambda: hil.decode_sensors(data)),
        "pymavlink_encode_us": _best_us(pymavlink_encode),
        "pymavlink_decode_us": _best_us(pymavlink_decode),
    }

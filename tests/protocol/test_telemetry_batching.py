"""Telemetry batching of the autopilot's GCS link (autopilot.gcs_link.GcsLink.send_telemetry):
fast ticks share datagrams, slow ticks (real time) leave at once, nothing waits longer than
TELEMETRY_HOLD, and other messages never overtake held telemetry (sequence order)."""

from __future__ import annotations

import logging
import socket
from collections.abc import Iterator

import pytest
from pymavlink.dialects.v20 import common as mavlink2

from autopilot.gcs_link import BATCH_BYTES, TELEMETRY_HOLD, GcsLink
from autopilot.params import ParamStore
from comms.mavframe import decode_datagram


class _Quiet:
    """A mission server that does nothing (not exercised here)."""

    def tick(self, wall: float) -> None:
        pass


@pytest.fixture
def link() -> Iterator[tuple[GcsLink, socket.socket]]:
    """A link on a loopback socket, with one ground station (``gcs``) as its peer."""
    own = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    gcs = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        own.bind(("127.0.0.1", 0))
        gcs.bind(("127.0.0.1", 0))
        gcs.settimeout(0.0)
        lk = GcsLink(1, own, ParamStore(), lambda _link: _Quiet(), logging.getLogger("t"))
        lk.peers[gcs.getsockname()] = 0.0
        yield lk, gcs
    finally:
        own.close()
        gcs.close()


def _received(gcs: socket.socket) -> list[list[mavlink2.MAVLink_message]]:
    out = []
    while True:
        try:
            data = gcs.recv(65535)
        except BlockingIOError:
            return out
        msgs = decode_datagram(data)
        assert msgs is not None, data
        out.append(msgs)


def _tick(lk: GcsLink, t_ms: int) -> list[mavlink2.MAVLink_message]:
    """One 10 Hz tick's worth of streams (about 330 bytes of frames)."""
    mav = lk.mav
    return [mav.attitude_encode(t_ms, 0.1, 0.2, 0.3, 0.0, 0.0, 0.0),
            mav.local_position_ned_encode(t_ms, 1.0, 2.0, 3.0, 0.0, 0.0, 0.0),
            *[mav.named_value_float_encode(t_ms, n, 1.5) for n in (b"u_c", b"x_along", b"xi",
                                                                   b"e_y", b"e_z", b"form_err")]]


def test_fast_ticks_share_full_datagrams_in_order(link) -> None:
    lk, gcs = link
    wall = 100.0
    for k in range(12):  # 12 ticks 2.5 ms apart (lockstep at 40x)
        lk.send_telemetry(_tick(lk, 100 * k), wall + 0.0025 * k)
    lk.flush_telemetry()
    grams = _received(gcs)
    assert 3 <= len(grams) <= 6  # 12 ticks, at most BATCH_BYTES per datagram
    assert all(sum(len(m.get_msgbuf()) for m in g) <= BATCH_BYTES for g in grams)
    msgs = [m for g in grams for m in g]
    assert len(msgs) == 12 * 8
    assert [m.get_seq() for m in msgs] == [k % 256 for k in range(len(msgs))]
    assert [m.time_boot_ms for m in msgs if m.get_type() == "ATTITUDE"] == \
        [100 * k for k in range(12)]


def test_slow_ticks_leave_at_once(link) -> None:
    lk, gcs = link
    for k in range(3):  # real time: 100 ms apart
        lk.send_telemetry(_tick(lk, 100 * k), 50.0 + 0.1 * k)
        assert len(_received(gcs)) == 1


def test_held_frames_leave_within_the_hold_time(link) -> None:
    lk, gcs = link
    lk.send_telemetry(_tick(lk, 0), 10.0)  # the first tick: nothing came just before
    assert [len(g) for g in _received(gcs)] == [8]
    lk.send_telemetry(_tick(lk, 100), 10.001)  # 1 ms after the last: held
    assert _received(gcs) == []
    lk.flush_telemetry(10.001 + TELEMETRY_HOLD / 2)  # not due yet
    assert _received(gcs) == []
    lk.flush_telemetry(10.001 + TELEMETRY_HOLD + 1e-9)  # the oldest held frame is due
    assert [len(g) for g in _received(gcs)] == [8]


def test_other_messages_flush_held_telemetry_first(link) -> None:
    lk, gcs = link
    lk.send_telemetry(_tick(lk, 0), 20.0)
    lk.send_telemetry(_tick(lk, 100), 20.001)  # held
    lk.broadcast(lk.mav.heartbeat_encode(12, 0, 0, 0, 0))
    msgs = [m for g in _received(gcs) for m in g]
    assert msgs[-1].get_type() == "HEARTBEAT" and len(msgs) == 17
    assert [m.get_seq() for m in msgs] == list(range(17))


def test_no_ground_station_holds_nothing(link) -> None:
    lk, gcs = link
    lk.peers.clear()
    lk.send_telemetry(_tick(lk, 0), 30.0)
    lk.send_telemetry(_tick(lk, 100), 30.001)
    lk.peers[gcs.getsockname()] = 0.0
    lk.flush_telemetry()
    assert _received(gcs) == []

"""The ground station's receive path (gcs_tools.link.client.VehicleLink): every frame goes
to the tlog as received, only the messages something reads are decoded, frame listeners get
raw payloads, and datagrams the fast path does not take still get pymavlink's parser."""

from __future__ import annotations

import socket
import struct
import time
from pathlib import Path

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as M

from gcs_tools.link.client import VehicleLink, message_ids
from gcs_tools.link.tlog import SIM_TIME_STREAMS, TlogWriter
from gcs_tools.run.progress import LiveState


def _wait(cond, timeout: float = 10.0) -> None:
    end = time.monotonic() + timeout
    while not cond():
        assert time.monotonic() < end, "timed out"
        time.sleep(0.01)


def test_tlog_gets_everything_listeners_only_their_types(tmp_path: Path) -> None:
    vehicle = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    vehicle.bind(("127.0.0.1", 0))
    vehicle.settimeout(10)
    mav = M.MAVLink(None, srcSystem=1, srcComponent=1)
    objects: list[M.MAVLink_message] = []
    frames: list[tuple[int, int, bytes]] = []
    sent = [mav.attitude_encode(1000, 0.1, 0.2, 0.3, 0.0, 0.0, 0.0),
            mav.named_value_float_encode(1000, b"xi", 2.5),
            mav.local_position_ned_encode(1000, 1.0, 2.0, 3.0, 0.0, 0.0, 0.0),
            mav.heartbeat_encode(M.MAV_TYPE_SUBMARINE, M.MAV_AUTOPILOT_GENERIC, 0, 0, 0)]
    raw = [bytes(m.pack(mav)) for m in sent]
    path = tmp_path / "t.tlog"
    try:
        with TlogWriter(path) as tlog:
            link = VehicleLink(1, "127.0.0.1", vehicle.getsockname()[1], tlog)
            link.add_listener(objects.append, ["ATTITUDE"])
            link.add_frame_listener(lambda *f: frames.append(f), ["NAMED_VALUE_FLOAT"])
            with link.start():
                _, gcs = vehicle.recvfrom(65535)  # the link's first HEARTBEAT
                vehicle.sendto(b"".join(raw), gcs)  # one datagram: the fast path
                # A truncated frame after a whole one: pymavlink's parser, every message.
                vehicle.sendto(raw[1] + raw[0][:9], gcs)
                _wait(lambda: link.received >= 5)
                assert link.last_heartbeat is not None  # always decoded
    finally:
        vehicle.close()
    assert [m.get_type() for m in objects] == ["ATTITUDE"]
    assert objects[0].roll == pytest.approx(0.1) and objects[0].get_msgbuf() == raw[0]
    # The NAMED_VALUE_FLOAT of both datagrams, as zero-padded wire-order payloads.
    assert len(frames) == 2 and {f[:2] for f in frames} == {(1, M.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT)}
    for _, _, payload in frames:
        t_ms, value, name = struct.unpack("<If10s", payload)
        assert (t_ms, value, name.rstrip(b"\0")) == (1000, 2.5, b"xi")
    log = mavutil.mavlink_connection(str(path))
    got = []
    while (m := log.recv_match()) is not None:
        got.append(bytes(m.get_msgbuf()))
    assert got == raw + [raw[1]]  # every whole frame, as sent (the truncated one is not one)


def test_every_stream_the_live_state_takes_the_time_from_leads_with_it() -> None:
    """LiveState reads time_boot_ms at the start of the wire-order payload of these streams."""
    for name in SIM_TIME_STREAMS:
        cls = M.mavlink_map[next(iter(message_ids([name])))]
        assert cls.ordered_fieldnames[0] == "time_boot_ms" and cls.unpacker.format[:2] == "<I"


def _telemetry_frames(sysid: int) -> list[bytes]:
    """A datagram's worth of a vehicle's telemetry, as its autopilot frames it: streams with
    the simulated time, the watched and other NAMED_VALUE_FLOATs (one with a value of 0, whose
    payload MAVLink 2 cuts), a message without the time, and one of another vehicle."""
    mav = M.MAVLink(None, srcSystem=sysid, srcComponent=1)
    other = M.MAVLink(None, srcSystem=sysid + 1, srcComponent=1)
    msgs = [(mav, mav.attitude_encode(2500, 0.1, 0.0, 0.0, 0.0, 0.0, 0.0)),
            (mav, mav.named_value_float_encode(2500, b"e_y", 1.5)),
            (mav, mav.named_value_float_encode(2500, b"e_z", 0.0)),
            (mav, mav.named_value_float_encode(2500, b"xi", 40.0)),
            (mav, mav.named_value_float_encode(2500, b"u_c", 9.0)),
            (mav, mav.nav_controller_output_encode(0.0, 0.0, 0, 0, 0, 0.0, 0.0, 0.0)),
            (other, other.named_value_float_encode(9000, b"xi", -7.0)),
            (mav, mav.local_position_ned_encode(2600, 1.0, 2.0, 3.0, 0.0, 0.0, 0.0)),
            (mav, mav.named_value_float_encode(2600, b"xi", 40.2)),
            (mav, mav.named_value_float_encode(2600, b"e_y", -0.25))]
    return [bytes(m.pack(owner)) for owner, m in msgs]


def test_live_state_of_a_datagram_is_that_of_its_messages() -> None:
    """LiveState.on_datagram leaves the newest time and the watched values of the vehicle's
    messages as pymavlink decodes them, in their order (the other vehicle's frame left out as
    the transport leaves it out)."""
    raw = _telemetry_frames(2)
    data = b"".join(raw)
    spans, at = [], 0
    for f in raw:
        spans.append((at, at + len(f), f[7] | f[8] << 8 | f[9] << 16))
        at += len(f)
    own = [sp for sp in spans if data[sp[0] + 5] == 2]
    decoded = [M.MAVLink(None).decode(bytearray(f)) for f in raw]
    mine = [m for m in decoded if m.get_srcSystem() == 2]
    named = [(m.time_boot_ms, m.name, m.value) for m in mine
             if m.get_type() == "NAMED_VALUE_FLOAT"]
    state = LiveState([2], clock=lambda: 5.0)
    state.on_datagram(2, data, own)
    v = state.vehicles[2]
    assert v.t == max(getattr(m, "time_boot_ms", 0) for m in mine) * 1e-3 == 2.6
    last = {n: val for _, n, val in named}
    assert (v.e_y, v.e_z, v.xi) == (last["e_y"], last["e_z"], last["xi"]) == (-0.25, 0.0,
                                                                              last["xi"])
    assert list(v.xi_history) == [(t, val) for t, n, val in named if n == "xi"]
    assert v.wall_advanced == 5.0
    no_time = [sp for sp in own if sp[2] == M.MAVLINK_MSG_ID_NAV_CONTROLLER_OUTPUT]
    state.on_datagram(2, data, no_time)
    assert state.vehicles[2].t == 2.6  # nothing with a time: nothing changes


def test_live_state_holds_the_newest_datagrams_until_asked() -> None:
    """The receive thread only holds a datagram; the first question reads what is held, the
    newest HELD per vehicle (the state is the newest telemetry's either way)."""
    from gcs_tools.run.progress import HELD

    mav = M.MAVLink(None, srcSystem=2, srcComponent=1)
    state = LiveState([2], clock=lambda: 7.0)
    for k in range(HELD + 5):
        frame = bytes(mav.named_value_float_encode(1000 + 100 * k, b"xi", float(k)).pack(mav))
        state.on_datagram(2, frame, [(0, len(frame), M.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT)])
    assert state._vehicles[2].xi_history == type(state._vehicles[2].xi_history)()  # unread
    assert state.sim_time() == (1000 + 100 * (HELD + 4)) * 1e-3
    v = state.vehicles[2]
    assert v.xi == float(HELD + 4) and v.wall_advanced == 7.0
    assert [t for t, _ in v.xi_history] == [1000 + 100 * k for k in range(5, HELD + 5)]


@pytest.mark.parametrize("signed", [False, True])
def test_datagram_listeners_get_the_vehicles_frames_on_both_paths(signed: bool) -> None:
    """One call per datagram on the fast path, one per message on pymavlink's (signed) path:
    the vehicle's own MAVLink 2 frames, nobody else's."""
    vehicle = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    vehicle.bind(("127.0.0.1", 0))
    vehicle.settimeout(10)
    key = bytes(range(32))
    calls: list[tuple[int, bytes, list[tuple[int, int, int]]]] = []
    if signed:
        mav = M.MAVLink(None, srcSystem=1, srcComponent=1)
        mav.signing.secret_key, mav.signing.sign_outgoing = key, True
        mav.signing.timestamp = int((time.time() - 1420070400) * 1e5)
        raw = [bytes(mav.named_value_float_encode(2500 + k, b"xi", float(k)).pack(mav))
               for k in range(3)]
    else:
        raw = _telemetry_frames(1)
    try:
        link = VehicleLink(1, "127.0.0.1", vehicle.getsockname()[1], None,
                           signing_key=key if signed else None)
        link.add_datagram_listener(lambda *c: calls.append(c))
        with link.start():
            _, gcs = vehicle.recvfrom(65535)
            vehicle.sendto(b"".join(raw), gcs)
            _wait(lambda: sum(len(c[2]) for c in calls) >= (3 if signed else 9))
    finally:
        vehicle.close()
    assert all(sysid == 1 for sysid, _, _ in calls)
    frames = [data[a:b] for _, data, spans in calls for a, b, _ in spans]
    assert frames == [f for f in raw if f[5] == 1]  # as sent, the other vehicle's left out
    assert len(calls) == (3 if signed else 1)


def test_unknown_message_types_are_refused() -> None:
    with pytest.raises(ValueError, match="NO_SUCH"):
        message_ids(["ATTITUDE", "NO_SUCH"])

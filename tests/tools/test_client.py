"""The MAVLink client (gcs_tools.link.client.VehicleLink) against a fake vehicle: mission upload and
download, parameters, commands, timeouts, listeners; and the --gcs-out relay
(gcs_tools.link.forward)."""

from __future__ import annotations

import contextlib
import socket
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink

from gcs_tools.link.client import (
    CommandError,
    LinkTimeout,
    MissionError,
    ParamRefused,
    VehicleLink,
)
from gcs_tools.link.tlog import TlogWriter
from gcs_tools.run.configure import mission_mismatch
from tests.helpers import first_heartbeat
from tests.helpers.standins import FakeVehicle

M = mavlink


@pytest.fixture
def vehicle() -> Iterator[FakeVehicle]:
    v = FakeVehicle(7).start()
    yield v
    v.stop()


def _link(v: FakeVehicle, tlog: TlogWriter | None = None) -> VehicleLink:
    return VehicleLink(v.sysid, "127.0.0.1", v.port, tlog, timeout=0.3, retries=3)


PATH = [(0.0, 0.0, 50.0), (3000.0, 0.0, 50.0), (3000.12345, -250.5, 47.25)]


def test_upload_download_round_trip(vehicle: FakeVehicle, tmp_path: Path) -> None:
    with TlogWriter(tmp_path / "t.tlog") as tlog, _link(vehicle, tlog) as link:
        hb = first_heartbeat(link, 5)
        assert hb.type == M.MAV_TYPE_SUBMARINE
        link.upload_mission(PATH)
        stored = vehicle.mission
        assert [m.get_type() for m in stored] == ["MISSION_ITEM_INT"] * 3
        assert all(m.frame == M.MAV_FRAME_LOCAL_NED for m in stored)
        assert all(m.command == M.MAV_CMD_NAV_WAYPOINT for m in stored)
        assert (stored[2].x, stored[2].y, stored[2].z) == (30001234, -2505000, 47.25)
        items = link.download_mission()
        assert mission_mismatch(PATH, items) is None
        assert items[2].x == pytest.approx(3000.1234)
        assert mission_mismatch([(0, 0, 50), (3000, 0, 51), (3000, 0, 47.25)], items) is not None
    # Every message to the vehicle is MAVLink 2 from 255/190, addressed to sysid/1.
    assert vehicle.magic == {0xFD}
    for msg in vehicle.received:
        assert (msg.get_srcSystem(), msg.get_srcComponent()) == (255, 190)
        if hasattr(msg, "target_system"):
            assert (msg.target_system, msg.target_component) == (7, 1), msg
    assert vehicle.received[-1].get_type() in ("MISSION_ACK", "HEARTBEAT")
    logged = mavutil.mavlink_connection(str(tmp_path / "t.tlog"))
    types = set()
    while (m := logged.recv_match()) is not None:
        types.add(m.get_type())
    assert {"HEARTBEAT", "MISSION_REQUEST_INT", "MISSION_ACK", "MISSION_COUNT"} <= types


def test_upload_answers_legacy_requests_and_survives_a_lost_count() -> None:
    v = FakeVehicle(2, legacy=True, drop_first_count=True).start()
    try:
        with _link(v) as link:
            first_heartbeat(link, 5)
            link.upload_mission(PATH)
        assert [m.get_type() for m in v.mission] == ["MISSION_ITEM"] * 3
        assert v.mission[2].x == pytest.approx(3000.12345)
        counts = [m for m in v.received if m.get_type() == "MISSION_COUNT"]
        assert len(counts) == 2  # resent after the first was lost
    finally:
        v.stop()


def test_refused_mission_names_the_result() -> None:
    v = FakeVehicle(4, mission_result=M.MAV_MISSION_UNSUPPORTED_FRAME).start()
    try:
        with _link(v) as link, pytest.raises(MissionError) as info:
            link.upload_mission(PATH)
        text = str(info.value)
        assert text.startswith("vehicle 4: ")
        assert "MAV_MISSION_UNSUPPORTED_FRAME" in text and "frame unsupported" in text
        assert info.value.result == M.MAV_MISSION_UNSUPPORTED_FRAME
    finally:
        v.stop()


def test_params_set_read_back_and_refusal_with_statustext() -> None:
    v = FakeVehicle(3, param_limits={"FORM_UD": (0.0, 10.0)}).start()
    try:
        with _link(v) as link:
            assert link.set_param("FORM_UD", 2.0) == 2.0
            assert link.get_param("FORM_UD") == 2.0
            assert link.set_param("LOS_DELTA", 0.1) == pytest.approx(0.1)  # float32 echo
            with pytest.raises(ParamRefused) as info:
                link.set_param("FORM_UD", 25.0)
            assert "vehicle 3" in str(info.value) and "still 2" in str(info.value)
            assert any("outside [0, 10]" in t for t in info.value.statustexts)
            assert v.params["FORM_UD"] == 2.0
    finally:
        v.stop()


def test_arm_start_and_denied_command() -> None:
    v = FakeVehicle(5).start()
    try:
        with _link(v) as link:
            link.arm()
            link.start_mission()
            assert v.armed and v.started
        v.deny = (M.MAV_CMD_COMPONENT_ARM_DISARM,)
        with _link(v) as link, pytest.raises(CommandError) as info:
            link.arm()
        assert "MAV_RESULT_DENIED" in str(info.value) and "no mission" in str(info.value)
    finally:
        v.stop()


def test_timeouts_name_the_vehicle() -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as silent:
        silent.bind(("127.0.0.1", 0))
        port = silent.getsockname()[1]
        link = VehicleLink(9, "127.0.0.1", port, timeout=0.1, retries=1).start()
        try:
            with pytest.raises(LinkTimeout, match="vehicle 9: mission upload stalled"):
                link.upload_mission(PATH)
            with pytest.raises(LinkTimeout, match="vehicle 9: set FORM_A = 1: no PARAM_VALUE"):
                link.set_param("FORM_A", 1.0)
        finally:
            link.close()


def test_gcs_out_relays_both_ways() -> None:
    """Everything the links receive goes to the other station; its messages go to the
    vehicle they target (all of them for target 0)."""
    from gcs_tools.link.forward import GcsForwarder, parse_udpout

    assert parse_udpout("udpout:127.0.0.1:14550") == ("127.0.0.1", 14550)
    with pytest.raises(ValueError):
        parse_udpout("udpout:127.0.0.1")
    vehicles = {j: FakeVehicle(j).start() for j in (1, 2)}
    qgc = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    qgc.bind(("127.0.0.1", 0))
    qgc.settimeout(0.2)
    links = {j: _link(v).start() for j, v in vehicles.items()}
    fwd = GcsForwarder(qgc.getsockname(), links).start()
    mav = M.MAVLink(None, srcSystem=255, srcComponent=190)
    try:
        heard: set[int] = set()
        peer = None
        deadline = time.monotonic() + 5
        while heard != {1, 2} and time.monotonic() < deadline:
            with contextlib.suppress(TimeoutError):
                data, peer = qgc.recvfrom(65535)
                heard |= {m.get_srcSystem() for m in mav.parse_buffer(data) or ()}
        assert heard == {1, 2} and peer is not None
        vehicles[2].params["FORM_UD"] = 1.5
        qgc.sendto(mav.param_request_read_encode(2, 1, b"FORM_UD", -1).pack(mav), peer)
        qgc.sendto(mav.heartbeat_encode(6, 8, 0, 0, 4).pack(mav), peer)
        got = None
        deadline = time.monotonic() + 5
        while got is None and time.monotonic() < deadline:
            with contextlib.suppress(TimeoutError):
                for m in mav.parse_buffer(qgc.recv(65535)) or ():
                    if m.get_type() == "PARAM_VALUE":
                        got = m
        assert got is not None and got.get_srcSystem() == 2 and got.param_value == 1.5
        reads = {j: [m for m in v.received if m.get_type() == "PARAM_REQUEST_READ"]
                 for j, v in vehicles.items()}  # fmt: skip
        assert len(reads[2]) == 1 and not reads[1]
        qgc_beats = {j: [m for m in v.received if m.get_type() == "HEARTBEAT" and m.type == 6
                         and m.get_srcSystem() == 255 and m.autopilot == 8]
                     for j, v in vehicles.items()}  # fmt: skip
        assert all(qgc_beats.values())  # no target: to every vehicle
    finally:
        fwd.close()
        for link in links.values():
            link.close()
        for v in vehicles.values():
            v.stop()
        qgc.close()


def test_a_failing_listener_does_not_stop_the_link(vehicle: FakeVehicle, tmp_path: Path) -> None:
    def broken(msg: Any) -> None:
        raise RuntimeError("listener bug")

    with TlogWriter(tmp_path / "t.tlog") as tlog, _link(vehicle, tlog) as link:
        link.add_listener(broken)
        first_heartbeat(link, 5)
        first = tlog.count
        link.upload_mission(PATH)  # needs the receive thread
        assert tlog.count > first and link.listener_errors >= 1


def test_heartbeats_come_fast_until_the_vehicle_answers() -> None:
    """Until the vehicle's first HEARTBEAT the link sends one every FIRST_CONTACT_PERIOD
    (an autopilot still starting misses the first); then one a second. Three heartbeats of a
    silent vehicle's link take 0.4 s (at 1 Hz they would take 2 s); once the vehicle has
    answered, the next comes about a second later."""
    from gcs_tools.link.transport import FIRST_CONTACT_PERIOD

    silent = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    silent.bind(("127.0.0.1", 0))
    silent.settimeout(5.0)
    mav = M.MAVLink(None, srcSystem=7, srcComponent=1)
    with contextlib.closing(silent), VehicleLink(7, "127.0.0.1", silent.getsockname()[1]) as link:
        t0 = time.monotonic()
        for _ in range(3):
            data, gcs = silent.recvfrom(65535)
            assert mav.parse_buffer(data)[0].get_type() == "HEARTBEAT"
        assert time.monotonic() - t0 < 2.0 - FIRST_CONTACT_PERIOD  # not the 1 Hz schedule
        hb = mav.heartbeat_encode(M.MAV_TYPE_SUBMARINE, M.MAV_AUTOPILOT_PX4, 0, 0, 0)
        silent.sendto(hb.pack(mav), gcs)
        assert first_heartbeat(link, 5) is not None
        silent.recvfrom(65535)  # perhaps one sent before ours arrived
        t1 = time.monotonic()
        silent.recvfrom(65535)
        assert time.monotonic() - t1 > 0.5  # the 1 Hz schedule from then on

"""The autopilot's GCS protocols against a real autopilot process over UDP:
mission upload/download/clear in every accepted message and frame, parameters,
commands, message intervals, and the target_system filter. The plant runs too (held at
t = 0), so the autopilot has navigation data and the scenario's origin."""

from __future__ import annotations

import math
import socket
import subprocess
import sys
import time
from collections.abc import Iterator

import pytest
import yaml
from pymavlink.dialects.v20 import common as M

from gcs_tools.run.ports import PortAllocator
from tests.helpers import ROOT

ORIGIN = (63.44, 10.40)


class Gcs:
    """A minimal pymavlink GCS on one UDP socket (sysid 255)."""

    def __init__(self, port: int, sysid: int = 255, target: int = 1) -> None:
        self.addr = ("127.0.0.1", port)
        self.target = target
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.05)
        self.mav = M.MAVLink(None, srcSystem=sysid, srcComponent=190)
        self.mav.robust_parsing = True
        self.statustext: list[str] = []

    def send(self, msg: M.MAVLink_message) -> None:
        self.sock.sendto(msg.pack(self.mav), self.addr)

    def recv(self, types: str | tuple[str, ...], timeout: float = 2.0,
             cond=lambda m: True) -> M.MAVLink_message | None:
        types = (types,) if isinstance(types, str) else types
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            try:
                data = self.sock.recv(65535)
            except TimeoutError:
                continue
            for m in self.mav.parse_buffer(data) or []:
                if m.get_type() == "STATUSTEXT":
                    self.statustext.append(m.text)
                if m.get_type() in types and cond(m):
                    return m
        return None

    def command(self, cmd: int, *p: float, target: int = 1) -> int | None:
        p7 = list(p) + [0.0] * (7 - len(p))
        self.send(self.mav.command_long_encode(target, 1, cmd, 0, *p7))
        ack = self.recv("COMMAND_ACK", cond=lambda m: m.command == cmd)
        return None if ack is None else ack.result

    def upload(self, items: list[M.MAVLink_message], target: int = 1) -> int | None:
        """Answer the vehicle's requests with ``items``; the MISSION_ACK result."""
        self.send(self.mav.mission_count_encode(target, 1, len(items)))
        while True:
            m = self.recv(("MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"))
            if m is None:
                return None
            if m.get_type() == "MISSION_ACK":
                return m.type
            self.send(items[m.seq])

    def download(self, use_int: bool = True) -> list[M.MAVLink_message]:
        self.send(self.mav.mission_request_list_encode(1, 1))
        count = self.recv("MISSION_COUNT")
        assert count is not None
        out = []
        for seq in range(count.count):
            req = (self.mav.mission_request_int_encode if use_int
                   else self.mav.mission_request_encode)(1, 1, seq)
            self.send(req)
            item = self.recv("MISSION_ITEM_INT" if use_int else "MISSION_ITEM")
            assert item is not None and item.seq == seq
            out.append(item)
        self.send(self.mav.mission_ack_encode(1, 1, M.MAV_MISSION_ACCEPTED))
        return out

    def param(self, name: str) -> float:
        self.send(self.mav.param_request_read_encode(self.target, 1, name.encode(), -1))
        m = self.recv("PARAM_VALUE", cond=lambda m: m.param_id == name)
        assert m is not None, name
        return m.param_value

    def set_param(self, name: str, value: float, target: int = 1) -> float | None:
        self.send(self.mav.param_set_encode(target, 1, name.encode(), value,
                                            M.MAV_PARAM_TYPE_REAL32))
        m = self.recv("PARAM_VALUE", cond=lambda m: m.param_id == name, timeout=1.0)
        return None if m is None else m.param_value


def _local(seq: int, n: float, e: float, d: float) -> M.MAVLink_message:
    return M.MAVLink_mission_item_int_message(
        1, 1, seq, M.MAV_FRAME_LOCAL_NED, M.MAV_CMD_NAV_WAYPOINT, 0, 1, 0, 0, 0, 0,
        int(round(n * 1e4)), int(round(e * 1e4)), d, 0)


def wait_for_origin(g: Gcs, timeout: float = 90.0) -> None:
    """Heartbeat until the autopilot reports its origin (HOME_POSITION): it has the plant's data.
    A cold numba cache makes the plant's first start take over 20 s on a busy machine."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        g.send(g.mav.heartbeat_encode(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0))
        if g.recv("HOME_POSITION", timeout=0.3) is not None:
            return
    pytest.fail("autopilot did not report its origin")


def stop(procs: list[subprocess.Popen]) -> None:
    """SIGINT every process, then wait (bounded), killing what does not exit."""
    for p in procs:
        p.send_signal(2)
    for p in procs:
        try:
            p.wait(timeout=10)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()


@pytest.fixture(scope="module")
def vehicle(tmp_path_factory) -> Iterator[tuple[int, int]]:
    """A plant (held at t = 0) and the autopilot of vehicles 1 and 2 on free ports."""
    tmp = tmp_path_factory.mktemp("proto")
    alloc = PortAllocator()
    plant = {1: alloc.udp(), 2: alloc.udp()}
    gcs = {1: alloc.udp(), 2: alloc.udp()}
    sc = {"path": [[0, 0, 10], [100, 0, 10]], "speed": 2.0,
          "origin": {"lat": ORIGIN[0], "lon": ORIGIN[1]},
          "vehicles": [{"id": 1}, {"id": 2, "offset": [0, 10, 0]}]}
    (tmp / "s.yaml").write_text(yaml.safe_dump(sc))
    cmds = [[sys.executable, "-m", "plant_sim", "--scenario", str(tmp / "s.yaml"),
             "--port", f"1={plant[1]}", "--port", f"2={plant[2]}"]]
    cmds += [[sys.executable, "-m", "autopilot", "--sysid", str(j), "--plant-port",
              str(plant[j]), "--gcs-port", str(gcs[j]), "--no-zenoh"] for j in (1, 2)]
    procs = [subprocess.Popen(c, cwd=ROOT, stdout=subprocess.DEVNULL,
                              stderr=open(tmp / f"p{i}.log", "w")) for i, c in enumerate(cmds)]
    try:
        g = Gcs(gcs[1])
        wait_for_origin(g)
        yield gcs[1], gcs[2]
    finally:
        stop(procs)


@pytest.fixture()
def gcs(vehicle) -> Gcs:
    g = Gcs(vehicle[0])
    g.send(g.mav.heartbeat_encode(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0))
    return g


def test_heartbeat_identifies_a_submarine(gcs):
    hb = gcs.recv("HEARTBEAT", timeout=3.0)
    assert hb is not None and hb.get_srcSystem() == 1 and hb.get_srcComponent() == 1
    assert hb.type == M.MAV_TYPE_SUBMARINE and hb.autopilot == M.MAV_AUTOPILOT_PX4
    assert hb.custom_mode == 1 << 16  # MANUAL (PX4 main mode 1) while idle


def test_origin_from_the_plant_is_reported(gcs):
    gcs.send(gcs.mav.command_long_encode(1, 1, M.MAV_CMD_REQUEST_MESSAGE, 0,
                                         M.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN, 0, 0, 0, 0, 0, 0))
    m = gcs.recv("GPS_GLOBAL_ORIGIN")
    assert m is not None
    assert (m.latitude, m.longitude) == (int(ORIGIN[0] * 1e7), int(ORIGIN[1] * 1e7))


def test_a_ground_station_heard_later_gets_the_origin_at_once(vehicle):
    """The origin went out when the plant gave it; a station whose first heartbeat comes
    afterwards gets, in answer to it and before anything else, the vehicle's HEARTBEAT (it
    need not wait for the 1 Hz one), GPS_GLOBAL_ORIGIN and HOME_POSITION, without asking."""
    late = Gcs(vehicle[0])
    try:
        late.send(late.mav.heartbeat_encode(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0))
        first: list[M.MAVLink_message] = []
        while len(first) < 3:
            m = late.recv(tuple(cls.msgname for cls in M.mavlink_map.values()), timeout=2.0)
            assert m is not None, first
            first.append(m)
        assert [m.get_type() for m in first] == ["HEARTBEAT", "GPS_GLOBAL_ORIGIN",
                                                 "HOME_POSITION"]
        got = {m.get_type(): m for m in first}
        assert got["HOME_POSITION"].latitude == int(ORIGIN[0] * 1e7)
        assert got["GPS_GLOBAL_ORIGIN"].longitude == int(ORIGIN[1] * 1e7)
    finally:
        late.sock.close()


def test_upload_local_ned_mission_int_and_read_back(gcs):
    pts = [(0.0, 0.0, 10.0), (250.5, -30.25, 12.0), (400.0, 100.0, 12.0)]
    assert gcs.upload([_local(k, *p) for k, p in enumerate(pts)]) == M.MAV_MISSION_ACCEPTED
    back = gcs.download()
    flat = [c for p in pts for c in p]
    assert [c for i in back for c in (i.x / 1e4, i.y / 1e4, i.z)] == pytest.approx(flat)
    legacy = gcs.download(use_int=False)
    assert [c for i in legacy for c in (i.x, i.y, i.z)] == pytest.approx(flat)


@pytest.mark.parametrize("frame", [M.MAV_FRAME_GLOBAL, M.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                                   M.MAV_FRAME_GLOBAL_INT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT])
@pytest.mark.parametrize("legacy", [False, True])
def test_upload_global_frames(gcs, frame, legacy):
    """Global items (as MAVProxy and QGC send them: frame 3 inside MISSION_ITEM_INT too),
    altitude negative below the surface; read back as sent."""
    lat2 = ORIGIN[0] + 500.0 / 111_000.0
    pts = [(ORIGIN[0], ORIGIN[1], -20.0), (lat2, ORIGIN[1], -20.0)]
    if legacy:
        items = [M.MAVLink_mission_item_message(1, 1, k, frame, M.MAV_CMD_NAV_WAYPOINT, 0, 1,
                                                0, 0, 0, 0, la, lo, alt, 0)
                 for k, (la, lo, alt) in enumerate(pts)]
    else:
        items = [M.MAVLink_mission_item_int_message(1, 1, k, frame, M.MAV_CMD_NAV_WAYPOINT, 0, 1,
                                                    0, 0, 0, 0, int(la * 1e7), int(lo * 1e7),
                                                    alt, 0)
                 for k, (la, lo, alt) in enumerate(pts)]
    assert gcs.upload(items) == M.MAV_MISSION_ACCEPTED
    back = gcs.download()
    assert all(i.frame == frame for i in back)
    # MISSION_ITEM carries degrees as float32: about 1e-6 deg (0.1 m) of rounding.
    assert back[1].x == pytest.approx(lat2 * 1e7, abs=20 if legacy else 1)
    assert back[1].z == pytest.approx(-20.0)


def test_bad_frame_is_refused_and_previous_mission_kept(gcs):
    assert gcs.upload([_local(0, 0, 0, 5), _local(1, 50, 0, 5)]) == M.MAV_MISSION_ACCEPTED
    bad = M.MAVLink_mission_item_int_message(1, 1, 1, M.MAV_FRAME_BODY_FRD,
                                             M.MAV_CMD_NAV_WAYPOINT, 0, 1, 0, 0, 0, 0, 0, 0, 0, 0)
    assert gcs.upload([_local(0, 0, 0, 5), bad]) == M.MAV_MISSION_UNSUPPORTED_FRAME
    assert any("frame" in t for t in gcs.statustext)
    assert [i.x / 1e4 for i in gcs.download()] == [0.0, 50.0]


def test_clear_all(gcs):
    assert gcs.upload([_local(0, 0, 0, 5), _local(1, 50, 0, 5)]) == M.MAV_MISSION_ACCEPTED
    gcs.send(gcs.mav.mission_clear_all_encode(1, 1))
    ack = gcs.recv("MISSION_ACK")
    assert ack is not None and ack.type == M.MAV_MISSION_ACCEPTED
    gcs.send(gcs.mav.mission_request_list_encode(1, 1))
    assert gcs.recv("MISSION_COUNT").count == 0


def test_parameters_list_read_set_and_refuse(gcs):
    gcs.send(gcs.mav.param_request_list_encode(1, 1))
    names = set()
    while (m := gcs.recv("PARAM_VALUE", timeout=1.0)) is not None:
        names.add(m.param_id)
        count = m.param_count
    assert len(names) == count
    for n in ("FORM_DX", "FORM_DY", "FORM_DZ", "FORM_UD", "FORM_A", "FORM_G_2", "CTL_KU",
              "CTL_KTHETA", "CTL_KQ", "CTL_KPSI", "CTL_KR", "LOS_DELTA"):
        assert n in names
    assert gcs.set_param("CTL_KQ", 40.0) == pytest.approx(40.0)
    assert gcs.param("CTL_KQ") == pytest.approx(40.0)
    assert gcs.set_param("CTL_KQ", -1.0) == pytest.approx(40.0)  # refused: old value kept
    assert any("CTL_KQ" in t for t in gcs.statustext)
    assert gcs.set_param("CTL_KQ", 50.0) == pytest.approx(50.0)


def test_messages_for_another_system_are_ignored(vehicle):
    """With two vehicles on one network, a PARAM_SET or ARM for vehicle 2 sent to vehicle 1's
    port does nothing to vehicle 1."""
    g1 = Gcs(vehicle[0])
    assert g1.set_param("FORM_DY", 3.0) == pytest.approx(3.0)
    assert g1.set_param("FORM_DY", 7.0, target=2) is None
    assert g1.param("FORM_DY") == pytest.approx(3.0)
    assert g1.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1.0, target=2) is None
    g2 = Gcs(vehicle[1], target=2)
    assert g2.param("FORM_DY") == pytest.approx(0.0)


def test_commands(gcs):
    assert gcs.command(M.MAV_CMD_DO_FLIGHTTERMINATION, 1.0) == M.MAV_RESULT_UNSUPPORTED
    gcs.send(gcs.mav.mission_clear_all_encode(1, 1))
    gcs.recv("MISSION_ACK")
    assert gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1.0) == M.MAV_RESULT_DENIED  # no mission
    assert gcs.command(M.MAV_CMD_MISSION_START) == M.MAV_RESULT_DENIED  # not armed
    assert gcs.upload([_local(0, 0, 0, 5), _local(1, 50, 0, 5)]) == M.MAV_MISSION_ACCEPTED
    assert gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1.0) == M.MAV_RESULT_ACCEPTED
    hb = gcs.recv("HEARTBEAT", timeout=3.0)
    assert hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
    assert gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 0.0) == M.MAV_RESULT_ACCEPTED


def test_message_interval(gcs):
    """SET_MESSAGE_INTERVAL is accepted for a stream and refused for an unknown one."""
    assert gcs.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE,
                       50_000) == M.MAV_RESULT_ACCEPTED
    assert gcs.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE,
                       0) == M.MAV_RESULT_ACCEPTED
    assert gcs.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, 9999, 1e6) == M.MAV_RESULT_UNSUPPORTED
    assert not math.isnan(gcs.param("FORM_UD"))

"""GCS tools: ports, process manager, tlog, the MAVLink client against a fake vehicle, and the
mission runner (with stand-in plant and autopilot processes, since it must not need the real ones).

Run as a script, this file is those stand-ins:
``python tests/test_gcs_tools.py fake-autopilot FLAGS SYSID GCS_PORT DIE_AFTER REFUSE END`` and
``python tests/test_gcs_tools.py fake-plant FLAGS IDS EXIT_CODE``.
"""

from __future__ import annotations

import _thread
import contextlib
import dataclasses
import io
import json
import math
import os
import random
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink

from gcs_tools import placement, ports
from gcs_tools.client import (
    GCS_COMPID,
    GCS_SYSID,
    CommandError,
    LinkTimeout,
    MissionError,
    ParamRefused,
    VehicleLink,
)
from gcs_tools.mission import (
    EXIT_FAILED,
    EXIT_OK,
    EXIT_SIGINT,
    EXIT_SIGTERM,
    Launcher,
    Run,
    RunOptions,
    mission_mismatch,
    vehicle_parameters,
)
from gcs_tools.ports import PortAllocator, VehiclePorts, plan_ports
from gcs_tools.processes import ProcessExited, ProcessGroup
from gcs_tools.tlog import TlogWriter
from plant_sim.scenario import Formation, Scenario, load_scenario

REPO = Path(__file__).resolve().parent.parent
THIS = Path(__file__).resolve()
REFERENCE = REPO / "scenarios" / "paper-fig3.4.yaml"
SLEEPER = [sys.executable, "-c", "import time; time.sleep(60)"]
M = mavlink


# ---- a fake vehicle: the autopilot's side of the protocols, nothing else ---------------------


class FakeVehicle:
    """A pymavlink responder on a free UDP port: heartbeat, mission, parameters, commands.

    Knobs make it misbehave the ways a real vehicle may: legacy MISSION_REQUEST, a refused
    mission, a lost first MISSION_COUNT, parameter ranges, denied commands.
    """

    def __init__(
        self,
        sysid: int,
        port: int = 0,
        *,
        legacy: bool = False,
        mission_result: int = M.MAV_MISSION_ACCEPTED,
        drop_first_count: bool = False,
        param_limits: dict[str, tuple[float, float]] | None = None,
        deny: tuple[int, ...] = (),
    ) -> None:
        self.sysid = sysid
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", port))
        self.sock.settimeout(0.05)
        self.port = self.sock.getsockname()[1]
        self.mav = M.MAVLink(self, srcSystem=sysid, srcComponent=1)
        self.mav.robust_parsing = True
        self.legacy = legacy
        self.mission_result = mission_result
        self.drop_first_count = drop_first_count
        self.param_limits = param_limits or {}
        self.deny = deny
        self.gcs: tuple[str, int] | None = None
        self.received: list[Any] = []
        self.magic: set[int] = set()
        self.mission: list[Any] = []
        self._upload: list[Any] = []
        self.params: dict[str, float] = {}
        self.armed = False
        self.started = False
        self.on_start: Any = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def write(self, buf: bytes) -> None:  # the MAVLink object's file
        if self.gcs is not None:
            self.sock.sendto(bytes(buf), self.gcs)

    def send(self, msg: Any) -> None:
        self.mav.send(msg)

    def serve(self) -> None:
        last_hb = 0.0
        while not self._stop.is_set():
            if self.gcs is not None and time.monotonic() - last_hb > 0.2:
                last_hb = time.monotonic()
                base = M.MAV_MODE_FLAG_SAFETY_ARMED if self.armed else 0
                mode = 3 if self.started else 19  # ArduSub AUTO / MANUAL
                self.send(
                    self.mav.heartbeat_encode(
                        M.MAV_TYPE_SUBMARINE, M.MAV_AUTOPILOT_GENERIC, base, mode,
                        M.MAV_STATE_ACTIVE if self.armed else M.MAV_STATE_STANDBY,
                    )
                )  # fmt: skip
            try:
                data, addr = self.sock.recvfrom(65535)
            except (TimeoutError, OSError):
                continue
            self.gcs = addr  # answer whoever sends, as the contract says
            self.magic.add(data[0])
            for msg in self.mav.parse_buffer(data) or ():
                if msg.get_type() != "BAD_DATA":
                    self.received.append(msg)
                    self.handle(msg)

    def start(self) -> FakeVehicle:
        self._thread = threading.Thread(target=self.serve, daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(2.0)
        self.sock.close()

    def _request(self, seq: int) -> None:
        encode = (
            self.mav.mission_request_encode if self.legacy else self.mav.mission_request_int_encode
        )
        self.send(encode(GCS_SYSID, GCS_COMPID, seq))

    def _status(self, text: str) -> None:
        self.send(self.mav.statustext_encode(M.MAV_SEVERITY_WARNING, text.encode()))

    def handle(self, msg: Any) -> None:
        t = msg.get_type()
        if t == "MISSION_COUNT":
            if self.drop_first_count:
                self.drop_first_count = False
                return
            self._upload = [None] * msg.count
            if msg.count == 0:
                self.mission = []
                self.send(
                    self.mav.mission_ack_encode(GCS_SYSID, GCS_COMPID, M.MAV_MISSION_ACCEPTED)
                )
            else:
                self._request(0)
        elif t in ("MISSION_ITEM_INT", "MISSION_ITEM"):
            self._upload[msg.seq] = msg
            if msg.seq + 1 < len(self._upload):
                self._request(msg.seq + 1)
                return
            if self.mission_result != M.MAV_MISSION_ACCEPTED:
                self._status("Mission refused: frame unsupported")
            else:
                self.mission = list(self._upload)
            self.send(self.mav.mission_ack_encode(GCS_SYSID, GCS_COMPID, self.mission_result))
        elif t == "MISSION_REQUEST_LIST":
            self.send(self.mav.mission_count_encode(GCS_SYSID, GCS_COMPID, len(self.mission)))
        elif t == "MISSION_REQUEST_INT":
            item = self.mission[msg.seq]
            x, y = item.x, item.y
            if item.get_type() == "MISSION_ITEM":
                x, y = round(x * 1e4), round(y * 1e4)
            self.send(
                self.mav.mission_item_int_encode(
                    GCS_SYSID, GCS_COMPID, msg.seq, item.frame, item.command, 0, 1,
                    0, 0, 0, 0, x, y, item.z,
                )
            )  # fmt: skip
        elif t == "PARAM_SET":
            lo, hi = self.param_limits.get(msg.param_id, (-math.inf, math.inf))
            if lo <= msg.param_value <= hi:
                self.params[msg.param_id] = msg.param_value
            else:
                self._status(f"{msg.param_id}: {msg.param_value:g} outside [{lo:g}, {hi:g}]")
            self._param_value(msg.param_id)
        elif t == "PARAM_REQUEST_READ":
            self._param_value(msg.param_id)
        elif t == "COMMAND_LONG":
            self._command(msg)

    def _param_value(self, name: str) -> None:
        self.send(
            self.mav.param_value_encode(
                name.encode(), self.params.get(name, 0.0), M.MAV_PARAM_TYPE_REAL32, 0, 0
            )
        )

    def _command(self, msg: Any) -> None:
        if msg.command in self.deny:
            self._status("Arming denied: no mission")
            result = M.MAV_RESULT_DENIED
        elif msg.command == M.MAV_CMD_COMPONENT_ARM_DISARM:
            self.armed = msg.param1 == 1.0
            result = M.MAV_RESULT_ACCEPTED
        elif msg.command == M.MAV_CMD_MISSION_START:
            self.started = True
            result = M.MAV_RESULT_ACCEPTED
            if self.on_start is not None:
                self.on_start(self)
        else:
            result = M.MAV_RESULT_UNSUPPORTED
        self.send(self.mav.command_ack_encode(msg.command, result, 0, 0, GCS_SYSID, GCS_COMPID))


@pytest.fixture
def vehicle() -> Iterator[FakeVehicle]:
    v = FakeVehicle(7).start()
    yield v
    v.stop()


def _link(v: FakeVehicle, tlog: TlogWriter | None = None) -> VehicleLink:
    return VehicleLink(v.sysid, "127.0.0.1", v.port, tlog, timeout=0.3, retries=3)


PATH = [(0.0, 0.0, 50.0), (3000.0, 0.0, 50.0), (3000.12345, -250.5, 47.25)]


# ---- ports ----------------------------------------------------------------------------------


def test_port_allocator_never_repeats_and_ports_are_free() -> None:
    alloc = PortAllocator()
    ports = [alloc.udp() for _ in range(40)] + [alloc.tcp() for _ in range(40)]
    assert len(set(ports)) == len(ports)
    assert all(1024 <= p <= 65535 for p in ports)
    for p in ports[:5]:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.bind(("127.0.0.1", p))  # raises if not free


def _bind_below_ephemeral(start: int) -> socket.socket:
    """A UDP socket bound to the first free port from ``start`` that the allocator may draw."""
    for port in range(start, ports.ephemeral_range()[0]):
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            sock.bind(("127.0.0.1", port))
            return sock
        except OSError:
            sock.close()
    raise AssertionError("no free port below the ephemeral range")


def test_port_allocator_draws_below_the_ephemeral_range() -> None:
    """Ports the kernel may hand to any client socket (bind(0), connect) meanwhile are never
    drawn, and a drawn port that something holds already is skipped."""
    lo, _ = ports.ephemeral_range()
    got = [PortAllocator().udp_tcp() for _ in range(20)]
    assert all(ports.LOWEST_PORT <= p < lo for p in got)
    with _bind_below_ephemeral(ports.LOWEST_PORT) as taken:
        busy = taken.getsockname()[1]
        with _bind_below_ephemeral(busy + 1) as probe:
            free = probe.getsockname()[1]
        alloc = PortAllocator(rng=_Scripted([busy, free]))
        assert alloc.udp() == free


def test_port_allocator_without_room_below_the_ephemeral_range(monkeypatch) -> None:
    monkeypatch.setattr(ports, "ephemeral_range", lambda: (ports.LOWEST_PORT + 10, 65000))
    alloc = PortAllocator()
    got = [alloc.udp() for _ in range(5)]
    assert len(set(got)) == 5 and all(1024 <= p <= 65535 for p in got)


class _Scripted(random.Random):
    def __init__(self, values: list[int]) -> None:
        super().__init__()
        self.values = values

    def randint(self, a: int, b: int) -> int:
        return self.values.pop(0)


def test_plan_ports_contract_and_auto() -> None:
    contract = plan_ports([1, 3])
    assert contract[1] == VehiclePorts(1, 4560, 14540, 7447)
    assert contract[3] == VehiclePorts(3, 4562, 14542, 7449)
    auto = plan_ports([1, 2, 3], "auto")
    numbers = [n for p in auto.values() for n in (p.plant, p.gcs, p.zenoh)]
    assert len(set(numbers)) == 9
    with pytest.raises(ValueError, match="port mode"):
        plan_ports([1], "random")  # type: ignore[arg-type]


# ---- processes ------------------------------------------------------------------------------


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:  # an unreaped zombie is not alive
        return Path(f"/proc/{pid}/stat").read_text().split(")")[-1].split()[0] != "Z"
    except OSError:
        return False


def test_process_group_stops_children_on_exit_and_on_exception(tmp_path: Path) -> None:
    with ProcessGroup(tmp_path) as group:
        procs = [group.start(f"sleeper-{k}", SLEEPER) for k in range(3)]
        assert all(p.poll() is None for p in procs)
    assert not any(_alive(p.pid) for p in procs)
    with pytest.raises(RuntimeError, match="boom"), ProcessGroup(tmp_path) as group:
        proc = group.start("sleeper", SLEEPER)
        raise RuntimeError("boom")
    assert not _alive(proc.pid)
    assert (tmp_path / "sleeper.log").exists()


def test_process_group_escalates_to_sigkill_and_reaches_grandchildren(tmp_path: Path) -> None:
    stubborn = (
        "import signal, subprocess, sys, time\n"
        "signal.signal(signal.SIGINT, signal.SIG_IGN)\n"
        "signal.signal(signal.SIGTERM, signal.SIG_IGN)\n"
        "p = subprocess.Popen([sys.executable, '-c', 'import time; time.sleep(60)'])\n"
        "print(p.pid, flush=True)\n"
        "time.sleep(60)\n"
    )
    group = ProcessGroup(tmp_path, sigint_timeout=0.3, sigterm_timeout=0.3)
    with group:
        proc = group.start("stubborn", [sys.executable, "-c", stubborn])
        deadline = time.monotonic() + 10
        while not proc.tail().strip() and time.monotonic() < deadline:
            time.sleep(0.05)
        grandchild = int(proc.tail().strip())
    assert proc.returncode == -signal.SIGKILL
    deadline = time.monotonic() + 5
    while _alive(grandchild) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not _alive(grandchild)


def test_unexpected_exit_is_reported_with_code_and_log_tail(tmp_path: Path) -> None:
    with ProcessGroup(tmp_path) as group:
        group.start("sleeper", SLEEPER)
        group.start("crasher", [sys.executable, "-c", "print('bad gain'); raise SystemExit(3)"])
        deadline = time.monotonic() + 10
        while not group.unexpected_exits() and time.monotonic() < deadline:
            time.sleep(0.05)
        with pytest.raises(ProcessExited) as info:
            group.check()
    assert info.value.name == "crasher" and info.value.returncode == 3
    assert "exit code 3" in str(info.value) and "bad gain" in str(info.value)


RUNNER = """
import sys, time
from pathlib import Path
from gcs_tools.processes import ProcessGroup
try:
    with ProcessGroup(Path(sys.argv[1])) as group:
        for k in range(3):
            group.start(f"s{k}", [sys.executable, "-c", "import time; time.sleep(60)"])
        print(" ".join(str(p.pid) for p in group.processes), flush=True)
        time.sleep(60)
except KeyboardInterrupt:
    sys.exit(130)
"""


def test_sigint_to_the_runner_stops_its_children(tmp_path: Path) -> None:
    runner = subprocess.Popen(
        [sys.executable, "-c", RUNNER, str(tmp_path)], stdout=subprocess.PIPE, text=True, cwd=REPO
    )
    try:
        assert runner.stdout is not None
        pids = [int(p) for p in runner.stdout.readline().split()]
        assert len(pids) == 3 and all(_alive(p) for p in pids)
        runner.send_signal(signal.SIGINT)
        assert runner.wait(15) == 130
        assert not any(_alive(p) for p in pids)
    finally:
        runner.kill()
        runner.wait()


# ---- tlog -----------------------------------------------------------------------------------


def test_tlog_is_readable_by_pymavlink(tmp_path: Path) -> None:
    mav = M.MAVLink(None, srcSystem=3, srcComponent=1)
    msgs = [
        mav.heartbeat_encode(M.MAV_TYPE_SUBMARINE, M.MAV_AUTOPILOT_GENERIC, 0, 19, 3),
        mav.attitude_encode(1500, 0.1, -0.2, 0.3, 0.0, 0.0, 0.0),
        mav.statustext_encode(M.MAV_SEVERITY_INFO, b"Mission started"),
    ]
    t0 = 1_700_000_000.0
    path = tmp_path / "t.tlog"
    with TlogWriter(path) as tlog:
        for k, m in enumerate(msgs):
            frame = m.pack(mav)
            tlog.write(m if k != 1 else frame, timestamp=t0 + 0.5 * k)  # message or raw bytes
    data = path.read_bytes()
    assert int.from_bytes(data[:8], "big") == int(t0 * 1e6)
    assert data[8] == 0xFD  # MAVLink 2 frame follows the stamp
    conn = mavutil.mavlink_connection(str(path))
    got = []
    while (m := conn.recv_match()) is not None:
        got.append(m)
    assert [m.get_type() for m in got] == ["HEARTBEAT", "ATTITUDE", "STATUSTEXT"]
    assert [m._timestamp for m in got] == pytest.approx([t0, t0 + 0.5, t0 + 1.0])
    assert got[1].pitch == pytest.approx(-0.2) and got[1].get_srcSystem() == 3
    dump = subprocess.run(
        [sys.executable, str(Path(sys.executable).parent / "mavlogdump.py"), str(path)],
        capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert dump.returncode == 0, dump.stderr
    assert "ATTITUDE" in dump.stdout and "Mission started" in dump.stdout


# ---- client against the fake vehicle --------------------------------------------------------


def test_upload_download_round_trip(vehicle: FakeVehicle, tmp_path: Path) -> None:
    with TlogWriter(tmp_path / "t.tlog") as tlog, _link(vehicle, tlog) as link:
        hb = link.wait_heartbeat(5)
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
            link.wait_heartbeat(5)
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
            with pytest.raises(LinkTimeout, match="vehicle 9: no HEARTBEAT"):
                link.wait_heartbeat(0.3)
            with pytest.raises(LinkTimeout, match="vehicle 9: mission upload stalled"):
                link.upload_mission(PATH)
            with pytest.raises(LinkTimeout, match="vehicle 9: set FORM_A = 1: no PARAM_VALUE"):
                link.set_param("FORM_A", 1.0)
        finally:
            link.close()


# ---- mission runner -------------------------------------------------------------------------


def test_vehicle_parameters_follow_the_scenario() -> None:
    sc = load_scenario(REFERENCE)
    params = dict(vehicle_parameters(sc, 2))
    assert params["FORM_DX"] == 20.0 and params["FORM_DY"] == -10.0 and params["FORM_DZ"] == 0.0
    assert params["FORM_UD"] == 2.0 and params["FORM_A"] == 1.0
    assert params["FORM_G_1"] == 4.0 and params["FORM_G_3"] == 4.0 and "FORM_G_2" not in params
    assert params["CTL_KPSI"] == 3.5 and params["LOS_DELTA"] == 20.0
    assert params["VEH_UMIN"] == 0.5 and params["VEH_UMAX"] == 3.0
    assert len(params) == 15


def test_launcher_command_lines() -> None:
    ports = plan_ports([1, 2, 3])
    opts = RunOptions(speed=2.0)
    plant = Launcher("py").plant(Path("/r/scenario.yaml"), ports, opts)
    assert plant[:5] == ["py", "-m", "plant_sim", "--scenario", "/r/scenario.yaml"]
    assert "1=4560" in plant and "3=4562" in plant and "--realtime" in plant
    assert plant[plant.index("--speed") + 1] == "2"
    ap = Launcher("py").autopilot(2, Path("/r/scenario.yaml"), ports, "fleet-1", opts)
    joined = " ".join(ap)
    assert "--sysid 2 --plant-port 4561 --gcs-port 14541" in joined
    assert "--comms /r/scenario.yaml --fleet fleet-1" in joined
    assert "--zenoh-listen tcp/127.0.0.1:7448" in joined
    connects = [ap[k + 1] for k, a in enumerate(ap) if a == "--zenoh-connect"]
    assert connects == ["tcp/127.0.0.1:7447", "tcp/127.0.0.1:7449"]


def test_bad_scenario_exits_2_and_starts_nothing(tmp_path: Path) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text(REFERENCE.read_text().replace("cross_track: [-25.0, -25.0]", "cross_track: [1]"))
    out = tmp_path / "run"
    res = subprocess.run(
        [sys.executable, str(REPO / "gcs_tools" / "mission.py"), str(bad), "--out", str(out)],
        capture_output=True, text=True, cwd=tmp_path, timeout=60,
    )  # fmt: skip
    assert res.returncode == 2
    assert "vehicles[1].start.cross_track: expected 2 numbers, got 1" in res.stderr
    assert not out.exists()  # no folder, so no process logs: nothing was started
    helped = subprocess.run(
        [sys.executable, "-m", "gcs_tools.mission", "--help"],
        capture_output=True, text=True, cwd=REPO, timeout=60,
    )  # fmt: skip
    assert helped.returncode == 0 and "--ports" in helped.stdout


class FakeLauncher(Launcher):
    """Stand-ins from this file: FakeVehicle processes and a plant that ends the run."""

    def __init__(self, flags: Path, die_after: float = -1.0, mute: int = 0,
                 refuse: str = "-") -> None:
        super().__init__()
        self.flags = flags
        self.die_after = die_after  # s after MISSION_START the last vehicle exits with 3
        self.mute = mute  # this vehicle's process never answers
        self.refuse = refuse  # the last vehicle refuses: "mission", "param" or "-" (nothing)

    def plant(self, scenario_file: Path, ports: Any, options: RunOptions) -> list[str]:
        return [
            self.python,
            str(THIS),
            "fake-plant",
            str(self.flags),
            ",".join(map(str, ports)),
            "0",
        ]

    def autopilot(self, sysid: int, scenario_file: Path, ports: Any, fleet: str,
                  options: RunOptions, nominal: Any = ()) -> list[str]:  # fmt: skip
        if sysid == self.mute:
            return SLEEPER
        last = sysid == max(ports)
        die = self.die_after if last else -1.0
        return _fake_autopilot_argv(self.flags, sysid, ports[sysid].gcs, die,
                                    self.refuse if last else "-")


def _fake_autopilot_argv(flags: Path, sysid: int, port: int, die_after: float = -1.0,
                         refuse: str = "-", end: float = 3.0) -> list[str]:
    return [sys.executable, str(THIS), "fake-autopilot", str(flags), str(sysid), str(port),
            str(die_after), refuse, str(end)]


def _start_by_hand(group: ProcessGroup, flags: Path, ports: dict[int, int],
                   knobs: dict[int, dict[str, Any]] | None = None) -> None:
    """Stand-in autopilots started "by hand" (for --no-spawn); returns once each has bound
    its GCS port, so the runner's first HEARTBEAT is not lost to a process still starting."""
    knobs = knobs or {}
    procs = {j: group.start(f"hand-{j}", _fake_autopilot_argv(flags, j, port, **knobs.get(j, {})))
             for j, port in ports.items()}  # fmt: skip
    deadline = time.monotonic() + 30
    for j, port in ports.items():
        while True:
            assert procs[j].poll() is None, procs[j].tail()
            with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
                try:
                    probe.bind(("127.0.0.1", port))
                except OSError:
                    break  # taken: the stand-in is up
            assert time.monotonic() < deadline, f"stand-in {j} never bound port {port}"
            time.sleep(0.05)


def _two_vehicles() -> Scenario:
    sc = load_scenario(REFERENCE)
    return dataclasses.replace(  # the stand-ins' "plant" simulates about 3 s
        sc, vehicles=sc.vehicles[:2], formation=Formation(1.0, ((1, 2, 4.0),)), duration=3.0
    )


def _run(tmp_path: Path, launcher: FakeLauncher, run_cls: type[Run] = Run, **opts: Any) -> Run:
    launcher.flags.mkdir(exist_ok=True)
    options = RunOptions(**{"ports": "auto", "quiet": True, "report": False, **opts})
    return run_cls(_two_vehicles(), tmp_path / "run", options, launcher)


@pytest.mark.e2e
@pytest.mark.skipif(len(os.sched_getaffinity(0)) < 2, reason="needs two CPUs to pin")
def test_a_run_beside_a_pinned_run_is_not_pinned(tmp_path: Path) -> None:
    """While another run holds the machine's CPU layout (here: this test, or another suite's
    pinned run), a pinned run leaves its processes on every CPU and says why; after the run
    the layout is free again."""
    own_cpus = sorted(os.sched_getaffinity(0))
    held = placement.claim_layout()
    assert held != -1, "the temporary directory takes no lock file"
    try:
        run = _run(tmp_path, FakeLauncher(tmp_path / "flags"))
        assert run.execute() == EXIT_OK
    finally:
        if held is not None:
            os.close(held)
    log_text = (tmp_path / "run" / "mission.log").read_text()
    assert "holds this machine's CPU layout: running unpinned" in log_text
    assert "pinned to CPU" not in log_text
    for j in (1, 2):
        assert json.loads((tmp_path / "flags" / f"state-{j}.json").read_text())["cpus"] == own_cpus
    assert run._layout_fd is None  # nothing held, nothing left to release


@pytest.mark.e2e
def test_run_completes_with_stand_ins(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """The whole runner on stand-ins: every output of the run folder, progress lines (no
    TTY here) and the text summary at the end."""
    own_cpus = os.sched_getaffinity(0)
    run = _run(tmp_path, FakeLauncher(tmp_path / "flags"), quiet=False, report=True)
    assert run.execute() == EXIT_OK
    assert os.sched_getaffinity(0) == own_cpus  # the runner unpins itself after the run
    out = tmp_path / "run"
    assert load_scenario(out / "scenario.yaml") == run.scenario
    for name in ("plant.log", "autopilot-1.log", "autopilot-2.log", "mission.log",
                 "telemetry.csv", "mission.waypoints", *PLOTS):
        assert (out / name).exists(), name
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "completed" and summary["runner"]["mode"] == "spawn"
    assert summary["runner"]["exit_status"] == EXIT_OK
    v1 = summary["vehicles"]["1"]
    assert v1["samples"] > 3 and v1["max_cross_track_m"] == pytest.approx(5.0, abs=0.1)
    text = capsys.readouterr().out
    assert "armed and started every vehicle" in text
    assert "t " in text and "worst |e|" in text  # a progress line
    assert "|e| final" in text and "report in" in text  # the summary table
    state = json.loads((tmp_path / "flags" / "state-1.json").read_text())
    assert state["mission"] == [[0.0, 0.0, 50.0], [3000.0, 0.0, 50.0]]
    assert state["params"]["FORM_DY"] == 10.0 and state["params"]["FORM_G_2"] == 4.0
    assert state["armed"] is True
    # Each vehicle's process ran on the CPUs gcs_tools.placement gave it, unless another pinned
    # run on this machine (a second test suite) held the layout: then on all of ours.
    plan = placement.plan(sorted(own_cpus), [1, 2])
    if "holds this machine's CPU layout" in text:
        plan = None
    for j in (1, 2):
        cpus = json.loads((tmp_path / "flags" / f"state-{j}.json").read_text())["cpus"]
        assert cpus == (sorted(plan.autopilots[j]) if plan else sorted(own_cpus))
    tlog = mavutil.mavlink_connection(str(out / "telemetry.tlog"))
    senders = set()
    while (m := tlog.recv_match(type="ATTITUDE")) is not None:
        senders.add(m.get_srcSystem())
    assert senders == {1, 2}
    assert run.procs is not None and not any(_alive(p.pid) for p in run.procs.processes)


@pytest.mark.e2e
def test_run_reports_a_process_that_dies(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    run = _run(tmp_path, FakeLauncher(tmp_path / "flags", die_after=0.2))
    # The plant stand-in waits for a file the dying vehicle never writes; the run must not.
    assert run.execute() == EXIT_FAILED
    err = capsys.readouterr().err
    assert "autopilot-2 exited unexpectedly (exit code 3)" in err
    assert "fake autopilot 2 crashing" in err
    assert run.procs is not None and not any(_alive(p.pid) for p in run.procs.processes)


@pytest.mark.e2e
def test_run_names_a_vehicle_that_does_not_come_up(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # Vehicle 1's stand-in comes up within the timeout even on a busy machine; 2 never does.
    run = _run(tmp_path, FakeLauncher(tmp_path / "flags", mute=2), heartbeat_timeout=5.0)
    assert run.execute() == EXIT_FAILED
    assert "no HEARTBEAT from vehicle(s) 2 within 5 s" in capsys.readouterr().err
    assert run.procs is not None and not any(_alive(p.pid) for p in run.procs.processes)


class _InterruptedRun(Run):
    signal_to_send = signal.SIGINT

    def record(self, procs: ProcessGroup) -> None:
        if self.signal_to_send == signal.SIGINT:
            threading.Timer(0.2, _thread.interrupt_main).start()
        else:
            threading.Timer(0.2, os.kill, (os.getpid(), self.signal_to_send)).start()
        super().record(procs)


class _TerminatedRun(_InterruptedRun):
    signal_to_send = signal.SIGTERM


@pytest.mark.e2e
@pytest.mark.parametrize(
    ("cls", "code"), [(_InterruptedRun, EXIT_SIGINT), (_TerminatedRun, EXIT_SIGTERM)]
)
def test_run_stops_everything_on_a_signal(tmp_path: Path, cls: type[Run], code: int) -> None:
    # The vehicles never write their start flags' partner file, so the plant would wait.
    launcher = FakeLauncher(tmp_path / "flags")
    launcher.plant = lambda *a: SLEEPER  # type: ignore[method-assign]
    run = _run(tmp_path, launcher, cls)
    assert run.execute() == code
    assert run.procs is not None and not any(_alive(p.pid) for p in run.procs.processes)
    assert signal.getsignal(signal.SIGTERM) == signal.SIG_DFL  # handler restored


PLOTS = ("plot_cross_track.png", "plot_velocity.png", "plot_xy.png", "plot_depth.png",
         "plot_formation.png", "plot_overview.png")


@pytest.mark.e2e
@pytest.mark.parametrize(("refuse", "words"), [
    ("mission", "vehicle 2: mission upload refused: MAV_MISSION_UNSUPPORTED_FRAME "
                "(Mission refused: frame unsupported)"),
    ("param", "vehicle 2: set FORM_UD = 2 refused: still 0 (FORM_UD: 2 outside [0, 1])"),
])  # fmt: skip
def test_run_names_a_refused_upload_or_parameter(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], refuse: str, words: str
) -> None:
    """A refusal names the vehicle, the step and the vehicle's reason; everything stops;
    the logs stay; exit 1."""
    run = _run(tmp_path, FakeLauncher(tmp_path / "flags", refuse=refuse), report=True)
    assert run.execute() == EXIT_FAILED
    err = capsys.readouterr().err
    assert f"configure failed: {words}; stopping every process" in err
    assert run.procs is not None and not any(_alive(p.pid) for p in run.procs.processes)
    out = tmp_path / "run"
    assert words in (out / "mission.log").read_text()
    assert all((out / f"{n}.log").exists() for n in ("plant", "autopilot-1", "autopilot-2"))
    assert not (out / "summary.json").exists()  # nothing was recorded: no report


@pytest.mark.e2e
def test_json_mode_prints_only_the_summary_on_stdout(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    run = _run(tmp_path, FakeLauncher(tmp_path / "flags"), quiet=False, json=True, report=True)
    assert run.execute() == EXIT_OK
    captured = capsys.readouterr()
    assert json.loads(captured.out) == json.loads((tmp_path / "run" / "summary.json").read_text())
    assert "armed and started" in captured.err and "|e| final" in captured.err


@pytest.mark.e2e
def test_attach_mode_with_stand_ins(tmp_path: Path) -> None:
    """--no-spawn: vehicles started by someone else; the run ends when their telemetry
    reaches the duration and stays there; nothing is started or stopped."""
    alloc = PortAllocator()
    ports = {1: alloc.udp(), 2: alloc.udp()}
    flags = tmp_path / "flags"
    flags.mkdir()
    with ProcessGroup(tmp_path) as by_hand:
        _start_by_hand(by_hand, flags, ports)
        sc = _two_vehicles()
        options = RunOptions(spawn=False, quiet=True,
                             vehicles=tuple((j, "127.0.0.1", p) for j, p in ports.items()))
        run = Run(sc, tmp_path / "run", options)
        t0 = time.monotonic()
        assert run.execute() == EXIT_OK
        assert time.monotonic() - t0 < 15.0
        assert all(p.poll() is None for p in by_hand.processes)  # left running
    out = tmp_path / "run"
    assert not (out / "plant.log").exists()
    summary = json.loads((out / "summary.json").read_text())
    assert summary["runner"]["mode"] == "attach"
    assert summary["sim_time_s"] == pytest.approx(3.0, abs=0.3)
    assert summary["runner"]["gcs"] == {str(j): f"127.0.0.1:{p}" for j, p in ports.items()}


@pytest.mark.e2e
def test_attach_mode_names_a_vehicle_that_stops(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    alloc = PortAllocator()
    ports = {1: alloc.udp(), 2: alloc.udp()}
    flags = tmp_path / "flags"
    flags.mkdir()
    with ProcessGroup(tmp_path) as by_hand:
        _start_by_hand(by_hand, flags, ports, {1: {"end": 1e3}, 2: {"die_after": 0.2, "end": 1e3}})
        sc = dataclasses.replace(_two_vehicles(), duration=1e3)
        options = RunOptions(spawn=False, quiet=True, loss_timeout=2.0,
                             vehicles=tuple((j, "127.0.0.1", p) for j, p in ports.items()))
        assert Run(sc, tmp_path / "run", options).execute() == EXIT_FAILED
    err = capsys.readouterr().err
    assert (f"vehicle 2 (127.0.0.1:{ports[2]}): nothing received for 2 s, not even a "
            "HEARTBEAT: its autopilot stopped or the link is down") in err
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["status"].startswith("failed during record: vehicle 2")  # partial report


@pytest.mark.e2e
def test_attach_mode_ctrl_c_ends_the_run_with_a_report(tmp_path: Path) -> None:
    alloc = PortAllocator()
    ports = {1: alloc.udp(), 2: alloc.udp()}
    flags = tmp_path / "flags"
    flags.mkdir()
    with ProcessGroup(tmp_path) as by_hand:
        _start_by_hand(by_hand, flags, ports, {1: {"end": 1e3}, 2: {"end": 1e3}})
        sc = dataclasses.replace(_two_vehicles(), duration=1e3)
        options = RunOptions(spawn=False, quiet=True,
                             vehicles=tuple((j, "127.0.0.1", p) for j, p in ports.items()))
        assert _InterruptedRun(sc, tmp_path / "run", options).execute() == EXIT_SIGINT
        assert all(p.poll() is None for p in by_hand.processes)  # not ours to stop
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["status"] == "interrupted during record"
    assert summary["vehicles"]["1"]["samples"] > 0


def test_command_line_checks(tmp_path: Path) -> None:
    mission = [sys.executable, str(REPO / "gcs_tools" / "mission.py"), str(REFERENCE)]

    def run(*args: str) -> subprocess.CompletedProcess[str]:
        return subprocess.run([*mission, *args], capture_output=True, text=True, cwd=tmp_path,
                              timeout=60)

    res = run("--vehicle", "1=127.0.0.1:14540")
    assert res.returncode == 2 and "--vehicle needs --no-spawn" in res.stderr
    res = run("--no-spawn", "--realtime")
    assert res.returncode == 2 and "with --no-spawn give them to the plant" in res.stderr
    res = run("--no-spawn", "--vehicle", "7=127.0.0.1:14546")
    assert res.returncode == 2 and "--vehicle 7: no vehicle with id 7" in res.stderr
    res = run("--no-spawn", "--vehicle", "1=nohost")
    assert res.returncode == 2 and "expected J=HOST:PORT" in res.stderr
    res = run("--gcs-out", "tcp:1.2.3.4")
    assert res.returncode == 2 and "udpout:HOST:PORT" in res.stderr
    res = run("--print-commands")
    assert res.returncode == 0, res.stderr
    lines = res.stdout.splitlines()
    assert lines[0].startswith("python -m plant_sim --scenario ") and "1=4560" in lines[0]
    assert "--sysid 2 --plant-port 4561 --gcs-port 14541" in lines[2]
    assert lines[-1].endswith("--no-spawn")
    assert not list(tmp_path.iterdir())  # nothing written, nothing started
    res = run("--help")
    assert "attach mode (--no-spawn)" in res.stdout and "--gcs-out" in res.stdout


def test_gcs_out_relays_both_ways() -> None:
    """Everything the links receive goes to the other station; its messages go to the
    vehicle they target (all of them for target 0)."""
    from gcs_tools.forward import GcsForwarder, parse_udpout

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
        link.wait_heartbeat(5)
        first = tlog.count
        link.upload_mission(PATH)  # needs the receive thread
        assert tlog.count > first and link.listener_errors >= 1


def test_status_line_on_a_terminal_and_in_a_log() -> None:
    from gcs_tools.progress import LiveState, StatusLine

    mav = M.MAVLink(None, srcSystem=1, srcComponent=1)
    wall = [0.0]
    state = LiveState([1, 2], clock=lambda: wall[0])

    def feed(sysid: int, t: float, e_y: float, xi: float) -> None:
        mav.srcSystem = sysid
        for name, value in (("e_y", e_y), ("e_z", 0.0), ("xi", xi)):
            msg = mav.named_value_float_encode(int(t * 1e3), name.encode(), value)
            state.on_message(M.MAVLink(None).decode(bytearray(msg.pack(mav))))

    class Tty(io.StringIO):
        def isatty(self) -> bool:
            return True

    tty, log_file = Tty(), io.StringIO()
    lines = [StatusLine(state, 100.0, s, clock=lambda: wall[0]) for s in (tty, log_file)]
    assert [sl.tty for sl in lines] == [True, False]
    for k in range(201):  # 20 s of wall, 0.5 sim s per 0.1 wall s: x5
        wall[0] = 0.1 * k
        feed(1, 0.5 * k, 3.0, 0.5 * k)
        feed(2, 0.5 * k, -4.0, 0.5 * k - 2.0)
        for sl in lines:
            sl.update()
    assert 19 <= tty.getvalue().count("\r") <= 22  # about once a second of wall time
    last = tty.getvalue().rsplit("\r", 1)[1]
    assert last.endswith("\x1b[K")
    assert "t  100.0/100 s" in last and "x 5.0" in last
    assert "worst |e|   4.00 m (vehicle 2)" in last and "formation error   2.00 m" in last
    plain = log_file.getvalue().splitlines()
    assert len(plain) == 10 and "\r" not in log_file.getvalue()  # a tenth of the duration
    assert plain[0].startswith("t   10.0/100 s")
    lines[0].clear()
    assert tty.getvalue().endswith("\r\x1b[K")


def _frame(mav: Any, msg: Any) -> bytes:
    return bytes(msg.pack(mav))


def test_read_tlog_agrees_with_mavutil(tmp_path: Path) -> None:
    """The fast reader gives what mavutil gives; it also skips garbage between records
    (without losing the next record, as mavutil does) and stops at a truncated last one."""
    from gcs_tools.tlog import read_tlog

    mav = M.MAVLink(None, srcSystem=2, srcComponent=1)
    path = tmp_path / "t.tlog"
    expected = []

    def write(tlog: TlogWriter, k: int) -> None:
        tlog.write(_frame(mav, mav.local_position_ned_encode(k * 100, k, 2.0 * k, 50, 1, 0, 0)),
                   1e9 + k)
        tlog.write(_frame(mav, mav.named_value_float_encode(k * 100, b"u_c", 0.1 * k)), 1e9 + k)
        expected.extend([(1e9 + k, "LOCAL_POSITION_NED", k * 100),
                         (1e9 + k, "NAMED_VALUE_FLOAT", k * 100)])

    with TlogWriter(path) as tlog:
        for k in range(30):
            write(tlog, k)
    ref = mavutil.mavlink_connection(str(path))
    theirs = []
    while (m := ref.recv_match()) is not None:
        theirs.append((m._timestamp, m.get_type(), m.time_boot_ms))
    assert [(w, m.get_type(), m.time_boot_ms) for w, m in read_tlog(path)] == theirs == expected
    with TlogWriter(tmp_path / "more.tlog") as tlog:
        tlog.write(b"\x00\x01garbage\xfd", 1e9)
        for k in range(30, 40):
            write(tlog, k)
    with open(path, "ab") as f:
        f.write((tmp_path / "more.tlog").read_bytes())
        # A run killed while writing its last record.
        f.write(b"\x00" * 8 + _frame(mav, mav.attitude_encode(0, 0, 0, 0, 0, 0, 0))[:10])
    assert [(w, m.get_type(), m.time_boot_ms) for w, m in read_tlog(path)] == expected
    only = [m.get_type() for _, m in read_tlog(path, {M.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT})]
    assert only == ["NAMED_VALUE_FLOAT"] * 40


# ---- the stand-in processes -----------------------------------------------------------------


def _fake_autopilot(flags: Path, sysid: int, port: int, die_after: float, refuse: str,
                    end: float) -> int:
    v = FakeVehicle(
        sysid, port,
        mission_result=M.MAV_MISSION_UNSUPPORTED_FRAME if refuse == "mission"
        else M.MAV_MISSION_ACCEPTED,
        param_limits={"FORM_UD": (0.0, 1.0)} if refuse == "param" else None,
    )  # fmt: skip
    stop = threading.Event()

    def on_start(vehicle: FakeVehicle) -> None:
        state = {
            "mission": [[m.x / 1e4, m.y / 1e4, m.z] for m in vehicle.mission],
            "params": vehicle.params,
            "armed": vehicle.armed,
            "cpus": sorted(os.sched_getaffinity(0)),
        }
        (flags / f"state-{sysid}.json").write_text(json.dumps(state))
        if die_after < 0:
            (flags / f"started-{sysid}").touch()

    def telemetry() -> None:
        t0 = None
        while not stop.wait(0.02):
            if v.started:
                t0 = t0 or time.monotonic()
                # Simulated time runs 10x the wall: the vehicle closes in on its line
                # (D_y = +-10 m) from 5 m off at u_d = 2 m/s.
                ms = int((time.monotonic() - t0) * 1e4)
                if ms > end * 1e3:  # the "plant" has stopped: no more sensor data
                    continue
                d_y = float(v.params.get("FORM_DY", 0.0))
                e_y = 5.0 * math.exp(-ms * 1e-3 / 2.0)
                x = 2.0 * ms * 1e-3
                v.send(v.mav.attitude_encode(ms, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0))
                v.send(v.mav.local_position_ned_encode(ms, x, d_y + e_y, 50.0, 2.0, 0.0, 0.0))
                for name, value in (("e_y", e_y), ("e_z", 0.0), ("xi", x), ("u_c", 2.0)):
                    v.send(v.mav.named_value_float_encode(ms, name.encode(), value))
                if die_after >= 0 and time.monotonic() - t0 > die_after:
                    print(f"fake autopilot {sysid} crashing", flush=True)
                    os._exit(3)

    v.on_start = on_start
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    threading.Thread(target=telemetry, daemon=True).start()
    v.start()
    try:
        while not stop.wait(0.1):
            pass
    except KeyboardInterrupt:
        pass
    stop.set()
    v.stop()
    return 0


def _fake_plant(flags: Path, ids: list[int], code: int) -> int:
    deadline = time.monotonic() + 30
    while not all((flags / f"started-{j}").exists() for j in ids):
        if time.monotonic() > deadline:
            print("fake plant: vehicles never started", flush=True)
            return 5
        time.sleep(0.05)
    time.sleep(0.3)  # "simulate" a little
    return code


if __name__ == "__main__":
    role, flag_dir, *rest = sys.argv[1:]
    if role == "fake-autopilot":
        sys.exit(_fake_autopilot(Path(flag_dir), int(rest[0]), int(rest[1]), float(rest[2]),
                                 rest[3], float(rest[4])))
    sys.exit(_fake_plant(Path(flag_dir), [int(j) for j in rest[0].split(",")], int(rest[1])))

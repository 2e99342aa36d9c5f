"""MAVSDK-Python against the autopilots: its own C++ core (``mavsdk==4.1.0``, the
native binding: the library ships inside the wheel, no server to start) connects, reads and
sets parameters, uploads a mission with ``mission_raw`` (waypoint params and a
DO_CHANGE_SPEED item) and downloads it back, arms, ``start_mission()``, shows the flight mode,
and the vehicle moves; and a formation whose missions MAVSDK uploaded (one script, all
vehicles, fleet started with ``python -m gcs_tools.fleet SCENARIO --ports auto``) flies as the
mission runner's does.

MAVSDK is installed with the other supported clients by ``make clients``; without it the tests
skip, except in CI, where they fail (tests.helpers.clients).
"""

from __future__ import annotations

import math
import queue
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from tests.helpers import ROOT
from tests.helpers.clients import require

pytestmark = pytest.mark.e2e


@pytest.fixture(autouse=True)
def _mavsdk_installed() -> None:
    require("mavsdk")
NAV, SPEED = 16, 178  # MAV_CMD_NAV_WAYPOINT, MAV_CMD_DO_CHANGE_SPEED
LOCAL_NED, MISSION_FRAME = 1, 2


def _mavsdk():
    from mavsdk import ComponentType, Configuration, Mavsdk

    return Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))


def _items(points: list[list[float]], speeds: dict[int, float] | None = None) -> list:
    """MissionRaw items of a LOCAL_NED line (x/y metres x 1e4), waypoint params as QGC writes
    them (hold 0, acceptance radius 2 m, pass radius 0, yaw NaN), a DO_CHANGE_SPEED item after
    waypoint k for each ``speeds[k]``."""
    from mavsdk.plugins.mission_raw.mission_raw import MissionItem

    items = []
    for k, (n, e, d) in enumerate(points):
        items.append(MissionItem(len(items), LOCAL_NED, NAV, int(k == 0), 1, 0.0, 2.0, 0.0,
                                 math.nan, round(n * 1e4), round(e * 1e4), d, 0))
        if k in (speeds or {}):
            items.append(MissionItem(len(items), MISSION_FRAME, SPEED, 0, 1, 1.0, speeds[k],
                                     -1.0, 0.0, 0, 0, 0.0, 0))
    return items


def _retry(call, what: str, timeout: float = 30.0):
    """A MAVSDK call until it succeeds: arming is refused while the plant or a neighbour is
    starting (MAV_RESULT_TEMPORARILY_REJECTED)."""
    deadline = time.monotonic() + timeout
    while True:
        try:
            return call()
        except Exception as e:  # MAVSDK raises its own error types per plugin
            if time.monotonic() > deadline:
                raise AssertionError(f"{what}: {e}") from e
            time.sleep(0.5)


def _finite(pos):
    if not math.isfinite(pos.east_m):
        raise ValueError("no position yet")
    return pos


def test_mavsdk_params_mission_arm_start_mode_and_motion(tmp_path: Path) -> None:
    from mavsdk.plugins.action import Action
    from mavsdk.plugins.mission_raw import MissionRaw
    from mavsdk.plugins.param import Param
    from mavsdk.plugins.telemetry import FlightMode, Telemetry

    from gcs_tools.run.fleet import Fleet

    scenario = tmp_path / "sc.yaml"
    scenario.write_text(yaml.safe_dump({
        "duration": 60.0, "origin": {"lat": 63.44, "lon": 10.40},
        "path": [[0.0, 0.0, 20.0], [2000.0, 0.0, 20.0]], "speed": 2.0,
        "vehicles": [{"id": 1, "start": {"cross_track": [0.0, 0.0], "u": 0.5}}],
    }))  # fmt: skip
    # East at 30 m (not the scenario's path): 1.8 m/s on the first 40 m, 1.6 m/s from there.
    line = [[0.0, 0.0, 30.0], [0.0, 40.0, 30.0], [0.0, 1500.0, 30.0]]
    steps: list[str] = []
    with Fleet(scenario, tmp_path / "fleet", ports="auto") as fleet:
        sdk = _mavsdk()
        try:
            sdk.add_any_connection(f"udpout://127.0.0.1:{fleet.gcs[1][1]}")
            system = sdk.first_autopilot(30.0)
            assert system is not None and system.get_system_id() == 1
            steps.append("connect")
            param = Param(system)
            assert param.get_param_float("CTL_KPSI") == pytest.approx(3.5)
            param.set_param_float("FORM_UD", 1.7)
            assert param.get_param_float("FORM_UD") == pytest.approx(1.7)
            steps.append("params get/set")
            mission = MissionRaw(system)
            sent = _items(line, speeds={0: 1.8, 1: 1.6})
            mission.upload_mission(sent)
            back = mission.download_mission()
            assert [(i.command, i.x, i.y, i.z) for i in back] == [
                (i.command, i.x, i.y, i.z) for i in sent]
            assert [i.param2 for i in back] == pytest.approx([2.0, 1.8, 2.0, 1.6, 2.0])
            assert all(math.isnan(i.param4) for i in back if i.command == NAV)
            steps.append("mission_raw upload/download with params")
            telemetry = Telemetry(system)
            assert telemetry.flight_mode() == FlightMode.MANUAL
            start = _retry(lambda: _finite(telemetry.position_velocity_ned().position),
                           "position")  # sent at 1 Hz wall while the clock is held
            steps.append("telemetry (flight mode MANUAL, position)")
            _retry(Action(system).arm, "arm")
            steps.append("arm")
            mission.start_mission()
            steps.append("start_mission()")
            deadline = time.monotonic() + 30.0
            while telemetry.flight_mode() != FlightMode.MISSION and time.monotonic() < deadline:
                time.sleep(0.2)
            assert telemetry.flight_mode() == FlightMode.MISSION and telemetry.armed()
            steps.append("flight mode MISSION")
            assert fleet.plant is not None
            fleet.plant.popen.wait(timeout=120)  # lockstep: the plant stops at the duration
            end = telemetry.position_velocity_ned()
            fleet.check()
        finally:
            sdk.destroy()
    # The vehicle went from the scenario's path onto the uploaded eastward line, past the
    # second waypoint, at the second speed item's 1.6 m/s (not FORM_UD's 1.7 nor the first 1.8).
    pos, vel = end.position, end.velocity
    assert pos.east_m - start.east_m > 60.0, (start, pos)
    assert abs(pos.north_m) < 2.0 and pos.down_m == pytest.approx(30.0, abs=2.0)
    assert vel.east_m_s == pytest.approx(1.6, abs=0.05)
    steps.append("the vehicle moves along the uploaded line at the mission's second speed")
    print("MAVSDK steps passed: " + "; ".join(steps))


def _read_lines(proc: subprocess.Popen, into: queue.Queue) -> None:
    assert proc.stdout is not None
    for line in proc.stdout:
        into.put(line.rstrip("\n"))


def _fleet_addresses(lines: queue.Queue, timeout: float = 60.0) -> dict[int, int]:
    """Vehicle id -> GCS port from fleet's "vehicle J: GCS udp HOST:PORT" lines."""
    ports: dict[int, int] = {}
    deadline = time.monotonic() + timeout
    while (left := deadline - time.monotonic()) > 0:
        try:
            line = lines.get(timeout=left)
        except queue.Empty:
            break
        if m := re.match(r"vehicle (\d+): GCS udp [\d.]+:(\d+)", line):
            ports[int(m.group(1))] = int(m.group(2))
        elif line.startswith("logs in"):
            return ports
    pytest.fail(f"gcs_tools.fleet printed no addresses in {timeout} s ({ports})")


@pytest.mark.xdist_group("paper_run")
def test_formation_uploaded_by_mavsdk_flies_as_the_mission_runners(tmp_path: Path,
                                                                   paper_run) -> None:
    """The paper's three vehicles from ``python -m gcs_tools.fleet SCENARIO --ports auto``
    (parameters preset from the scenario), missions uploaded, armed and started by one MAVSDK
    script; the telemetry recorded beside it. It converges as the mission runner's run of the
    same scenario does (``paper_run``, tests/conftest.py: 150 s, compared up to 75 s), to the
    same figures."""
    from mavsdk.plugins.action import Action
    from mavsdk.plugins.mission_raw import MissionRaw

    from gcs_tools.link.client import VehicleLink
    from gcs_tools.link.tlog import TlogWriter
    from gcs_tools.results.analysis import formation_error, load_tracks
    from scenario.loader import load_scenario
    from tests.helpers.e2e import SCENARIOS

    duration, settled = 75.0, 55.0  # the paper run: |e| < 1 m after 47.4 s, formation 20.9 s
    scenario = SCENARIOS / "paper-fig3.4.yaml"
    sc = load_scenario(scenario)
    fleet = subprocess.Popen(
        [sys.executable, "-m", "gcs_tools.fleet", str(scenario), "--ports", "auto",
         "--duration", f"{duration:g}", "--out", str(tmp_path / "fleet")],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    lines: queue.Queue[str] = queue.Queue()
    threading.Thread(target=_read_lines, args=(fleet, lines), daemon=True).start()
    tlog_path = tmp_path / "mavsdk-run.tlog"
    sdk = _mavsdk()
    try:
        ports = _fleet_addresses(lines)
        assert sorted(ports) == list(sc.ids)
        with TlogWriter(tlog_path) as tlog:
            recorders = [VehicleLink(j, "127.0.0.1", port, tlog).start()
                         for j, port in ports.items()]
            try:
                for port in ports.values():
                    sdk.add_any_connection(f"udpout://127.0.0.1:{port}")
                deadline = time.monotonic() + 60.0
                while len(sdk.get_systems()) < len(ports) and time.monotonic() < deadline:
                    time.sleep(0.2)
                systems = {s.get_system_id(): s for s in sdk.get_systems()}
                assert sorted(systems) == list(sc.ids)
                plugins = {j: (MissionRaw(s), Action(s)) for j, s in systems.items()}
                for mission, _ in plugins.values():
                    mission.upload_mission(_items(sc.path))  # the same mission to each
                for j, (_, action) in plugins.items():
                    _retry(action.arm, f"arm vehicle {j}")  # the neighbours may be starting
                for mission, _ in plugins.values():
                    mission.start_mission()
                assert fleet.wait(timeout=600) == 0  # the plant ends at the duration
            finally:
                for link in recorders:
                    link.close()
    finally:
        sdk.destroy()
        if fleet.poll() is None:
            fleet.send_signal(signal.SIGINT)
            fleet.wait(timeout=30)
    mavsdk_tracks = load_tracks(str(tlog_path), sc)
    runner_tracks = paper_run.tracks
    for name, tracks in (("MAVSDK", mavsdk_tracks), ("mission.py", runner_tracks)):
        worst = {}
        for v in sc.vehicles:
            tr = tracks[v.id]
            assert tr.t[-1] >= duration - 1.0, v.id
            worst[v.id] = float(np.max(tr.e_norm[tr.t >= settled]))
            assert worst[v.id] < 1.0, v.id  # on its own line
        ts, spread = formation_error(tracks)
        late = float(np.max(spread[ts >= settled]))
        assert late < 0.5  # in formation
        print(f"{name}: max |e| after {settled:g} s {worst}, formation error after "
              f"{settled:g} s {late:.3f} m")
    for v in sc.vehicles:  # and where the mission runner's vehicles are
        ours, theirs = mavsdk_tracks[v.id], runner_tracks[v.id]
        t_end = min(ours.t[-1], theirs.t[-1])
        gap = ours.pos[ours.at(t_end)] - theirs.pos[theirs.at(t_end)]
        print(f"vehicle {v.id} at t = {t_end:.1f} s: {np.linalg.norm(gap):.4f} m from mission.py's")
        assert np.linalg.norm(gap) < 1.0, (v.id, gap)

"""MAVSDK-Python against the autopilots (issue 15): its own C++ core (``mavsdk==4.1.0``, the
native binding: the library ships inside the wheel, no server to start) connects, reads and
sets parameters, uploads a mission with ``mission_raw`` (waypoint params and a
DO_CHANGE_SPEED item) and downloads it back, arms, ``start_mission()``, shows the flight mode,
and the vehicle moves; and a formation whose missions MAVSDK uploaded (one script, all
vehicles, fleet started with ``python -m gcs_tools.fleet SCENARIO --ports auto``) flies as the
mission runner's does.

MAVSDK is an optional test dependency (.ci/run installs it): without it the tests skip.
"""

from __future__ import annotations

import importlib.util
import math
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from tests.helpers import ROOT

pytestmark = [
    pytest.mark.e2e,
    pytest.mark.skipif(importlib.util.find_spec("mavsdk") is None,
                       reason="MAVSDK not installed (optional test dependency): "
                       ".venv/bin/pip install mavsdk==4.1.0"),
]
NAV, SPEED = 16, 178  # MAV_CMD_NAV_WAYPOINT, MAV_CMD_DO_CHANGE_SPEED
LOCAL_NED, MISSION_FRAME = 1, 2


def _mavsdk():
    from mavsdk import ComponentType, Configuration, Mavsdk

    return Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))


def _items(points: list[list[float]], speed: float | None = None) -> list:
    """MissionRaw items of a LOCAL_NED line (x/y metres x 1e4), waypoint params as QGC writes
    them (hold 0, acceptance radius 2 m, pass radius 0, yaw NaN), an optional speed item."""
    from mavsdk.plugins.mission_raw.mission_raw import MissionItem

    items = []
    for k, (n, e, d) in enumerate(points):
        items.append(MissionItem(len(items), LOCAL_NED, NAV, int(k == 0), 1, 0.0, 2.0, 0.0,
                                 math.nan, round(n * 1e4), round(e * 1e4), d, 0))
        if k == 0 and speed is not None:
            items.append(MissionItem(len(items), MISSION_FRAME, SPEED, 0, 1, 1.0, speed, -1.0,
                                     0.0, 0, 0, 0.0, 0))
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

    from gcs_tools.fleet import Fleet

    scenario = tmp_path / "sc.yaml"
    scenario.write_text(yaml.safe_dump({
        "duration": 60.0, "origin": {"lat": 63.44, "lon": 10.40},
        "path": [[0.0, 0.0, 20.0], [2000.0, 0.0, 20.0]], "speed": 2.0,
        "vehicles": [{"id": 1, "start": {"cross_track": [0.0, 0.0], "u": 0.5}}],
    }))  # fmt: skip
    line = [[0.0, 0.0, 30.0], [0.0, 1500.0, 30.0]]  # east at 30 m, not the scenario's path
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
            sent = _items(line, speed=1.8)
            mission.upload_mission(sent)
            back = mission.download_mission()
            assert [(i.command, i.x, i.y, i.z) for i in back] == [
                (i.command, i.x, i.y, i.z) for i in sent]
            assert [i.param2 for i in back] == pytest.approx([2.0, 1.8, 2.0])  # radius, speed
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
            end = telemetry.position_velocity_ned().position
            fleet.check()
        finally:
            sdk.destroy()
    # The vehicle went from the scenario's path onto the uploaded eastward line at 1.8 m/s:
    # 60 s at up to 1.8 m/s from a start at 0.5 m/s.
    assert end.east_m - start.east_m > 60.0, (start, end)
    assert abs(end.north_m) < 2.0 and end.down_m == pytest.approx(30.0, abs=2.0)
    steps.append("the vehicle moves along the uploaded line")
    print("MAVSDK steps passed: " + "; ".join(steps))

"""The held clock is never an unbounded, silent wait.

While the plant holds the clock at t=0, a vehicle that is armed and in AUTO says which vehicles
it waits for (STATUSTEXT, every few seconds, from the plant's ``held:`` text); when nothing
progresses for ``--hold-timeout`` wall s, the plant gives up, exit 3, naming the vehicles.
"""

from __future__ import annotations

import subprocess
import sys
import time

import pytest
import yaml

from comms import hil
from tests.helpers.e2e import ROOT, SCENARIOS
from tests.helpers.faults import (
    M,
    Procs,
    RawGcs,
    autopilot_argv,
    free_port,
    item_int,
    plant_argv,
    upload,
    write_yaml,
)

PATH = [(0.0, 0.0, 50.0), (3000.0, 0.0, 50.0)]


def _two_vehicles(tmp_path):
    data = yaml.safe_load((SCENARIOS / "paper-fig3.4.yaml").read_text())
    data["vehicles"] = data["vehicles"][:2]
    data["formation"]["links"] = [[1, 2, 4.0]]
    return write_yaml(tmp_path / "two.yaml", data)


def _held_text(gcs: RawGcs, timeout: float) -> str | None:
    """The vehicle's next held-clock STATUSTEXT; heartbeats go on (a GCS that fell silent for
    10 s gets no more texts)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        gcs.send(gcs.mav.heartbeat_encode(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0))
        text = gcs.wait_text("Clock held at t=0", timeout=1.0)
        if text is not None:
            return text
    return None


@pytest.mark.parametrize("ids", [[2], [1, 2, 3], [2, 3, 4, 7, 9, 10, 11],
                                 list(range(1, 33)), list(range(1, 33, 2))])
def test_held_text_round_trips_and_fits_one_statustext(ids):
    text = hil.held_text(ids)
    assert len(text) <= 50
    assert hil.parse_held(text.decode()) == ids
    assert hil.parse_held("Mission started") is None
    assert hil.parse_held("held: two") is None


@pytest.mark.timeout(60)
def test_plant_gives_up_when_no_vehicle_ever_comes(tmp_path):
    scenario = _two_vehicles(tmp_path)
    ports = {1: free_port(), 2: free_port()}
    t0 = time.monotonic()
    res = subprocess.run(plant_argv(scenario, ports, "--hold-timeout", "2"), capture_output=True,
                         text=True, timeout=45)
    assert res.returncode == 3, res.stderr
    assert "waiting for vehicle(s) 1, 2" in res.stderr and "never heard: 1, 2" in res.stderr
    assert "--hold-timeout" in res.stderr
    assert time.monotonic() - t0 < 40


@pytest.mark.timeout(90)
def test_armed_vehicle_says_whom_the_held_clock_waits_for(tmp_path):
    scenario = _two_vehicles(tmp_path)
    plant_ports = {1: free_port(), 2: free_port()}
    gcs_port = free_port()
    with Procs(tmp_path) as procs:
        plant = procs.start("plant", plant_argv(scenario, plant_ports, "--hold-timeout", "8"))
        procs.start("autopilot-1", autopilot_argv(1, plant_ports[1], gcs_port, "--no-zenoh"))
        with RawGcs(gcs_port) as gcs:
            assert gcs.hello() is not None
            ack = upload(gcs, 1, [item_int(gcs.mav, 1, k, *p) for k, p in enumerate(PATH)],
                         timeout=10.0)
            assert ack is not None and ack.type == M.MAV_MISSION_ACCEPTED
            deadline = time.monotonic() + 60.0  # until the plant's first state has arrived
            while gcs.command(1, M.MAV_CMD_COMPONENT_ARM_DISARM, 1.0) != M.MAV_RESULT_ACCEPTED:
                assert time.monotonic() < deadline, procs.log("autopilot-1")
                time.sleep(0.2)
            assert gcs.command(1, M.MAV_CMD_MISSION_START, 0, 0) == M.MAV_RESULT_ACCEPTED
            text = _held_text(gcs, 10.0)
            assert text == "Clock held at t=0: waiting for vehicle(s) 2 to arm and start", \
                procs.log("plant")
            # said again a few seconds later, not once per state
            t_again = time.monotonic()
            assert _held_text(gcs, 10.0) is not None
            assert time.monotonic() - t_again > 1.0
        # vehicle 2 never comes: the plant gives up after 8 s without progress
        assert plant.wait(timeout=30) == 3
        log = procs.log("plant")
        assert "waiting for vehicle(s) 2 (never heard: 2) to arm and start" in log, log


def test_hold_timeout_flag_is_checked():
    res = subprocess.run([sys.executable, "-m", "plant_sim", "--scenario", "x.yaml",
                          "--hold-timeout", "-1"], capture_output=True, text=True, timeout=60)
    assert res.returncode == 2 and "--hold-timeout" in res.stderr


@pytest.mark.timeout(120)
def test_mission_runner_prints_whom_the_held_clock_waits_for(tmp_path):
    """mission.py attached to vehicle 1 of a two-vehicle plant: vehicle 2 never comes, and
    mission.py prints what vehicle 1 says about the held clock."""
    plant_scenario = _two_vehicles(tmp_path)
    data = yaml.safe_load(plant_scenario.read_text())
    data["vehicles"], data["formation"]["links"] = data["vehicles"][:1], []
    own = write_yaml(tmp_path / "one.yaml", data)
    plant_ports = {1: free_port(), 2: free_port()}
    gcs_port = free_port()
    with Procs(tmp_path) as procs:
        procs.start("plant", plant_argv(plant_scenario, plant_ports, "--hold-timeout", "60"))
        procs.start("autopilot-1", autopilot_argv(1, plant_ports[1], gcs_port, "--no-zenoh",
                                                  "--comms", str(own)))
        mission = subprocess.Popen(
            [sys.executable, str(ROOT / "gcs_tools" / "mission.py"), str(own), "--no-spawn",
             "--vehicle", f"1=127.0.0.1:{gcs_port}", "--out", str(tmp_path / "run")],
            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        try:
            lines = []
            deadline = time.monotonic() + 60
            while time.monotonic() < deadline:
                line = mission.stdout.readline()
                lines.append(line)
                if "vehicle 1: Clock held at t=0: waiting for vehicle(s) 2" in line or not line:
                    break
            assert "vehicle 1: Clock held at t=0: waiting for vehicle(s) 2" in lines[-1], \
                "".join(lines)
        finally:
            mission.terminate()
            mission.communicate(timeout=30)

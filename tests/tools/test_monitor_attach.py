"""Watching and attaching, with the real plant and autopilots:

- ``python -m gcs_tools.monitor`` prints the live telemetry of a mission that mission.py runs
  in real time, without disturbing it (every sample still reaches the run's tlog), while
  ``--gcs-out`` relays the vehicles to a stand-in QGroundControl socket;
- ``mission.py --no-spawn`` runs a scenario (its path a QGC WPL 110 file) on processes
  started by hand (``gcs_tools.fleet``), and names a vehicle that is not running.

About 30 s in all.
"""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from pymavlink.dialects.v20 import common as M

from gcs_tools.results.analysis import load_tracks
from gcs_tools.run.fleet import Fleet
from gcs_tools.run.ports import PortAllocator
from geometry.geodesy import Origin
from scenario.loader import load_scenario
from scenario.waypoints import format_wpl, from_ned
from tests.helpers.e2e import ROOT, finish_mission, start_mission

pytestmark = pytest.mark.e2e
MISSION = [sys.executable, str(ROOT / "gcs_tools" / "mission.py")]


def _two_vehicles(duration: float, path: object) -> dict:
    return {
        "name": "watch",
        "duration": duration,
        "path": path,
        "speed": 1.5,
        "formation": {"links": [[1, 2, 4.0]]},
        "vehicles": [
            {"id": 1, "offset": [0.0, 8.0, 0.0], "start": {"cross_track": [5.0, 3.0]}},
            {"id": 2, "offset": [10.0, -8.0, 0.0], "start": {"cross_track": [-5.0, -3.0]}},
        ],
    }


def _wait_for(path: Path, text: str, timeout: float = 60.0) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if path.exists() and text in path.read_text():
            return
        time.sleep(0.2)
    pytest.fail(f"{text!r} never appeared in {path}")


def test_monitor_watches_a_realtime_run_without_disturbing_it(tmp_path: Path) -> None:
    qgc = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)  # stands in for QGroundControl
    qgc.bind(("127.0.0.1", 0))
    qgc.settimeout(0.1)
    duration = 12.0
    proc, out = start_mission(
        tmp_path, _two_vehicles(duration, [[0.0, 0.0, 20.0], [2000.0, 0.0, 20.0]]),
        extra=["--realtime", "--speed", "3", "--gcs-out",
               f"udpout:127.0.0.1:{qgc.getsockname()[1]}"])
    try:
        _wait_for(out / "mission.log", "armed and started")
        mon = subprocess.run(
            [sys.executable, "-m", "gcs_tools.monitor", "--run", str(out), "--duration", "2.5",
             "--interval", "1", "--lines"],
            cwd=ROOT, capture_output=True, text=True, timeout=60)
        relayed: dict[int, list] = {}
        mav = M.MAVLink(None)
        deadline = time.monotonic() + 2.0
        while time.monotonic() < deadline:
            try:
                data = qgc.recv(65535)
            except TimeoutError:
                continue
            for m in mav.parse_buffer(data) or ():
                relayed.setdefault(m.get_srcSystem(), []).append(m)
        out, sc, tracks = finish_mission(proc, out)
    finally:
        qgc.close()
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert mon.returncode == 0, mon.stderr
    blocks: dict[int, list[float]] = {1: [], 2: []}
    for line in mon.stdout.splitlines():
        cells = line.split()
        if len(cells) == 20 and cells[1] in ("1", "2"):  # wall time, then the table row
            assert cells[2] == "MISSION" and cells[3] == "yes", line
            blocks[int(cells[1])].append(float(cells[4]))
    for times in blocks.values():
        assert len(times) >= 2, mon.stdout
        assert times[-1] > times[0]  # the simulated time advances between refreshes
    # Not disturbed: every 10 Hz sample of the run reached the run's own tlog (the samples
    # land within a control period of the 0.1 s grid).
    for j, tr in tracks.items():
        assert tr.t[-1] >= duration - 0.2, j
        assert len(tr.t) >= duration * 10 - 1, j
        assert np.max(np.diff(tr.t)) <= 0.1 + 0.01 + 1e-6, j
    # --gcs-out: both vehicles on the map around the scenario's origin.
    for j in (1, 2):
        beats = [m for m in relayed.get(j, []) if m.get_type() == "HEARTBEAT"]
        assert beats and beats[0].type == M.MAV_TYPE_SUBMARINE, j
        gpi = [m for m in relayed[j] if m.get_type() == "GLOBAL_POSITION_INT"]
        assert gpi, j
        assert abs(gpi[-1].lat * 1e-7 - sc.origin.lat) < 0.01
        assert abs(gpi[-1].lon * 1e-7 - sc.origin.lon) < 0.01
        # mm: the path is 20 m deep and each vehicle starts 3 m off it in depth; how far it
        # has converged when the relay is sampled depends on the machine's speed.
        assert gpi[-1].relative_alt == pytest.approx(-20_000, abs=3_500)


def test_attach_mode_runs_vehicles_started_by_hand(tmp_path: Path) -> None:
    """The plant and autopilots from gcs_tools.run.fleet (as a user would start them by hand);
    the scenario's path is a QGC WPL 110 file heading north-east at 25 m."""
    origin = Origin(63.44, 10.40)
    line = [(0.0, 0.0, 25.0), (1200.0, 1200.0, 25.0)]
    (tmp_path / "route.waypoints").write_text(format_wpl(from_ned(line, origin)))
    scenario = tmp_path / "attach.yaml"
    scenario.write_text(yaml.safe_dump({**_two_vehicles(60.0, "route.waypoints"),
                                        "origin": {"lat": origin.lat, "lon": origin.lon}}))
    with Fleet(scenario, tmp_path / "fleet", ports="auto") as fleet:
        res = subprocess.run(
            [*fleet.attach_command()[:4], "--out", str(tmp_path / "run"), "--json", "--quiet",
             *fleet.attach_command()[4:]],
            cwd=ROOT, capture_output=True, text=True, timeout=300,
            env={**os.environ, "PYTHONUNBUFFERED": "1"})
        assert res.returncode == 0, res.stderr
        fleet.check()  # nothing died; the plant ended at the duration
        assert fleet.plant is not None and fleet.plant.poll() == 0
        assert all(fleet.procs.get(f"autopilot-{j}").poll() is None for j in (1, 2))
    out = tmp_path / "run"
    summary = json.loads(res.stdout)
    assert summary["runner"]["mode"] == "attach" and summary["status"] == "completed"
    assert summary["sim_time_s"] == pytest.approx(60.0, abs=0.2)
    assert not (out / "plant.log").exists()  # mission.py started nothing
    sc = load_scenario(out / "scenario.yaml")
    assert np.allclose(sc.path, line, atol=0.01)  # the file, converted on the origin
    tracks = load_tracks(str(out / "telemetry.tlog"), sc)
    for j, tr in tracks.items():
        assert tr.e_norm[-1] < 1.0, j  # on its own line beside the file's path
        heading = np.degrees(np.arctan2(tr.vel[-1, 1], tr.vel[-1, 0]))
        assert heading == pytest.approx(45.0, abs=3.0), j
    assert summary["vehicles"]["1"]["final_cross_track_m"] < 1.0


def test_attach_mode_names_a_vehicle_that_is_not_running(tmp_path: Path) -> None:
    port = PortAllocator().udp()
    scenario = tmp_path / "one.yaml"
    scenario.write_text(yaml.safe_dump({"path": [[0, 0, 10], [100, 0, 10]], "speed": 1.5,
                                        "vehicles": [{"id": 1}]}))
    t0 = time.monotonic()
    res = subprocess.run(
        [*MISSION, str(scenario), "--no-spawn", "--vehicle", f"1=127.0.0.1:{port}",
         "--heartbeat-timeout", "1", "--out", str(tmp_path / "run")],
        cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert res.returncode == 1
    assert time.monotonic() - t0 < 20
    assert (f"no HEARTBEAT from vehicle(s) 1 within 1 s; is `python -m autopilot` running for "
            f"vehicle 1 with its GCS port at 127.0.0.1:{port}?") in res.stderr
    assert (tmp_path / "run" / "mission.log").exists()

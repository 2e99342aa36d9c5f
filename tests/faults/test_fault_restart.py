"""End to end (mission.py, real plant, real autopilots over real Zenoh):

- An autopilot hangs (SIGSTOP), so the plant drops it from the lockstep and it drifts with the
  propeller stopped, then is killed (SIGKILL): ``mission.py --on-loss restart`` starts it again;
  the new process gets its mission and parameters from the GCS again (mission.py notices its
  disarmed HEARTBEAT after the loss), is armed and started, rejoins the lockstep and the
  formation re-forms.
- A comms blackout (``comms.blackout``, 60 s of simulated time): every vehicle drops its
  neighbours after the timeout and keeps its line at u_d (the along-track spread frozen), and
  the formation re-forms once the link is back.
"""

from __future__ import annotations

import os
import re
import signal
import time
from pathlib import Path

import numpy as np
import pytest

from gcs_tools.results.analysis import along_speed, formation_error
from tests.helpers.e2e import (
    LEAN_RATE,
    autopilot_pid,
    finish_mission,
    run_mission,
    start_mission,
)
from tests.helpers.faults import tlog_messages, wait_for

pytestmark = pytest.mark.e2e
PATH = [[0.0, 0.0, 40.0], [0.0, 3000.0, 40.0]]
U_D = 2.0
ARMED_AUTO = 128 | 4  # MAV_MODE_FLAG_SAFETY_ARMED | MAV_MODE_FLAG_AUTO_ENABLED


OUTAGE = 20.0  # simulated s the survivor runs alone before the hung autopilot is killed


def _dropped_at(plant_log: str, sysid: int) -> float | None:
    """Simulated time at which the plant logged vehicle ``sysid`` silent, or None."""
    found = re.search(rf"t=([0-9.]+): vehicle {sysid} silent", plant_log)
    return float(found.group(1)) if found else None


def _sim_time(tlog: Path, sysid: int) -> float:
    """Simulated time of vehicle ``sysid``'s newest LOCAL_POSITION_NED in a growing tlog."""
    last = 0.0
    if tlog.exists():
        for msg in tlog_messages(tlog, {"LOCAL_POSITION_NED"}):
            if msg.get_srcSystem() == sysid:
                last = msg.time_boot_ms / 1000.0
    return last


def _window(ts: np.ndarray, values: np.ndarray, t0: float, t1: float = np.inf) -> np.ndarray:
    sel = values[(ts >= t0) & (ts <= t1)]
    assert len(sel) > 0, f"no samples in [{t0}, {t1}]"
    return sel


def test_hung_then_killed_autopilot_restarts_and_the_formation_reforms(tmp_path):
    sc_dict = {
        "name": "restart", "duration": 400.0, "path": PATH, "speed": U_D,
        "control_rate": LEAN_RATE,  # the fault, not the rate, is under test
        "formation": {"links": [[1, 2, 4.0]]},
        "vehicles": [{"id": 1, "offset": [0, -8, 0], "start": {"cross_track": [2, 0], "u": 2}},
                     {"id": 2, "offset": [0, 8, 0], "start": {"cross_track": [-2, 0], "u": 2}}],
        "comms": {"period": 0.5, "latency": 0.1},
    }
    # Paced (10 x real time), so that the lone survivor does not cover hundreds of simulated
    # seconds while the restarted autopilot starts up (wall time: 10 s under two CPU hogs).
    # The outage itself is measured in simulated time: the hung autopilot is killed once the
    # survivor has gone OUTAGE s past the drop, so the drift is the same on a quiet and on a
    # loaded machine.
    proc, out = start_mission(tmp_path, sc_dict,
                              extra=["--on-loss", "restart", "--max-speed", "10"])
    try:
        log, plant_log = out / "mission.log", out / "plant.log"
        assert wait_for(lambda: log.exists() and "armed and started" in log.read_text(), 60.0,
                        0.2), "the mission did not start"
        time.sleep(1.0)
        pid = autopilot_pid(proc, 2, "restart")
        os.kill(pid, signal.SIGSTOP)  # hangs: the plant drops it after DEAD_AFTER wall s
        dropped = wait_for(lambda: _dropped_at(plant_log.read_text(), 2), 60.0, 0.2)
        assert dropped is not None, "the plant never dropped the hung vehicle"
        assert wait_for(lambda: _sim_time(out / "telemetry.tlog", 1) >= dropped + OUTAGE,
                        120.0, 0.5), "the survivor did not go on without the hung vehicle"
        os.kill(pid, signal.SIGKILL)
        out, sc, tracks = finish_mission(proc, out)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    mission_log = (out / "mission.log").read_text()
    for words in ("autopilot-2 exited unexpectedly (killed by SIGKILL)",
                  "restarting autopilot-2 (1 of 3", "vehicle 2 is back",
                  "vehicle 2: mission of 2 waypoints and", "vehicle 2 rejoined"):
        assert words in mission_log, words
    plant_log = (out / "plant.log").read_text()
    assert "vehicle 2 silent" in plant_log and "vehicle 2 answers again" in plant_log
    a1 = (out / "autopilot-1.log").read_text()
    assert a1.index("Neighbour 2 silent") < a1.rindex("Neighbour 2 live")
    restarted = (out / "autopilot-2.restart-1.log").read_text()
    assert "Mission accepted" in restarted and "Mission started (AUTO)" in restarted

    # Vehicle 2's HEARTBEATs: running, then (restarted) idle, then running again.
    states = []
    for msg in tlog_messages(out / "telemetry.tlog", {"HEARTBEAT"}):
        if msg.get_srcSystem() == 2:
            running = (msg.base_mode & ARMED_AUTO) == ARMED_AUTO
            if not states or states[-1] != running:
                states.append(running)
    assert states[-3:] == [True, False, True], states

    # It drifted while it was out, and the formation re-formed.
    ts, spread = formation_error(tracks)
    gap = np.flatnonzero(np.diff(tracks[2].t) > 1.0)[0]
    t_lost, t_back = tracks[2].t[gap], tracks[2].t[gap + 1]
    assert np.max(_window(ts, spread, t_lost)) > 10.0, "no drift: the fault did not bite"
    end = sc.duration
    # Re-forming takes about a minute of simulated time after the rejoin.
    assert t_back < end - 120.0, f"vehicle 2 rejoined at t = {t_back:.0f} s: too late to check"
    assert np.max(_window(ts, spread, end - 40.0)) < 0.5
    for j, tr in tracks.items():
        assert np.max(tr.e_norm[tr.t >= end - 40.0]) < 1.0, f"vehicle {j}"
        assert abs(along_speed(tr, end - 40.0, end) - U_D) < 0.02 * U_D, f"vehicle {j}"


def test_comms_blackout_keeps_lines_at_u_d_and_the_formation_reforms(tmp_path):
    t0, t1 = 5.0, 65.0
    sc_dict = {
        "name": "blackout", "duration": 130.0, "path": PATH, "speed": U_D,
        "control_rate": LEAN_RATE,
        "formation": {"links": [[1, 2, 4.0]]},
        "vehicles": [{"id": 1, "offset": [0, -8, 0], "start": {"along": 30.0, "u": 2.0}},
                     {"id": 2, "offset": [0, 8, 0], "start": {"u": 2.0}}],
        "comms": {"period": 0.5, "latency": 0.1, "blackout": [[t0, t1]]},
    }
    out, sc, tracks = run_mission(tmp_path, sc_dict)
    assert sc.comms.blackout == ((t0, t1),)
    timeout = sc.comms.timeout
    ts, spread = formation_error(tracks)
    # Before the blackout the coordination acts; during it (after the timeout) u_c = u_d
    # exactly and the along-track spread stays where it was; each keeps its line.
    frozen = _window(ts, spread, t0 + timeout + 3.0, t1)
    assert frozen.min() > 10.0 and frozen.max() - frozen.min() < 1.0, frozen
    for j, tr in tracks.items():
        quiet = (tr.t >= t0 + timeout + 0.1) & (tr.t < t1)
        assert np.all(tr.reported["u_c"][quiet] == U_D), f"vehicle {j}"
        assert abs(along_speed(tr, t0 + timeout + 3.0, t1) - U_D) < 0.02 * U_D
        assert np.max(tr.e_norm[(tr.t >= 30.0) & (tr.t < t1)]) < 1.0
        log = (out / f"autopilot-{j}.log").read_text()
        assert f"Neighbour {3 - j} silent" in log and log.count(f"Neighbour {3 - j} live") == 2
    blacked_out = {}
    for msg in tlog_messages(out / "telemetry.tlog", {"NAMED_VALUE_FLOAT"}):
        if msg.name == "lnk_blk":
            blacked_out[msg.get_srcSystem()] = msg.value
    assert all(blacked_out[j] >= (t1 - t0) / sc.comms.period - 2 for j in tracks), blacked_out
    # Afterwards it re-forms.
    assert np.max(_window(ts, spread, sc.duration - 25.0)) < 0.5
    assert tracks[1].reported["u_c"][-1] == pytest.approx(U_D, abs=0.01)

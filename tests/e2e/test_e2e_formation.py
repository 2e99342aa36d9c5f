"""End to end: formation coordination (3.51) over real Zenoh sessions between the real
autopilot processes, the plant in lockstep, figures measured from the tlog."""

from __future__ import annotations

import os
import signal
import time

import numpy as np
import pytest
import yaml

from gcs_tools.results.analysis import along_speed, formation_error, formation_speed
from tests.helpers.e2e import (
    LEAN_RATE,
    SCENARIOS,
    autopilot_pid,
    finish_mission,
    run_mission,
    start_mission,
)
from tests.helpers.faults import tlog_messages

pytestmark = pytest.mark.e2e


def _window(ts: np.ndarray, values: np.ndarray, t0: float) -> np.ndarray:
    sel = values[ts >= t0]
    assert len(sel) > 0, f"no samples after t={t0}"
    return sel


def _link_totals(out) -> dict[str, float]:
    """Sum of the last lnk_* NAMED_VALUE_FLOAT of every vehicle (from the tlog)."""
    last: dict[tuple[int, str], float] = {}
    for msg in tlog_messages(out / "telemetry.tlog", {"NAMED_VALUE_FLOAT"}):
        if msg.name.startswith("lnk_"):
            last[(msg.get_srcSystem(), msg.name)] = msg.value
    totals: dict[str, float] = {}
    for (_, name), v in last.items():
        totals[name] = totals.get(name, 0.0) + v
    return totals


@pytest.mark.xdist_group("paper_run")
def test_paper_formation_fig_3_4(paper_run):
    """The paper's scenario (150 s, tests/conftest.py), perfect link: every |e| < 1 m and the
    along-track formation error < 0.5 m by 120 s, every x-velocity within 0.02 m/s of u_d at
    the end; each vehicle on its own (D_y, D_z) line."""
    sc, tracks = paper_run.scenario, paper_run.tracks
    assert sc.duration == 150.0 and tracks[1].t[-1] >= 149.0
    for v in sc.vehicles:
        tr = tracks[v.id]
        late = tr.t >= 120.0
        assert np.max(tr.e_norm[late]) < 1.0, f"vehicle {v.id}"
        assert np.mean(tr.pos[late, 1]) == pytest.approx(v.offset[1], abs=0.5)
        assert np.mean(tr.pos[late, 2]) == pytest.approx(50.0 + v.offset[2], abs=0.5)
        assert abs(tr.vel[-1, 0] - sc.speed) < 0.02, f"vehicle {v.id} x-velocity"
    ts, spread = formation_error(tracks)
    assert spread[0] == pytest.approx(20.0, abs=0.1)  # D_x = 0, 20, 20 from a common start
    assert np.max(_window(ts, spread, 120.0)) < 0.5


def test_lossy_acoustic_link(tmp_path):
    """lossy-acoustic.yaml (period 1 s, latency 0.5 s, Bernoulli 30 %) at LEAN_RATE (the link,
    not the rate, is under test): formation speed over the last 60 s within 2 % of u_d and
    formation error < 0.5 m; about 30 % of packets lost."""
    data = yaml.safe_load((SCENARIOS / "lossy-acoustic.yaml").read_text())
    data["control_rate"] = LEAN_RATE
    out, sc, tracks = run_mission(tmp_path, data, extra=["--duration", "150"])  # settled by 50 s
    end = sc.duration
    assert abs(formation_speed(tracks, end - 60, end) - sc.speed) < 0.02 * sc.speed
    ts, spread = formation_error(tracks)
    assert np.max(_window(ts, spread, end - 60)) < 0.5
    link = _link_totals(out)
    lost_rate = link["lnk_lost"] / (link["lnk_lost"] + link["lnk_rx"])
    assert 0.25 < lost_rate < 0.35


def _scenario(name: str, n: int, links, comms: dict, duration: float = 120.0) -> dict:
    """Vehicles 12 m apart abreast (10 m steps along), 20-35 m off their lines at 0.5 m/s:
    in the in-process loop every such run has |e| < 1 m and the along-track spread
    < 0.5 m for good within 50 s (the ring and the line graph of the tests below: by 44 and
    46 s), so ``duration`` leaves a settled last minute to check.
    The loop runs at LEAN_RATE (tests.helpers.e2e, 50 Hz): these tests are about the graph,
    the link and the losses, not the control rate."""
    starts = [(20.0, 20.0), (-25.0, -25.0), (20.0, 20.0), (-15.0, 10.0), (10.0, -15.0)]
    return {
        "name": name,
        "duration": duration,
        "control_rate": LEAN_RATE,
        "path": [[0.0, 0.0, 40.0], [0.0, 3000.0, 40.0]],  # due east
        "speed": 2.0,
        "formation": {"links": links},
        "vehicles": [
            {"id": j + 1, "offset": [10.0 * (j % 3), 12.0 * (j - n // 2), 0.0],
             "start": {"cross_track": list(starts[j]), "u": 0.5}}
            for j in range(n)
        ],
        "comms": comms,
    }


def _assert_formation(sc, tracks, t_check: float = 60.0) -> None:
    end = sc.duration
    for v in sc.vehicles:
        tr = tracks[v.id]
        assert np.max(tr.e_norm[tr.t >= end - t_check]) < 1.0, f"vehicle {v.id}"
    assert abs(formation_speed(tracks, end - 60, end) - sc.speed) < 0.02 * sc.speed
    ts, spread = formation_error(tracks)
    assert np.max(_window(ts, spread, end - t_check)) < 0.5


def test_bursty_gilbert_elliott_link_five_vehicles_ring(tmp_path):
    """Five vehicles on a ring graph over a bursty (Gilbert-Elliott) link with a 2 s TDMA
    period and range-dependent latency."""
    links = [[1, 2, 2.0], [2, 3, 2.0], [3, 4, 2.0], [4, 5, 2.0], [5, 1, 2.0]]
    comms = {"period": 2.0, "latency": "range", "airtime": 0.3,
             "loss": {"model": "gilbert-elliott", "p_gb": 0.1, "p_bg": 0.3, "loss_good": 0.05,
                      "loss_bad": 0.9},
             "seed": 3}
    out, sc, tracks = run_mission(tmp_path, _scenario("ge-ring", 5, links, comms, 120.0))
    _assert_formation(sc, tracks)
    link = _link_totals(out)
    # The chain's stationary loss: pi_B = p_gb / (p_gb + p_bg) = 0.25 in the bad state, so
    # 0.75 * 0.05 + 0.25 * 0.9 = 0.2625. About 600 packets over ten links, with the state's
    # lag-one correlation 1 - p_gb - p_bg = 0.6, give a standard deviation of about 0.03.
    ge = comms["loss"]
    pi_bad = ge["p_gb"] / (ge["p_gb"] + ge["p_bg"])
    expected = (1.0 - pi_bad) * ge["loss_good"] + pi_bad * ge["loss_bad"]
    observed = link["lnk_lost"] / (link["lnk_lost"] + link["lnk_rx"])
    assert abs(observed - expected) < 0.1, (observed, expected)


def test_line_graph_not_complete(tmp_path):
    """A line graph 1-2-3 (vehicle 1 never hears vehicle 3) with 20 % loss."""
    comms = {"period": 0.5, "latency": 0.2, "loss": {"model": "bernoulli", "p": 0.2}, "seed": 5}
    out, sc, tracks = run_mission(tmp_path,
                                  _scenario("line", 3, [[1, 2, 4.0], [2, 3, 4.0]], comms))
    _assert_formation(sc, tracks)


def test_killed_vehicle_others_keep_lines_and_speed(tmp_path):
    """Vehicle 3's autopilot is SIGKILLed mid-run: the plant drops it from the lockstep, the
    others drop it from their sums after the timeout and keep their lines and u_d."""
    sc_dict = _scenario("kill", 3, [[1, 2, 4.0], [1, 3, 4.0], [2, 3, 4.0]],
                        {"period": 0.5, "latency": 0.1}, 180.0)
    proc, out = start_mission(tmp_path, sc_dict, extra=["--on-loss", "continue"])
    try:
        # The autopilot logs its link statistics every 30 s of simulated time: kill it
        # right after the t=60 line, whatever the speed of the machine.
        log = out / "autopilot-3.log"
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:
            if log.exists() and "link stats t=60.0" in log.read_text():
                break
            if proc.poll() is not None:
                pytest.fail("mission ended before the kill")
            time.sleep(0.05)
        else:
            pytest.fail("vehicle 3 never reached t=60 s")
        pid = autopilot_pid(proc, 3, "kill")
        os.kill(pid, signal.SIGKILL)
        out, sc, tracks = finish_mission(proc, out)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    plant_log = (out / "plant.log").read_text()
    assert "vehicle 3 silent" in plant_log
    dead_at = tracks[3].t[-1]
    assert dead_at < sc.duration - 100, "vehicle 3 was killed too late for the check"
    survivors = {j: tracks[j] for j in (1, 2)}
    end = sc.duration
    for j, tr in survivors.items():
        assert np.max(tr.e_norm[tr.t >= end - 60]) < 1.0, f"vehicle {j}"
        assert abs(along_speed(tr, end - 60, end) - sc.speed) < 0.02 * sc.speed
    ts, spread = formation_error(survivors)
    assert np.max(_window(ts, spread, end - 60)) < 0.5
    a1 = (out / "autopilot-1.log").read_text()
    assert "Neighbour 3 silent" in a1
    mission_log = (out / "mission.log").read_text()
    assert "autopilot-3" in mission_log  # mission.py reported the loss

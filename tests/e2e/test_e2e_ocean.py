"""End to end: integral LOS in a cross current, and a formation turning a corner on
turn arcs, with the real plant, autopilot and mission.py processes. Every figure comes from the
run's tlog and scenario (summary.json, gcs_tools.results: analysis, corner_figures). Both
loops run at tests.helpers.e2e.LEAN_RATE (50 Hz): the current and the corner are under test,
not the rate."""

from __future__ import annotations

import json

import numpy as np
import pytest

from tests.helpers.e2e import LEAN_RATE, run_mission

pytestmark = pytest.mark.e2e

ABREAST = [  # three vehicles abreast at +-12 m, starting on their lines
    {"id": 1, "offset": [0.0, -12.0, 0.0], "start": {"u": 1.5}},
    {"id": 2, "offset": [0.0, 0.0, 0.0], "start": {"u": 1.5}},
    {"id": 3, "offset": [0.0, 12.0, 0.0], "start": {"u": 1.5}},
]


def test_ilos_holds_the_lines_in_a_cross_current_and_learns_it(tmp_path):
    """0.3 m/s across the line: plain LOS would crab ~3 m downstream (tests/test_ilos.py);
    ILOS ends on the line and the vehicles' estimate of the current is the plant's."""
    scenario = {
        "name": "ilos-cross-current",
        "duration": 130,  # in-process: every |e_y| < 0.5 m from 90 s, < 0.3 m from 101 s
        "control_rate": LEAN_RATE,
        "path": [[0.0, 0.0, 30.0], [2000.0, 0.0, 30.0]],
        "speed": 1.5,
        "formation": {"a": 0.5},
        "controller": {"guidance": "ilos"},
        "vehicles": ABREAST,
        "comms": {"loss": {"model": "bernoulli", "p": 0.1}, "seed": 3},
        "ocean": {"current": [0.0, 0.3, 0.0]},
    }
    out, sc, tracks = run_mission(tmp_path, scenario)
    summary = json.loads((out / "summary.json").read_text())
    for j, tr in tracks.items():
        late = tr.t > 110.0
        assert np.max(np.abs(tr.e_y[late])) < 0.5, j
        v = summary["vehicles"][str(j)]
        assert v["final_cross_track_m"] < 0.3, (j, v)
        est = v["final_current_estimate_ned_m_s"]
        assert est == pytest.approx([0.0, 0.3, 0.0], abs=0.03), (j, est)
        assert np.isfinite(tr.reported["cur_e"][late]).all()
    assert summary["formation"]["final_error_m"] < 0.5
    header = (out / "telemetry.csv").read_text().splitlines()[0].split(",")
    assert {"cur_n_m_s", "cur_e_m_s", "cur_d_m_s", "ilos_y_m", "e_y_m"} <= set(header)


def test_formation_turns_a_corner_as_one_body(tmp_path):
    """A 90-degree corner with arcs of R = 45 m in a 0.3 m/s current, 10 % loss: through the turn
    every distance stays within 3 m of its design and no two vehicles get closer than half of
    it; after the turn the vehicles are back on their lines."""
    scenario = {
        "name": "turn-e2e",
        "duration": 220,  # in-process, the last vehicle is within 0.5 m of its line by 175 s
        "control_rate": LEAN_RATE,
        "path": [[0.0, 0.0, 30.0], [160.0, 0.0, 30.0], [160.0, 400.0, 30.0]],
        "speed": 1.5,
        "turn_radius": 45.0,
        "formation": {"a": 0.5},
        "controller": {"guidance": "ilos"},
        "vehicles": ABREAST,
        "comms": {"period": 0.5, "loss": {"model": "bernoulli", "p": 0.1}, "seed": 7},
        "ocean": {"current": [0.0, 0.3, 0.0]},
    }
    out, sc, tracks = run_mission(tmp_path, scenario)
    summary = json.loads((out / "summary.json").read_text())
    turns = summary["turns"]
    assert turns["corners"] == 1 and turns["samples"] > 100
    assert turns["max_distance_deviation_m"] < 3.0, turns
    assert turns["min_separation_ratio"] > 0.5, turns
    for j, tr in tracks.items():
        assert tr.k[-1] == 1, j  # on the second leg
        assert np.max(np.abs(tr.e_y[tr.t > 200.0])) < 0.5, j
    assert summary["formation"]["max_error_m"] < 3.0

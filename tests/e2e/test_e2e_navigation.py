"""End to end: the physics of dead reckoning with ``navigation: ins``, with the real
plant, autopilot and mission.py processes; every figure from the run folder (summary.json's
``navigation``, telemetry.csv's true_* / nav_err_* columns, both from the plant's truth.tlog).

500 m at 2 m/s instead of the closing note's 2 km (the errors scale with the distance: the
2 km figures are in docs/navigation.md), at tests.helpers.e2e.LEAN_RATE.
"""

from __future__ import annotations

import csv
import json
import math

import pytest

from tests.helpers.e2e import LEAN_RATE, run_mission

pytestmark = pytest.mark.e2e


def _line(name: str, sensors: dict) -> dict:
    return {
        "name": name, "duration": 250, "control_rate": LEAN_RATE,
        "path": [[0.0, 0.0, 20.0], [2000.0, 0.0, 20.0]], "speed": 2.0,
        "vehicles": [{"id": 1, "start": {"u": 2.0}}],
        "navigation": "ins", "seabed": {"depth": 60.0},
        "sensors": {"ahrs": {}, "dvl": {}, "depth": {}, **sensors},
    }


def _last_row(out) -> dict:
    with open(out / "telemetry.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    return rows[-1]


def test_heading_bias_drifts_across_the_line_by_distance_times_its_sine(tmp_path):
    """Only heading_bias_deg 0.3: the vehicle believes it is on its line while it goes
    0.3 deg off it: navigation error across the line d sin(0.3 deg), and its true track off
    the line by the same."""
    scenario = _line("nav-heading-bias", {"ahrs": {"heading_bias_deg": 0.3}})
    out, _, _ = run_mission(tmp_path, scenario)
    v = json.loads((out / "summary.json").read_text())["vehicles"]["1"]
    nav = v["navigation"]
    d = nav["distance_travelled_m"]
    assert d == pytest.approx(500.0, rel=0.02)
    expected = d * math.sin(math.radians(0.3))  # 2.6 m
    assert nav["final_cross_track_error_m"] == pytest.approx(expected, rel=0.05), nav
    assert abs(v["final_e_y_m"]) == pytest.approx(expected, rel=0.05), v  # the true track
    assert v["believed"]["final_cross_track_m"] < 0.05 * expected  # it thinks it is on it
    assert abs(nav["final_along_track_error_m"]) < 0.05 * expected
    row = _last_row(out)
    assert float(row["nav_err_e_m"]) == pytest.approx(expected, rel=0.05)  # east of its belief
    assert float(row["east_m"]) - float(row["true_east_m"]) == pytest.approx(
        float(row["nav_err_e_m"]), abs=1e-3)


def test_dvl_scale_error_drifts_along_the_line_by_its_fraction_of_distance(tmp_path):
    """Only dvl.scale_error 0.005: the vehicle overestimates its distance by 0.5 %."""
    out, _, _ = run_mission(tmp_path, _line("nav-dvl-scale", {"dvl": {"scale_error": 0.005}}))
    v = json.loads((out / "summary.json").read_text())["vehicles"]["1"]
    nav = v["navigation"]
    expected = 0.005 * nav["distance_travelled_m"]  # 2.5 m
    assert nav["final_along_track_error_m"] == pytest.approx(expected, rel=0.05), nav
    assert abs(nav["final_cross_track_error_m"]) < 0.05 * expected
    assert nav["drift_percent_dt"] == pytest.approx(0.5, rel=0.05)

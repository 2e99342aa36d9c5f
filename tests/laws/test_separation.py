"""Safety: the planned separation the loader checks (scenario.separation), the note on a
sharp-corner fallback (scenario.turns.sharp_corner_note), the plant's watch of the true
separation (plant_sim.separation), its STATUSTEXT texts (comms.safety_text) and summary.json's
``safety`` from them (gcs_tools.results.safety_report)."""

from __future__ import annotations

import copy
import math
import subprocess
import sys
from typing import Any

import numpy as np
import pytest
import yaml

from comms.config import ConfigError
from comms.safety_text import SafetyText, parse
from gcs_tools.results.safety_report import (
    format_safety,
    safety_status,
    safety_summary,
    separation_alert,
)
from plant_sim.separation import HYSTERESIS, SeparationWatch
from scenario.loader import load_scenario, parse_scenario
from scenario.separation import closest_approach
from scenario.writer import write_scenario
from tests.helpers import ROOT

# A V formation that came within 0.4 m: 4 vehicles, two corners, the paper's speed 2 and
# formation.a 1, so u_d + a = u_max and no turn arc is admissible (the default turn radius
# falls back to 0).
V_FORMATION: dict[str, Any] = {
    "path": [[0.0, 0.0, 30.0], [500.0, 0.0, 30.0], [500.0, 500.0, 30.0], [1000.0, 500.0, 30.0]],
    "speed": 2.0,
    "formation": {"a": 1.0},
    "vehicles": [
        {"id": 1, "offset": [0.0, 0.0, 0.0]},
        {"id": 2, "offset": [-10.0, -10.0, 0.0]},
        {"id": 3, "offset": [-10.0, 10.0, 0.0]},
        {"id": 4, "offset": [-20.0, -20.0, 0.0]},
    ],
}
LINE = [[0.0, 0.0, 50.0], [3000.0, 0.0, 50.0]]


def _refused(data: dict[str, Any]) -> ConfigError:
    with pytest.raises(ConfigError) as e:
        parse_scenario(data)
    return e.value


# ---- the loader ---------------------------------------------------------------------------


def test_the_issues_v_formation_with_two_sharp_corners_is_refused() -> None:
    """Before: accepted with turn_radius 0 and no message; the run came within 0.4 m."""
    e = _refused(V_FORMATION)
    text = str(e)
    assert e.key == "vehicles[1].offset"
    assert "vehicles[0].offset" in text and "0.00 m at the sharp corner of waypoint 2" in text
    assert "safety.min_separation 5 m" in text
    # ... and it says why the turns are sharp, and what would give arcs
    assert "no arc radius is admissible" in text and "controller.u_max" in text
    assert "formation.a: 0.5 needs turn_radius >= 100.0 m" in text


def test_the_v_formation_is_accepted_on_arcs() -> None:
    """With room in the speed envelope the default radius gives arcs; on concentric arcs the
    planned distances stay near the designed ones (14.1 m; the chord between two vehicles at
    different radii and along-track offsets is a little shorter on an arc)."""
    data = copy.deepcopy(V_FORMATION)
    data["controller"] = {"u_max": 3.5}
    sc = parse_scenario(data)
    assert sc.turn_radius > 0.0 and not sc.notes
    near = closest_approach(sc.path, sc.turn_radius, [v.offset for v in sc.vehicles], 20.0)
    assert near is not None and 0.9 * math.hypot(10, 10) < near.distance < math.hypot(10, 10)
    assert near.where.startswith("on the turn arc")


def test_duplicate_offsets_are_refused() -> None:
    """Before: two vehicles given the same offset ran the mission 0-7 cm apart, 'completed'."""
    data = {"path": LINE, "speed": 2.0, "vehicles": [
        {"id": 1, "offset": [0.0, 10.0, 0.0]}, {"id": 2, "offset": [20.0, -10.0, 0.0]},
        {"id": 3, "offset": [0.0, 10.0, 0.0]}]}
    e = _refused(data)
    assert e.key == "vehicles[2].offset"
    assert "vehicles[2].offset equals vehicles[0].offset" in str(e)
    assert "move vehicles[0].offset and vehicles[2].offset apart" in str(e)


def test_too_close_offsets_are_refused_and_the_limit_is_a_key() -> None:
    data = {"path": LINE, "speed": 2.0, "vehicles": [
        {"id": 1, "offset": [0.0, -2.0, 0.0]}, {"id": 2, "offset": [0.0, 2.0, 0.0]}]}
    e = _refused(data)
    assert "come within 4.00 m on a straight line" in str(e)
    assert parse_scenario({**data, "safety": {"min_separation": 3.9}}).min_separation == 3.9
    for bad, words in ((-1, ">= 0"), ("x", "number")):
        e = _refused({**data, "safety": {"min_separation": bad}})
        assert e.key == "safety.min_separation" and words in str(e)
    assert _refused({**data, "safety": {"min_sep": 3}}).key == "safety.min_sep"


def test_the_paper_scenario_and_the_shipped_ones_still_load() -> None:
    for f in sorted((ROOT / "scenarios").glob("*.yaml")):
        sc = load_scenario(f)
        assert sc.min_separation == 5.0, f


# ---- the planned paths --------------------------------------------------------------------


def test_closest_approach_on_lines_is_the_offset_distance() -> None:
    near = closest_approach(LINE, 0.0, [(0, 10, 0), (20, -10, 0), (20, 0, 0)], 20.0)
    assert near is not None and near.pair == (1, 2) and near.distance == pytest.approx(10.0)


def test_offset_lines_crossing_at_a_sharp_corner_meet() -> None:
    """A 90-degree turn to starboard: a vehicle 10 m behind and 10 m to starboard of the
    leader switches lines (x_p >= L) at W_1 + 10 y_0, exactly where the leader is 10 m down
    its new line at the same s (module docstring): the planned paths meet."""
    path = [[0, 0, 30], [500, 0, 30], [500, 500, 30]]
    near = closest_approach(path, 0.0, [(0, 0, 0), (-10, 10, 0)], 20.0)
    assert near is not None and near.distance == pytest.approx(0.0, abs=0.3)
    assert near.where == "at the sharp corner of waypoint 1"
    # the mirror image (to port) passes this corner apart: the crossing is the inside's
    near = closest_approach(path, 0.0, [(0, 0, 0), (-10, -10, 0)], 20.0)
    assert near is not None and near.distance > 7.0


def test_abreast_on_concentric_arcs_keeps_the_offset() -> None:
    path = [[0, 0, 30], [500, 0, 30], [500, 500, 30]]
    near = closest_approach(path, 45.0, [(0, -12, 0), (0, 0, 0), (0, 12, 0)], 20.0)
    assert near is not None and near.distance == pytest.approx(12.0, abs=1e-6)
    sharp = closest_approach(path, 0.0, [(0, -12, 0), (0, 0, 0), (0, 12, 0)], 20.0)
    assert sharp is not None and sharp.distance < 12.0 * 0.75  # the corner squeezes them


# ---- the sharp-corner note ----------------------------------------------------------------


def _fallback() -> dict[str, Any]:
    data = copy.deepcopy(V_FORMATION)
    data["vehicles"] = [{"id": 1, "offset": [0.0, -12.0, 0.0]},
                        {"id": 2, "offset": [0.0, 12.0, 0.0]}]
    return data


def test_a_sharp_corner_fallback_is_said_in_the_resolved_scenario(tmp_path) -> None:
    sc = parse_scenario(_fallback())
    assert sc.turn_radius == 0.0
    (note,) = sc.notes
    assert note.startswith("turn_radius: 0 (sharp corners")
    assert "controller.u_max: 3.5 needs turn_radius >= 72.0 m" in note
    out = tmp_path / "scenario.yaml"
    write_scenario(sc, out)
    assert f"# note: {note}\n" in out.read_text()
    assert load_scenario(out) == sc  # the comment changes nothing; an explicit 0 has no note
    assert load_scenario(out).notes == ()
    # an explicit turn_radius: 0 is the user's choice, not a fallback
    assert parse_scenario({**_fallback(), "turn_radius": 0.0}).notes == ()


def test_a_sharp_corner_fallback_is_said_on_stderr(tmp_path) -> None:
    f = tmp_path / "s.yaml"
    f.write_text(yaml.safe_dump(_fallback()))
    r = subprocess.run([sys.executable, "-m", "scenario", str(f)], cwd=ROOT,
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    assert "note: turn_radius: 0 (sharp corners" in r.stderr
    assert "# note" not in r.stdout  # stdout stays the YAML alone


# ---- the plant's watch --------------------------------------------------------------------


def _approach(watch: SeparationWatch, d_of_t, t_end: float, dt: float = 0.01) -> list[SafetyText]:
    out = []
    for k in range(int(round(t_end / dt)) + 1):
        t = k * dt
        pos = np.array([[0.0, 0.0, 30.0], [d_of_t(t), 0.0, 30.0], [0.0, 100.0, 30.0]])
        out += watch.update(t, pos)
    return out + watch.finish(t_end)


def test_the_watch_reports_a_violation_its_collision_and_its_end() -> None:
    """Vehicle 2 comes straight at vehicle 1 and back: d(t) = |10 - 2t| + 1 (closest 1 m at
    t = 5 s): below the 5 m limit from t = 3 s (d = 5) to t = 7 s (+ hysteresis), and under the
    1.6 m hull from 4.7 s."""
    w = SeparationWatch([1, 2, 3], limit=5.0)
    rs = _approach(w, lambda t: abs(10.0 - 2.0 * t) + 1.0, 20.0)
    kinds = [r.kind for r in rs]
    assert kinds == ["start", "collision", "closest", "end"], rs
    start, collision, closest, end = rs
    assert start.pair == (1, 2) and start.t == pytest.approx(3.01) and start.distance < 5.0
    assert collision.distance < 1.6 and collision.t == pytest.approx(4.7, abs=0.011)
    assert closest.distance == pytest.approx(1.0) and closest.t == pytest.approx(5.0)
    assert end.t_end == pytest.approx(7.0 + HYSTERESIS / 2.0, abs=0.011)
    assert end.distance == pytest.approx(1.0) and end.t == pytest.approx(5.0)
    s = w.summary()
    assert s["min_separation_m"] == pytest.approx(1.0) and s["pair"] == [1, 2]
    assert s["t_s"] == pytest.approx(5.0) and s["collisions"] == 1
    assert len(s["violations"]) == 1 and s["violations"][0]["collision"] is True


def test_the_watch_is_quiet_when_apart_and_reports_the_closest_once() -> None:
    w = SeparationWatch([1, 2, 3], limit=5.0)
    rs = _approach(w, lambda t: 30.0 - t, 10.0)  # 30 m closing to 20 m, still falling at the end
    assert [r.kind for r in rs] == ["closest"]  # at the end only: no report per step
    assert rs[0].distance == pytest.approx(20.0) and w.summary()["violations"] == []


def test_a_formation_settling_onto_its_distance_is_told_once_and_agrees() -> None:
    """d = 10 + 5 exp(-t / 10) m: a new low every step, a new millimetre every second or so
    from t = 60 s (the paper's scenario told 11 "closest" reports so, before CLOSEST_DROP): one
    report when the lows slow down, one at the end with the run's value. The plant's summary
    names the time the 1 mm value was first reached, as the GCS's summary from the texts does."""
    w = SeparationWatch([1, 2, 3], limit=5.0)
    rs = _approach(w, lambda t: 10.0 + 5.0 * math.exp(-t / 10.0), 200.0, dt=0.05)
    closest = [r for r in rs if r.kind == "closest"]
    assert len(closest) == 2 and closest[-1].distance == pytest.approx(10.0, abs=1e-3)
    s = w.summary()
    assert (s["pair"], s["t_s"]) == (list(closest[-1].pair), round(closest[-1].t, 3))


def test_hovering_at_the_limit_is_one_violation() -> None:
    w = SeparationWatch([1, 2, 3], limit=5.0)
    rs = _approach(w, lambda t: 5.0 + 0.04 * math.sin(7.0 * t), 20.0)  # +-4 cm at the limit
    assert [r.kind for r in rs].count("start") == 1


def test_texts_fit_a_statustext_and_parse_back() -> None:
    for r in (SafetyText("start", (31, 32), 4.87, 99999.99, limit=5.0),
              SafetyText("collision", (31, 32), 1.21, 99999.99),
              SafetyText("end", (31, 32), 3.1, 99999.99, t_end=99999.99),
              SafetyText("closest", (31, 32), 999.99, 99999.99)):
        assert len(r.text().encode()) <= 50, r.text()
        assert parse(r.text()) == r
    assert parse("Clock held at t=0: waiting") is None and parse("Sep garbage") is None


# ---- the report ---------------------------------------------------------------------------


def _texts(*rs: SafetyText) -> list[tuple[float, int, int, str]]:
    """Each report as both vehicles of its pair relay it."""
    return [(0.0, j, 4, r.text()) for r in rs for j in r.pair]


def test_summary_from_the_relayed_texts(tmp_path) -> None:
    sc = parse_scenario({"path": LINE, "speed": 2.0, "vehicles": [
        {"id": 1, "offset": [0, -6, 0]}, {"id": 2, "offset": [0, 6, 0]}]})
    texts = _texts(SafetyText("start", (1, 2), 4.99, 7.08, limit=5.0),
                   SafetyText("collision", (1, 2), 1.59, 10.44),
                   SafetyText("closest", (1, 2), 0.97, 11.81),
                   SafetyText("end", (1, 2), 0.97, 11.81, t_end=19.07),
                   SafetyText("start", (1, 2), 4.9, 30.0, limit=5.0))  # open at the end
    s = safety_summary(texts, sc)
    assert s is not None
    assert (s["min_separation_m"], s["pair"], s["t_s"]) == (0.97, [1, 2], 11.81)
    assert s["violations"] == [
        {"pair": [1, 2], "start_s": 7.08, "end_s": 19.07, "min_m": 0.97, "t_min_s": 11.81,
         "collision": True},
        {"pair": [1, 2], "start_s": 30.0, "end_s": None, "min_m": 4.9, "t_min_s": 30.0,
         "collision": False}]
    assert s["collisions"] == 1
    assert safety_status("completed", s) == ("completed with 2 separation violations "
                                              "(1 collision)")
    assert safety_status("completed; lost mid-run: autopilot-2", s).endswith("; lost mid-run: "
                                                                              "autopilot-2")
    assert safety_status("interrupted during record", s) == "interrupted during record"
    assert "closest approach 0.97 m (vehicles 1-2 at t = 11.8 s)" in (format_safety(s) or "")
    none = safety_summary([(0.0, 1, 6, "Clock held at t=0")], sc)
    assert none is None and safety_status("completed", none) == "completed"
    assert separation_alert(text for _w, _j, _s, text in texts) == (
        "SEPARATION: 2 violations, 1 collision")
    assert separation_alert(["Sep closest 1-2 9.870 m t=1.00"]) == ""

"""Scenario loader: the reference file, defaults, round trip, and errors that name the key."""

from __future__ import annotations

import copy
import math
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from comms.config import ConfigError
from scenario.loader import load_scenario, parse_scenario
from scenario.model import Controller, Origin, Sensors, Start
from scenario.writer import dump_scenario, scenario_to_dict
from tests.helpers import ROOT as REPO

REFERENCE = REPO / "scenarios" / "paper-fig3.4.yaml"

MINIMAL: dict[str, Any] = {
    "path": [[0.0, 0.0, 50.0], [3000.0, 0.0, 50.0]],
    "speed": 2.0,
    "vehicles": [{"id": 1, "offset": [0.0, -10.0, 0.0]}, {"id": 2},
                 {"id": 3, "offset": [0.0, 10.0, 0.0]}],  # distinct: safety.min_separation
}


def test_reference_scenario_matches_the_paper() -> None:
    sc = load_scenario(REFERENCE)
    assert sc.name == "paper-fig3.4"
    assert sc.duration == 300.0 and sc.control_rate == 100.0 and sc.vehicle == "remus100"
    assert sc.path == ((0.0, 0.0, 50.0), (3000.0, 0.0, 50.0))
    assert sc.speed == 2.0
    # Section 3.6: offsets, initial cross-track errors and gains.
    assert [v.offset for v in sc.vehicles] == [
        (0.0, 10.0, 0.0),
        (20.0, -10.0, 0.0),
        (20.0, 0.0, 0.0),
    ]
    assert [v.start.cross_track for v in sc.vehicles] == [
        (20.0, 20.0),
        (-25.0, -25.0),
        (20.0, 20.0),
    ]
    assert sc.controller == Controller(10.0, 3.0, 50.0, 3.5, 50.0, 20.0, 0.5, 3.0)
    np.testing.assert_array_equal(
        sc.formation.gamma(sc.ids), [[0.0, 4.0, 4.0], [4.0, 0.0, 4.0], [4.0, 4.0, 0.0]]
    )
    assert sc.formation.weight(2, 3) == 4.0
    assert sc.origin == Origin(63.44, 10.40, 0.0)


@pytest.mark.parametrize("name", ["paper-fig3.4.yaml", "lossy-acoustic.yaml"])
def test_resolved_scenario_round_trips(name: str, tmp_path: Path) -> None:
    sc = load_scenario(REPO / "scenarios" / name)
    out = tmp_path / "resolved.yaml"
    out.write_text(dump_scenario(sc))
    again = load_scenario(out)
    assert again == sc
    # Resolved means complete: dumping again is a fixed point.
    assert scenario_to_dict(again) == scenario_to_dict(sc)


def test_minimal_scenario_gets_every_default(tmp_path: Path) -> None:
    f = tmp_path / "tiny run.yaml"
    f.write_text(yaml.safe_dump(MINIMAL))
    sc = load_scenario(f)
    assert sc.name == "tiny-run"  # the file stem, made safe for a folder / Zenoh key
    assert (sc.duration, sc.vehicle, sc.control_rate) == (300.0, "remus100", 100.0)
    assert sc.origin == Origin(63.44, 10.40, 0.0)
    assert sc.formation.a == 1.0
    assert sc.formation.links == ((1, 2, 4.0), (1, 3, 4.0), (2, 3, 4.0))
    assert sc.controller == Controller(10.0, 3.0, 50.0, 3.5, 50.0, 20.0, 0.5, 3.0)
    assert sc.vehicles[1].offset == (0.0, 0.0, 0.0)
    for v in sc.vehicles:
        assert v.start == Start(0.0, (0.0, 0.0), 0.5)
    assert sc.min_separation == 5.0
    assert sc.comms.period == 0.1 and sc.comms.loss.model == "none"
    assert sc.ocean_current == (0.0, 0.0, 0.0)
    assert sc.sensors == Sensors(False, 1)
    d = scenario_to_dict(sc)
    assert set(d) == {
        "name", "duration", "vehicle", "control_rate", "origin", "path", "speed", "formation",
        "controller", "vehicles", "comms", "ocean", "sensors", "autopilot", "turn_radius",
        "safety",
    }  # fmt: skip


def test_single_vehicle_needs_no_links() -> None:
    sc = parse_scenario({**MINIMAL, "vehicles": [{"id": 5}]}, "one.yaml")
    assert sc.formation.links == ()
    assert sc.ids == (5,)


def _with(path: str, value: Any) -> dict[str, Any]:
    """MINIMAL with ``a.b[2].c`` set to value (or removed for DELETE)."""
    data = copy.deepcopy(MINIMAL)
    parts: list[Any] = []
    for chunk in path.split("."):
        name, *idx = chunk.replace("]", "").split("[")
        parts.append(name)
        parts += [int(i) for i in idx]
    node: Any = data
    for p in parts[:-1]:
        if isinstance(p, str) and p not in node:
            node[p] = {}
        node = node[p]
    if value is DELETE:
        del node[parts[-1]]
    else:
        node[parts[-1]] = value
    return data


class _Delete:
    """Marks a key to delete; a stable repr keeps the test ids the same in every process
    (pytest-xdist workers must collect the same ids)."""

    def __repr__(self) -> str:
        return "DELETE"


DELETE = _Delete()
NAN = float("nan")

BAD: list[tuple[str, Any, str, str]] = [
    # (key to set, value, key the error must name, words in the problem)
    ("foo", 1, "foo", "unknown key"),
    ("controller.k_x", 1.0, "controller.k_x", "unknown key"),
    ("vehicles[0].colour", "red", "vehicles[0].colour", "unknown key"),
    ("speed", DELETE, "speed", "required"),
    ("vehicles", DELETE, "vehicles", "required"),
    ("speed", "fast", "speed", "expected a number"),
    ("speed", NAN, "speed", "finite"),
    ("duration", True, "duration", "expected a number"),
    ("duration", -5.0, "duration", "> 0"),
    ("duration", 0, "duration", "> 0"),
    ("control_rate", 5, "control_rate", ">= 10"),
    ("control_rate", 5000, "control_rate", "<= 1000"),
    ("vehicle", "hugin", "vehicle", "remus100"),
    ("name", "a/b", "name", "letters"),
    ("origin.lat", 95.0, "origin.lat", "<= 90"),
    ("origin.lon", -200.0, "origin.lon", ">= -180"),
    ("origin", [1, 2], "origin", "expected a mapping"),
    ("path", [[0.0, 0.0, 50.0]], "path", "at least 2 waypoints"),
    ("path", [[0, 0, 50], [0, 0, 50]], "path[1]", "zero-length"),
    ("path", [[0, 0, 0], [100, 0, 0], [100, 0, 50]], "path[2]", "vertical"),
    ("path", [[0, 0, 0], [100, 0]], "path[1]", "expected 3 numbers, got 2"),
    ("path", [[0, 0, 0], [100, NAN, 0]], "path[1][1]", "finite"),
    ("path", [[0, 0, 0], [3e5, 0, 0]], "path[1][0]", "MISSION_ITEM_INT"),
    ("path", "missing.waypoints", "path", "cannot read waypoint file"),
    ("path", 3, "path", "expected a list"),
    ("vehicles", [], "vehicles", "1..32"),
    ("vehicles[1].id", 1, "vehicles[1].id", "duplicate id 1"),
    ("vehicles[0].id", 0, "vehicles[0].id", "1..32"),
    ("vehicles[0].id", 33, "vehicles[0].id", "1..32"),
    ("vehicles[0].id", 1.0, "vehicles[0].id", "integer"),
    ("vehicles[0].id", DELETE, "vehicles[0].id", "required"),
    ("vehicles[2].start.cross_track", [1, 2, 3], "vehicles[2].start.cross_track",
     "expected 2 numbers, got 3"),
    ("vehicles[0].offset", [0, 1], "vehicles[0].offset", "expected 3 numbers"),
    ("vehicles[0].start.u", "slow", "vehicles[0].start.u", "number"),
    ("formation.a", 0.0, "formation.a", "> 0"),
    ("formation.links", [[1, 4, 4.0]], "formation.links[0][1]", "no vehicle with id 4"),
    ("formation.links", [[1, 1, 4.0]], "formation.links[0]", "itself"),
    ("formation.links", [[1, 2, -1.0]], "formation.links[0][2]", ">= 0"),
    ("formation.links", [[1, 2, NAN]], "formation.links[0][2]", "finite"),
    ("formation.links", [[1, 2]], "formation.links[0]", "[i, j, weight]"),
    ("formation.links", [[1, 2, 4.0], [2, 1, 3.0], [2, 3, 4.0]], "formation.links[1]",
     "asymmetric"),
    ("formation.links", [[1, 2, 4.0], [1, 2, 4.0], [2, 3, 4.0]], "formation.links[1]",
     "duplicate"),
    ("formation.links", [[1, 2, 4.0]], "formation.links", "disconnected"),
    ("formation.links", [[1, 2, 4.0], [2, 3, 0.0]], "formation.links", "{1, 2} and {3}"),
    ("formation.links", [], "formation.links", "disconnected"),
    ("speed", 2.5, "speed", "above U_max - a"),
    ("speed", 1.0, "speed", "below U_min + a"),
    ("controller.u_max", 0.4, "controller.u_max", "u_min < u_max"),
    ("controller.k_u", -1.0, "controller.k_u", "> 0"),
    ("comms.loss", {"model": "bernoulli", "p": 1.5}, "comms.loss.p", "[0, 1]"),
    ("comms.bandwidth", 1, "comms.bandwidth", "unknown key"),
    ("ocean.current", [1, 2], "ocean.current", "expected 3 numbers"),
    ("sensors.noise", "yes", "sensors.noise", "true or false"),
    ("sensors.seed", -1, "sensors.seed", "0.."),
]  # fmt: skip


@pytest.mark.parametrize(
    ("path", "value", "key", "words"), BAD, ids=[f"{b[0]}={b[1]!r}" for b in BAD]
)
def test_bad_input_names_the_key(path: str, value: Any, key: str, words: str) -> None:
    with pytest.raises(ConfigError) as info:
        parse_scenario(_with(path, value), "bad.yaml")
    assert info.value.key == key, str(info.value)
    assert words in info.value.problem, str(info.value)
    assert str(info.value).startswith(f"{key}: ")


def test_not_a_mapping() -> None:
    with pytest.raises(ConfigError, match="expected a mapping"):
        parse_scenario([1, 2, 3], "list.yaml")


def test_file_errors_are_config_errors(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="cannot read"):
        load_scenario(tmp_path / "missing.yaml")
    dup = tmp_path / "dup.yaml"
    dup.write_text("speed: 2.0\nspeed: 1.8\n")
    with pytest.raises(ConfigError) as info:
        load_scenario(dup)
    assert info.value.key == "speed" and "twice" in info.value.problem
    broken = tmp_path / "broken.yaml"
    broken.write_text("path: [1, 2\n")
    with pytest.raises(ConfigError, match="not valid YAML"):
        load_scenario(broken)
    empty = tmp_path / "empty.yaml"
    empty.write_text("# nothing\n")
    with pytest.raises(ConfigError, match="empty"):
        load_scenario(empty)


def test_yaml_nan_is_rejected(tmp_path: Path) -> None:
    f = tmp_path / "nan.yaml"
    f.write_text(yaml.safe_dump(MINIMAL).replace("speed: 2.0", "speed: .nan"))
    with pytest.raises(ConfigError) as info:
        load_scenario(f)
    assert info.value.key == "speed"
    assert math.isnan(yaml.safe_load(f.read_text())["speed"])


def test_cli_prints_resolved_or_exits_2(tmp_path: Path) -> None:
    ok = subprocess.run(
        [sys.executable, "-m", "scenario", str(REFERENCE)],
        capture_output=True, text=True, cwd=REPO, timeout=30,
    )  # fmt: skip
    assert ok.returncode == 0, ok.stderr
    assert parse_scenario(yaml.safe_load(ok.stdout), str(REFERENCE)) == load_scenario(REFERENCE)
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump(_with("vehicles[1].start.cross_track", [1, 2, 3])))
    res = subprocess.run(
        [sys.executable, "-m", "scenario", str(bad)],
        capture_output=True, text=True, cwd=REPO, timeout=30,
    )  # fmt: skip
    assert res.returncode == 2
    assert "vehicles[1].start.cross_track: expected 2 numbers, got 3" in res.stderr
    assert res.stdout == ""


# ---- path: FILE (QGC WPL 110) ------------------------------------------------------------

WPL = """QGC WPL 110
0\t1\t3\t16\t0\t0\t0\t0\t63.44\t10.40\t-30.0\t1
1\t0\t3\t16\t0\t0\t0\t0\t63.45\t10.41\t-30.0\t1
2\t0\t1\t16\t0\t0\t0\t0\t1500.0\t900.0\t35.0\t1
"""


def _waypoint_scenario(tmp_path: Path, text: str, name: str = "route.waypoints") -> Path:
    sub = tmp_path / "plans"
    sub.mkdir(exist_ok=True)
    (sub / name).write_text(text)
    sc = tmp_path / "sc.yaml"
    sc.write_text(yaml.safe_dump({**MINIMAL, "path": f"plans/{name}",
                                  "origin": {"lat": 63.44, "lon": 10.40}}))
    return sc


def test_path_from_a_qgc_waypoint_file(tmp_path: Path) -> None:
    """Relative to the scenario file; every line a waypoint (item 0 too); global items on the
    origin as the autopilot converts them (flat earth, WGS-84 radii), local ones as given;
    the resolved scenario holds the NED points and round-trips."""
    from comms.mission_item import MissionItem
    from geometry.geodesy import Origin as GeoOrigin

    sc = load_scenario(_waypoint_scenario(tmp_path, WPL))
    assert len(sc.path) == 3
    assert sc.path[0] == pytest.approx((0.0, 0.0, 30.0), abs=1e-9)
    # 0.01 deg of latitude is about 1115 m at 63.44 N; 0.01 deg of longitude about 499 m.
    assert sc.path[1][0] == pytest.approx(1114.7, abs=1.0)
    assert sc.path[1][1] == pytest.approx(499.1, abs=1.0)
    auto = MissionItem(1, 3, 16, 63.45, 10.41, -30.0).to_ned(GeoOrigin(63.44, 10.40))
    assert sc.path[1] == pytest.approx(auto, abs=1e-9)
    assert sc.path[2] == (1500.0, 900.0, 35.0)
    assert parse_scenario(scenario_to_dict(sc), "x.yaml") == sc


@pytest.mark.parametrize(("text", "words"), [
    ("QGC WPL 100\n", "line 1: expected 'QGC WPL 110'"),
    (WPL.replace("2\t0\t1\t16", "3\t0\t1\t16"), "line 4: index 3, expected 2"),
    (WPL.replace("1\t0\t3\t16", "1\t0\t3\t22"), "line 3: item 1: command 22 unsupported"),
    (WPL.replace("1\t0\t3\t16", "1\t0\t2\t16"), "line 3: item 1: frame 2 unsupported"),
    (WPL.replace("63.45", "93.45"), "line 3: item 1: x=93.45"),
    (WPL.replace("\t35.0\t1", "\tdeep\t1"), "line 4: z/altitude 'deep' is not a number"),
    (WPL.replace("\t35.0\t1", "\t1"), "line 4: expected 12 columns, got 11"),
    ("QGC WPL 110\n0\t1\t3\t16\t0\t0\t0\t0\t63.44\t10.40\t-30.0\t1\n", "at least 2 waypoints"),
])  # fmt: skip
def test_bad_waypoint_file_names_the_line(tmp_path: Path, text: str, words: str) -> None:
    with pytest.raises(ConfigError) as info:
        load_scenario(_waypoint_scenario(tmp_path, text))
    assert info.value.key == "path"
    assert words in info.value.problem, str(info.value)
    if "line" in words:
        assert "route.waypoints" in info.value.problem


def test_waypoint_text_round_trip() -> None:
    from geometry.geodesy import Origin as GeoOrigin
    from scenario.waypoints import format_wpl, from_ned, parse_wpl, to_ned

    origin = GeoOrigin(63.44, 10.40, 0.0)
    points = [(0.0, 0.0, 50.0), (3000.0, 0.0, 50.0), (3000.0, -250.5, 47.25)]
    items = parse_wpl(format_wpl(from_ned(points, origin)))
    assert [(i.index, i.frame, i.command) for i in items] == [(k, 3, 16) for k in range(3)]
    assert items[0].current == 1 and items[1].current == 0
    assert np.allclose(to_ned(items, origin), points, atol=2e-3)  # 1e-8 deg is about 1 mm
    local = parse_wpl(format_wpl(from_ned(points, origin, frame=1)))
    assert to_ned(local, origin) == points


def test_libyaml_and_the_python_parser_read_every_scenario_alike() -> None:
    """scenario.loader parses with libyaml where PyYAML has it (a tenth of the CPU) and falls
    back to the pure-Python parser for the words of an error: both must give the same data,
    refuse a key given twice on the same line, and a broken file must read as before."""
    from scenario import loader

    files = sorted((REPO / "scenarios").glob("*.yaml"))
    assert len(files) >= 10
    for path in files:
        text = path.read_text(encoding="utf-8")
        fast = yaml.load(text, Loader=loader._FastStrictLoader)
        assert fast == yaml.load(text, Loader=loader._StrictLoader), path.name
    for strict in (loader._FastStrictLoader, loader._StrictLoader):
        with pytest.raises(ConfigError, match=r"given twice \(line 3\)"):
            yaml.load("speed: 1\nvehicles: []\nspeed: 2\n", Loader=strict)
    broken = "speed: 1\n  vehicles: [\n"
    with pytest.raises(yaml.YAMLError) as python_words:
        yaml.load(broken, Loader=loader._StrictLoader)
    with pytest.raises(yaml.YAMLError) as ours:
        loader._load_strict(broken)
    assert str(ours.value) == str(python_words.value)

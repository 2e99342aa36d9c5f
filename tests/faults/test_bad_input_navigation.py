"""Bad input of the navigation sensors, the seabed and ``navigation: ins``, refused at load
with the key named; mission.py and the plant exit 2 and start nothing."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest
import yaml

from comms.config import ConfigError
from scenario.loader import parse_scenario
from scenario.writer import scenario_to_dict
from tests.helpers import ROOT

BASE: dict[str, Any] = {
    "path": [[0.0, 0.0, 20.0], [1000.0, 0.0, 20.0]],
    "speed": 2.0,
    "vehicles": [{"id": 1}],
}
INS = {"navigation": "ins", "seabed": {"depth": 60.0},
       "sensors": {"ahrs": {}, "dvl": {}, "depth": {}}}
BAD = [
    ("negative heading noise", {**INS, "sensors": {**INS["sensors"],
                                                   "ahrs": {"heading_noise_deg": -1}}},
     "sensors.ahrs.heading_noise_deg", ">= 0"),
    ("absurd heading bias", {"sensors": {"ahrs": {"heading_bias_deg": 45}}},
     "sensors.ahrs.heading_bias_deg", "<= 10"),
    ("negative DVL noise", {"seabed": {"depth": 60}, "sensors": {"dvl": {"noise_m_s": -0.1}}},
     "sensors.dvl.noise_m_s", ">= 0"),
    ("absurd DVL scale error", {"seabed": {"depth": 60}, "sensors": {"dvl": {"scale_error": 2}}},
     "sensors.dvl.scale_error", "<= 0.2"),
    ("zero DVL rate", {"seabed": {"depth": 60}, "sensors": {"dvl": {"rate_hz": 0}}},
     "sensors.dvl.rate_hz", "> 0"),
    ("DVL altitudes crossed", {"seabed": {"depth": 60},
                               "sensors": {"dvl": {"min_altitude": 30, "max_altitude": 30}}},
     "sensors.dvl.min_altitude", "must be below max_altitude"),
    ("DVL without a seabed", {"sensors": {"dvl": {}}}, "seabed.depth", "required by sensors.dvl"),
    ("seabed above the path", {"seabed": {"depth": 10}}, "seabed.depth", "at or below the seabed"),
    ("negative seabed", {"seabed": {"depth": -5}}, "seabed.depth", "> 0"),
    ("USBL station below the seabed", {"seabed": {"depth": 60},
                                       "sensors": {"usbl": {"station": [0, 0, 80]}}},
     "sensors.usbl.station", "below the seabed"),
    ("USBL without a station", {"sensors": {"usbl": {"period": 5}}}, "sensors.usbl.station",
     "required"),
    ("negative USBL period", {"sensors": {"usbl": {"station": [0, 0, 1], "period": -1}}},
     "sensors.usbl.period", "> 0"),
    ("negative GPS noise", {"sensors": {"gps": {"noise_m": -2}}}, "sensors.gps.noise_m", ">= 0"),
    ("absurd depth noise", {"sensors": {"depth": {"noise_m": 500}}}, "sensors.depth.noise_m",
     "<= 10"),
    ("unknown preset", {"sensors": {"preset": "military"}}, "sensors.preset",
     "navigation-grade, low-cost"),
    ("unknown navigation", {"navigation": "magic"}, "navigation", "expected one of ideal, ins"),
    ("ins without a DVL", {"navigation": "ins", "sensors": {"ahrs": {}, "depth": {}}},
     "navigation", "ins needs sensors.dvl"),
    ("ins without an AHRS", {"navigation": "ins", "seabed": {"depth": 60},
                             "sensors": {"dvl": {}, "depth": {}}},
     "navigation", "ins needs sensors.ahrs"),
    ("ins with the ideal solution's noise", {**INS, "sensors": {**INS["sensors"], "noise": True}},
     "sensors.noise", "navigation: ideal only"),
    ("unknown sensor key", {"sensors": {"ahrs": {"bias": 1}}}, "sensors.ahrs.bias", "unknown key"),
]


@pytest.mark.parametrize(("case", "change", "key", "words"), BAD, ids=[b[0] for b in BAD])
def test_bad_navigation_names_the_key(case: str, change: dict, key: str, words: str) -> None:
    with pytest.raises(ConfigError) as err:
        parse_scenario({**BASE, **change})
    assert err.value.key == key, (case, str(err.value))
    assert words in str(err.value), str(err.value)


def test_presets_fill_and_explicit_values_win_and_round_trip() -> None:
    sc = parse_scenario({**BASE, "navigation": "ins", "seabed": {"depth": 60},
                         "sensors": {"preset": "low-cost", "dvl": {"scale_error": 0.002},
                                     "usbl": {"station": [0, 0, 2]}}})
    s = sc.sensors
    assert s.ahrs is not None and s.ahrs.heading_bias_deg == 1.0  # from the preset
    assert s.dvl is not None and s.dvl.scale_error == 0.002 and s.dvl.noise_frac == 0.01
    assert s.usbl is not None and s.usbl.noise_frac == 0.01 and s.usbl.station == (0, 0, 2)
    assert parse_scenario(scenario_to_dict(sc)) == sc
    ideal = parse_scenario(BASE)
    assert ideal.navigation == "ideal" and ideal.sensors.dvl is None
    assert "navigation" not in scenario_to_dict(ideal)  # an ideal scenario writes what it wrote


@pytest.mark.parametrize("prog", ["mission", "plant"])
def test_programs_exit_2_and_start_nothing(tmp_path: Path, prog: str) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump({**BASE, "navigation": "ins", "sensors": {"ahrs": {}}}))
    out = tmp_path / "run"
    argv = ([str(ROOT / "gcs_tools" / "mission.py"), str(bad), "--out", str(out), "--ports",
             "auto"] if prog == "mission" else ["-m", "plant_sim", "--scenario", str(bad)])
    res = subprocess.run([sys.executable, *argv], capture_output=True, text=True, timeout=60,
                         cwd=ROOT)
    assert res.returncode == 2, res.stderr
    assert "navigation" in res.stderr and "ins needs sensors" in res.stderr
    assert "Traceback" not in res.stderr
    assert not out.exists()


def test_autopilot_refuses_a_file_without_what_ins_needs(tmp_path: Path) -> None:
    """The autopilot reads its navigation from --comms FILE: a file that asks for ins without a
    DVL is refused before anything starts (exit 2, the key named)."""
    bad = tmp_path / "fleet.yaml"
    bad.write_text(yaml.safe_dump({"vehicles": [{"id": 1}], "navigation": "ins",
                                   "sensors": {"ahrs": {}, "depth": {}}}))
    res = subprocess.run([sys.executable, "-m", "autopilot", "--sysid", "1", "--comms", str(bad)],
                         capture_output=True, text=True, timeout=60, cwd=ROOT)
    assert res.returncode == 2, res.stderr
    assert "ins needs sensors.dvl" in res.stderr and "Traceback" not in res.stderr

"""A lone vehicle must not be refused ``speed: 1.3`` because 1.3 < U_min + a = 3.50's band
bound, a condition of the formation's speed band (u_c = u_d - g(.) in [u_d - a, u_d + a]) that
a vehicle with no links does not use (g(0) = 0: u_c = u_d). The condition stays for
formations."""

from __future__ import annotations

import math

import pytest
import yaml

from comms.config import ConfigError
from laws.linkage import validate_speed
from scenario.loader import parse_scenario
from tests.helpers.e2e import SCENARIOS


def test_lone_vehicle_needs_only_the_envelope() -> None:
    validate_speed(1.3, 1.0, 0.5, 3.0, linked=False)
    validate_speed(0.5, 1.0, 0.5, 3.0, linked=False)  # closed bounds
    validate_speed(3.0, 1.0, 0.5, 3.0, linked=False)
    for u_d in (0.4, 3.1, math.nan):
        with pytest.raises(ValueError, match="u_d"):
            validate_speed(u_d, 1.0, 0.5, 3.0, linked=False)
    with pytest.raises(ValueError, match=r"below U_min \+ a = 0.5 \+ 1 = 1.5 m/s \(3.50\)"):
        validate_speed(1.3, 1.0, 0.5, 3.0)  # linked (the default): the band applies


def _scenario(n: int, speed: float) -> dict:
    data = yaml.safe_load((SCENARIOS / "paper-fig3.4.yaml").read_text())
    data["speed"] = speed
    data["vehicles"] = data["vehicles"][:n]
    data["formation"]["links"] = [[1, 2, 4.0]] if n == 2 else []
    return data


def test_loader_accepts_a_slow_lone_vehicle_and_still_refuses_a_slow_formation() -> None:
    sc = parse_scenario(_scenario(1, 1.3))
    assert sc.speed == 1.3 and len(sc.vehicles) == 1
    with pytest.raises(ConfigError, match=r"^speed: u_d = 1.3 m/s is below U_min \+ a"):
        parse_scenario(_scenario(2, 1.3))
    with pytest.raises(ConfigError, match=r"^speed: u_d = 0.3 m/s is outside the speed envelope"):
        parse_scenario(_scenario(1, 0.3))


@pytest.mark.e2e
def test_lone_vehicle_at_1_3_m_s_arms_and_runs(tmp_path) -> None:
    """The autopilot's arming check (and mission.py's upload) take the same view."""
    import json

    from tests.helpers.e2e import LEAN_RATE, run_mission

    data = {**_scenario(1, 1.3), "duration": 10.0, "control_rate": LEAN_RATE}
    out, _, tracks = run_mission(tmp_path, data)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "completed" and summary["u_d_m_s"] == 1.3
    assert tracks[1].t[-1] >= 9.8

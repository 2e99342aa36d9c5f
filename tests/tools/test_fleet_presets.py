"""gcs_tools.fleet for one's own ground station: the autopilots start with the
scenario's parameters (``--bare``: the defaults), ``--gcs-out`` makes them talk first to a
waiting station (QGroundControl's way), ``--duration`` and ``--help``; the autopilot's
``--param`` refuses a bad preset by name."""

from __future__ import annotations

import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml
from pymavlink.dialects.v20 import common as M

from gcs_tools.link.client import VehicleLink
from gcs_tools.run.fleet import Fleet
from scenario.loader import load_scenario
from scenario.parameters import vehicle_parameters
from tests.helpers import ROOT, first_heartbeat

pytestmark = pytest.mark.e2e
SCENARIO = {
    "duration": 30.0, "origin": {"lat": 63.44, "lon": 10.40},
    "path": [[0.0, 0.0, 20.0], [500.0, 0.0, 20.0]], "speed": 1.8,
    "formation": {"a": 0.3, "links": [[1, 2, 2.5]]},
    "vehicles": [{"id": 1, "offset": [0.0, 5.0, 0.0]}, {"id": 2, "offset": [10.0, -5.0, 1.0]}],
}  # fmt: skip


@pytest.mark.parametrize("bare", [False, True])
def test_fleet_presets_the_scenarios_parameters(tmp_path: Path, bare: bool) -> None:
    (tmp_path / "s.yaml").write_text(yaml.safe_dump(SCENARIO))
    sc = load_scenario(tmp_path / "s.yaml")
    qgc = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)  # a station that never sends
    qgc.bind(("127.0.0.1", 0))
    qgc.settimeout(0.2)
    try:
        with Fleet(tmp_path / "s.yaml", tmp_path / "fleet", ports="auto", bare=bare,
                   duration=12.0, gcs_out=("127.0.0.1", qgc.getsockname()[1])) as fleet:
            written = load_scenario(tmp_path / "fleet" / "scenario.yaml")
            assert written.duration == 12.0 and written.path == sc.path
            heard: set[int] = set()
            mav = M.MAVLink(None)
            deadline = time.monotonic() + 30.0
            while heard != {1, 2} and time.monotonic() < deadline:
                try:
                    data = qgc.recv(65535)
                except TimeoutError:
                    continue
                heard |= {m.get_srcSystem() for m in mav.parse_buffer(data) or ()
                          if m.get_type() == "HEARTBEAT"}
            assert heard == {1, 2}  # --gcs-out: the vehicles spoke first
            for j in sc.ids:
                with VehicleLink(j, *fleet.gcs[j]) as link:
                    first_heartbeat(link, 30.0)
                    for name, value in vehicle_parameters(sc, j):
                        want = 0.0 if bare and name.startswith("FORM_") and name not in (
                            "FORM_UD", "FORM_A") else value
                        if bare and name in ("FORM_UD", "FORM_A"):
                            continue  # the defaults, whatever they are
                        got = link.get_param(name)
                        assert got == pytest.approx(want, abs=1e-6), (j, name, bare)
    finally:
        qgc.close()


def test_fleet_help_explains_and_a_bad_preset_is_refused_by_name() -> None:
    out = subprocess.run([sys.executable, "-m", "gcs_tools.fleet", "--help"], cwd=ROOT,
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 0
    for words in ("--bare", "--duration", "--max-speed", "--realtime", "--gcs-out", "--bind",
                  "HEARTBEAT", "metres x 1e4", "MAV_AUTOPILOT_PX4", "14550", "--hold-timeout"):
        assert words in out.stdout, words
    bad = subprocess.run([sys.executable, "-m", "autopilot", "--sysid", "1", "--no-zenoh",
                          "--param", "FORM_UD=50"], cwd=ROOT, capture_output=True, text=True,
                         timeout=60)
    assert bad.returncode == 2 and "--param FORM_UD=50: FORM_UD" in bad.stderr, bad.stderr

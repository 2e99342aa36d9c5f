"""MAVProxy against a running autopilot: it connects, lists and sets parameters
(a refused value keeps the old one), loads a QGC WPL 110 waypoint file, reads it back
(``wp save``), arms and starts the mission with ``mode AUTO`` (the project's MAVProxy
module gcs_tools.mavproxy_auv; without it MAVProxy has no AUTO for a PX4 vehicle) and
``mode 4`` still works; the vehicle then follows the file's line at the FORM_UD MAVProxy set.
Every figure comes from MAVProxy's own tlog, read with pymavlink.

MAVProxy is installed with the other supported clients by ``make clients`` (MAVProxy 1.8.75
without its GUI dependencies, plus pyserial and defusedxml, which its console needs). Without it
the test is skipped, except in CI, where it fails (tests.helpers.clients). MAVProxy's fence
module is loaded too: the vehicle has no fence and must not make it say "fence breach". It
takes about 20 s.
"""

from __future__ import annotations

import os
import queue
import re
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from pymavlink import mavutil

from autopilot.params import PARAM_DEFS
from gcs_tools.run.fleet import Fleet
from geometry.geodesy import Origin
from geometry.path import Path as MissionPath
from geometry.path import cross_track_errors
from scenario.waypoints import format_wpl, from_ned, read_wpl, to_ned
from tests.helpers.clients import require

pytestmark = pytest.mark.e2e


@pytest.fixture(autouse=True)
def _mavproxy_installed() -> None:
    require("MAVProxy", "serial")
ORIGIN = Origin(63.44, 10.40)
# The file's line: north-east at 30 m, not the scenario's own path (north at 20 m).
LINE = [(0.0, 0.0, 30.0), (1000.0, 1000.0, 30.0)]
U_D = 1.7  # within (U_min + a, U_max - a) = (1.5, 2.0): (3.50)
MODULE = "gcs_tools.mavproxy_auv"  # MAVProxy's `module load NAME` imports NAME itself


class Mavproxy:
    """mavproxy.py driven through its stdin, its output read line by line."""

    def __init__(self, port: int, cwd: Path) -> None:
        env = {**os.environ, "PYTHONUNBUFFERED": "1"}
        script = Path(sys.executable).parent / "mavproxy.py"
        self.proc = subprocess.Popen(
            [sys.executable, str(script), f"--master=udpout:127.0.0.1:{port}",
             f"--state-basedir={cwd}", "--default-modules=param,wp,cmdlong,arm,mode,fence",
             f"--load-module={MODULE}"],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
            text=True, cwd=cwd, env=env)
        self.lines: queue.Queue[str] = queue.Queue()
        self.seen: list[str] = []
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self.lines.put(line.rstrip("\n"))

    def send(self, command: str) -> None:
        assert self.proc.stdin is not None
        self.proc.stdin.write(command + "\n")
        self.proc.stdin.flush()

    def expect(self, pattern: str, timeout: float = 20.0) -> re.Match[str]:
        """The first line from now on matching ``pattern``."""
        deadline = time.monotonic() + timeout
        while (left := deadline - time.monotonic()) > 0:
            try:
                line = self.lines.get(timeout=left)
            except queue.Empty:
                break
            self.seen.append(line)
            if m := re.search(pattern, line):
                return m
        pytest.fail(f"MAVProxy never printed {pattern!r}; it said:\n" + "\n".join(self.seen))

    def caught_up(self, message: str, t_sim: float, timeout: float = 120.0) -> None:
        """Wait until MAVProxy's newest ``message`` (``status MESSAGE``) is stamped at or after
        ``t_sim`` simulated s."""
        deadline = time.monotonic() + timeout
        last = -1.0
        while time.monotonic() < deadline:
            self.send(f"status {message}")
            last = int(self.expect(rf"{message} {{time_boot_ms : (\d+)").group(1)) / 1000.0
            if last >= t_sim:
                return
            time.sleep(1.0)
        pytest.fail(f"MAVProxy's newest {message} is from t = {last:g} s, not {t_sim:g} s")

    def param(self, name: str, timeout: float = 10.0) -> float:
        """``param show NAME``: the value in MAVProxy's table (the prompt may prefix it)."""
        self.send(f"param show {name}")
        return float(self.expect(rf"(?:^|> ){name}\s+(\S+)$", timeout).group(1))

    def wait_param(self, name: str, value: float, timeout: float = 10.0) -> float:
        """The value once MAVProxy's table holds ``value`` (a PARAM_SET is answered later)."""
        deadline = time.monotonic() + timeout
        while (got := self.param(name)) != pytest.approx(value) and time.monotonic() < deadline:
            time.sleep(0.3)
        return got

    def close(self) -> None:
        if self.proc.poll() is None:
            try:
                self.proc.communicate("exit\n", timeout=10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        time.sleep(0.2)  # the reader thread's last lines
        while not self.lines.empty():
            self.seen.append(self.lines.get_nowait())


def _positions(tlog: Path, sysid: int) -> tuple[np.ndarray, np.ndarray]:
    rows = {}
    log = mavutil.mavlink_connection(str(tlog))
    while (m := log.recv_match(type="LOCAL_POSITION_NED")) is not None:
        if m.get_srcSystem() == sysid:
            rows[m.time_boot_ms] = (m.x, m.y, m.z, m.vx, m.vy, m.vz)
    t = np.array(sorted(rows)) / 1000.0
    return t, np.array([rows[k] for k in sorted(rows)])


def test_mavproxy_parameters_waypoint_file_and_mission(tmp_path: Path) -> None:
    wp_file = tmp_path / "route.waypoints"
    wp_file.write_text(format_wpl(from_ned(LINE, ORIGIN)))
    scenario = tmp_path / "sc.yaml"
    duration = 90.0
    scenario.write_text(yaml.safe_dump({
        "duration": duration, "origin": {"lat": ORIGIN.lat, "lon": ORIGIN.lon},
        "path": [[0.0, 0.0, 20.0], [2000.0, 0.0, 20.0]], "speed": 2.0,
        "vehicles": [{"id": 1, "start": {"cross_track": [0.0, 0.0], "u": 0.5}}],
    }))  # fmt: skip
    # Paced at 5x real time: at full lockstep speed a loaded machine's MAVProxy (one Python
    # process decoding every message) fell behind and the kernel dropped the datagrams it had
    # no room for, the last 9 s of the run among them.
    with Fleet(scenario, tmp_path / "fleet", ports="auto", max_speed=5.0) as fleet:
        mp = Mavproxy(fleet.gcs[1][1], tmp_path)
        try:
            mp.expect(rf"Loaded module {MODULE}")  # --load-module: before MAVProxy's own mode
            mp.expect(r"Detected vehicle 1:1")
            count = int(mp.expect(r"Received (\d+) parameters").group(1))
            assert count == len(PARAM_DEFS)  # the whole parameter table
            mp.send("module list")  # the fence module is loaded, listening to SYS_STATUS
            mp.expect(r"fence: fence point management")
            assert mp.param("CTL_KPSI") == 3.5 and mp.param("FORM_UD") == 2.0
            mp.send(f"param set FORM_UD {U_D}")
            assert mp.wait_param("FORM_UD", U_D) == pytest.approx(U_D)
            mp.send("param set FORM_UD 50")  # outside (0, 10]: refused with the reason
            mp.expect(r"Param refused: FORM_UD: 50 outside \(0, 10\]")
            mp.expect(r"Failed to set FORM_UD to 50")  # MAVProxy saw the old value come back
            mp.send("param fetch FORM_UD")
            assert mp.wait_param("FORM_UD", U_D) == pytest.approx(U_D)

            mp.send(f"wp load {wp_file}")
            mp.expect(r"Got MISSION_ACK: TYPE_MISSION: ACCEPTED")
            mp.send(f"wp save {tmp_path / 'back.waypoints'}")
            mp.expect(r"Saved 2 waypoints to ")
            sent, back = read_wpl(wp_file), read_wpl(tmp_path / "back.waypoints")
            assert [(i.frame, i.command) for i in back] == [(i.frame, i.command) for i in sent]
            assert np.allclose(to_ned(back, ORIGIN), LINE, atol=0.02)  # 1e-7 deg: about 1 cm

            mp.send("mode AUTO")  # the module took `mode` over from MAVProxy's, loaded later
            mp.expect(r"DO_SET_MODE: DENIED")  # the vehicle's answer: not armed
            if not any("Mission start refused: not armed" in line for line in mp.seen):
                mp.expect(r"Mission start refused: not armed")  # the text came after the ack
            # Without the module MAVProxy has no AUTO for a PX4 vehicle (pymavlink's px4_map).
            mp.send("module unload auv")
            mp.expect(r"Unloaded module auv")
            mp.send("mode AUTO")
            mp.expect(r"Unknown mode AUTO")
            mp.send("mode MISSION")
            mp.expect(r"ERROR in command \['MISSION'\]")
            mp.send(f"module load {MODULE}")
            mp.expect(rf"Loaded module {MODULE}")
            mp.send("manual")  # typed alone, as `mode MANUAL`; disarmed: what it is already
            mp.expect(r"DO_SET_MODE: ACCEPTED")
            mp.send("arm throttle")
            mp.expect(r"COMPONENT_ARM_DISARM: ACCEPTED")
            mp.send("mode AUTO")  # the module's PX4 MISSION (main 4, sub 4): the start
            mp.expect(r"DO_SET_MODE: ACCEPTED")
            mp.expect(r"MISSION>")
            # MAVProxy's own `mode 4` (the standard base mode MAV_MODE_FLAG_AUTO_ENABLED, which
            # the vehicle takes as MISSION) still reaches it through the module
            mp.send("mode 4")
            mp.expect(r"DO_SET_MODE: ACCEPTED")
            mp.send("mode MISSION")  # by PX4's name too (MAVProxy's own fails inside pymavlink)
            mp.expect(r"DO_SET_MODE: ACCEPTED")
            assert fleet.plant is not None
            fleet.plant.popen.wait(timeout=120)  # lockstep: the plant exits at the duration
            fleet.check()
            # MAVProxy may still be working through the last seconds of telemetry: wait until
            # it has read the last one.
            mp.caught_up("LOCAL_POSITION_NED", duration - 2.0)
            time.sleep(1.0)  # its log writer's queue
        finally:
            mp.close()
    # No fence on the vehicle: SYS_STATUS says so (not present, no error), MAVProxy's fence
    # module, loaded above, reports no "fence breach".
    said = [line for line in mp.seen if re.search(r"fence (breach|present|enabled|OK)", line)]
    assert not said, said
    t, s = _positions(tmp_path / "mav.tlog", 1)
    assert t[-1] >= duration - 2.0
    path = MissionPath(LINE)
    errs = cross_track_errors(path, (0.0, 0.0, 0.0), s[:, :3])
    e = np.hypot([x.e_y for x in errs], [x.e_z for x in errs])
    assert e[0] == pytest.approx(10.0, abs=0.5)  # started on the scenario's path, 10 m above
    late = t >= duration - 20.0
    assert np.max(e[late]) < 0.5  # on the file's line
    along = s[late, 3:5] @ np.array([1.0, 1.0]) / np.sqrt(2.0)
    assert np.mean(along) == pytest.approx(U_D, abs=0.03)  # at the FORM_UD MAVProxy set

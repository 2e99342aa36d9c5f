"""What pymavlink's log tools print for a run's telemetry.tlog, as docs/run-folder.md states it
(they do not show the mission's own duration: mavflightmodes.py can print MISSION 0:01:11 for a
120 s mission and mavsummarize.py "2:60"). The tools run as a user runs them,
on the shared 150 s paper run; the expected figures come from the tlog's own stamps."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest
from pymavlink import mavutil

from gcs_tools.link.tlog import SIM_EPOCH
from tests.helpers import ROOT
from tests.helpers.e2e import PaperRun

pytestmark = pytest.mark.e2e
BIN = Path(sys.executable).parent
DOC = ROOT / "docs" / "run-folder.md"


def _tool(name: str, tlog: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, str(BIN / name), str(tlog)], capture_output=True,
                          text=True, timeout=120)


def pymavlink_mmss(seconds: float) -> str:
    """mavsummarize.py's own format: minutes rounded, not truncated (119.9 s -> "2:60")."""
    return f"{seconds / 60:3.0f}:{seconds % 60:02.0f}"


def _stamps(tlog: Path) -> tuple[float, float, float, float]:
    """Simulated s since SIM_EPOCH: (first and last stamp of a HEARTBEAT or GPS_RAW_INT, the
    types mavsummarize.py reads; the first HEARTBEAT with the
    AUTO flag from any vehicle (mavsummarize.py's start of autonomy), the first HEARTBEAT in
    MISSION mode of the vehicle pymavlink follows, the first one heard (mavflightmodes.py))."""
    log = mavutil.mavlink_connection(str(tlog))
    first = last = auto = mission = None
    followed = None
    while (m := log.recv_match()) is not None:
        t = m._timestamp - SIM_EPOCH
        if m.get_type() not in ("HEARTBEAT", "GPS_RAW_INT"):
            continue  # mavsummarize.py reads only these: its span is theirs
        first = t if first is None else first
        last = t
        if m.get_type() != "HEARTBEAT" or m.type == mavutil.mavlink.MAV_TYPE_GCS:
            continue
        if auto is None and m.base_mode & mavutil.mavlink.MAV_MODE_FLAG_AUTO_ENABLED:
            auto = t
        followed = followed or m.get_srcSystem()
        if mission is None and m.get_srcSystem() == followed and (
                (m.custom_mode >> 16) & 0xFF) == 4:
            mission = t
    assert None not in (first, last, auto, mission)
    return first, last, auto, mission  # type: ignore[return-value]


def test_pymavlink_tools_print_what_the_docs_say(paper_run: PaperRun) -> None:
    tlog = paper_run.out / "telemetry.tlog"
    first, last, auto, mission = _stamps(tlog)
    # HEARTBEAT goes out at 1 Hz of wall time: the last one comes up to a wall second (several
    # simulated seconds) before the end.
    assert first == 0.0 and paper_run.scenario.duration - 15.0 < last <= paper_run.scenario.duration
    summary = _tool("mavsummarize.py", tlog).stdout
    assert f"Total time (mm:ss): {pymavlink_mmss(last - first)}" in summary
    assert f"Autonomous time (mm:ss): {pymavlink_mmss(last - auto)}" in summary
    assert pymavlink_mmss(119.9) == "  2:60" and pymavlink_mmss(117.0) == "  2:57"
    run = _tool("mavflightmodes.py", tlog)
    starts = [int(s) for s in re.findall(r"MAV.flightmode=MISSION\s+\(MAV.timestamp=(\d+)",
                                         run.stdout)]
    assert starts and starts[0] == int(SIM_EPOCH + mission)  # the change: simulated time
    # HEARTBEAT is 1 Hz of wall time: the first one in MISSION mode comes while the clock is
    # still held at t = 0 or up to a wall second after the start, which is as many simulated
    # seconds as the run's real-time factor (about 30 here: 17.7 s was seen in CI). Half a
    # period more for a busy machine's late loop.
    assert 0.0 <= mission < 1.5 * paper_run.printed["wall"]["real_time_factor"]
    if mission == 0.0:  # the first mode lasted 0 s: pymavlink's script divides by zero
        assert run.returncode == 1 and "ZeroDivisionError" in run.stderr, run.stderr
    else:  # the last mode's time is an estimate (docs/run-folder.md)
        assert run.returncode == 0 and "MISSION" in run.stdout.split("Time per mode:")[1]
    text = DOC.read_text()
    for words in ("mavsummarize.py", "mavflightmodes.py", "mavflighttime.py", '"2:60"',
                  "extrapolat", "1 Hz of wall time", "ZeroDivisionError"):
        assert words in text, words

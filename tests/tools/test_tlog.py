"""Telemetry logs (gcs_tools.link.tlog): readable by pymavlink and mavlogdump, and the fast reader
agrees with mavutil."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink

from gcs_tools.link.tlog import TlogWriter

M = mavlink


def test_tlog_is_readable_by_pymavlink(tmp_path: Path) -> None:
    mav = M.MAVLink(None, srcSystem=3, srcComponent=1)
    msgs = [
        mav.heartbeat_encode(M.MAV_TYPE_SUBMARINE, M.MAV_AUTOPILOT_GENERIC, 0, 19, 3),
        mav.attitude_encode(1500, 0.1, -0.2, 0.3, 0.0, 0.0, 0.0),
        mav.statustext_encode(M.MAV_SEVERITY_INFO, b"Mission started"),
    ]
    t0 = 1_700_000_000.0
    path = tmp_path / "t.tlog"
    with TlogWriter(path) as tlog:
        for k, m in enumerate(msgs):
            frame = m.pack(mav)
            tlog.write(m if k != 1 else frame, timestamp=t0 + 0.5 * k)  # message or raw bytes
    data = path.read_bytes()
    assert int.from_bytes(data[:8], "big") == int(t0 * 1e6)
    assert data[8] == 0xFD  # MAVLink 2 frame follows the stamp
    conn = mavutil.mavlink_connection(str(path))
    got = []
    while (m := conn.recv_match()) is not None:
        got.append(m)
    assert [m.get_type() for m in got] == ["HEARTBEAT", "ATTITUDE", "STATUSTEXT"]
    assert [m._timestamp for m in got] == pytest.approx([t0, t0 + 0.5, t0 + 1.0])
    assert got[1].pitch == pytest.approx(-0.2) and got[1].get_srcSystem() == 3
    dump = subprocess.run(
        [sys.executable, str(Path(sys.executable).parent / "mavlogdump.py"), str(path)],
        capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert dump.returncode == 0, dump.stderr
    assert "ATTITUDE" in dump.stdout and "Mission started" in dump.stdout


def _frame(mav: Any, msg: Any) -> bytes:
    return bytes(msg.pack(mav))


def test_read_tlog_agrees_with_mavutil(tmp_path: Path) -> None:
    """The fast reader gives what mavutil gives; it also skips garbage between records
    (without losing the next record, as mavutil does) and stops at a truncated last one."""
    from gcs_tools.link.tlog import read_tlog

    mav = M.MAVLink(None, srcSystem=2, srcComponent=1)
    path = tmp_path / "t.tlog"
    expected = []

    def write(tlog: TlogWriter, k: int) -> None:
        tlog.write(_frame(mav, mav.local_position_ned_encode(k * 100, k, 2.0 * k, 50, 1, 0, 0)),
                   1e9 + k)
        tlog.write(_frame(mav, mav.named_value_float_encode(k * 100, b"u_c", 0.1 * k)), 1e9 + k)
        expected.extend([(1e9 + k, "LOCAL_POSITION_NED", k * 100),
                         (1e9 + k, "NAMED_VALUE_FLOAT", k * 100)])

    with TlogWriter(path) as tlog:
        for k in range(30):
            write(tlog, k)
    ref = mavutil.mavlink_connection(str(path))
    theirs = []
    while (m := ref.recv_match()) is not None:
        theirs.append((m._timestamp, m.get_type(), m.time_boot_ms))
    assert [(w, m.get_type(), m.time_boot_ms) for w, m in read_tlog(path)] == theirs == expected
    with TlogWriter(tmp_path / "more.tlog") as tlog:
        tlog.write(b"\x00\x01garbage\xfd", 1e9)
        for k in range(30, 40):
            write(tlog, k)
    with open(path, "ab") as f:
        f.write((tmp_path / "more.tlog").read_bytes())
        # A run killed while writing its last record.
        f.write(b"\x00" * 8 + _frame(mav, mav.attitude_encode(0, 0, 0, 0, 0, 0, 0))[:10])
    assert [(w, m.get_type(), m.time_boot_ms) for w, m in read_tlog(path)] == expected
    only = [m.get_type() for _, m in read_tlog(path, {M.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT})]
    assert only == ["NAMED_VALUE_FLOAT"] * 40

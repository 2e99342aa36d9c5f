"""tlogs stamped in simulated time: what pymavlink's tools read as the time is the
mission's, and the wall clock survives in the ground station's SYSTEM_TIME marks."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as M

from gcs_tools.link.tlog import SIM_EPOCH, TlogWriter, read_tlog, read_tlog_wall


def _frames(mav: M.MAVLink, t_ms: int) -> list[bytes]:
    return [bytes(mav.local_position_ned_encode(t_ms, 1.0, 2.0, 3.0, 0, 0, 0).pack(mav)),
            bytes(mav.heartbeat_encode(12, 12, 0, 0, 0).pack(mav))]


def test_stamps_are_simulated_time_and_marks_keep_the_wall(tmp_path: Path) -> None:
    path = tmp_path / "t.tlog"
    mav = M.MAVLink(None, 1, 1)
    wall0 = 1_800_000_000.0
    with TlogWriter(path, clock="sim") as tlog:
        tlog.write_frames(_frames(mav, 0), wall0)  # held at t = 0
        tlog.write_frames(_frames(mav, 0), wall0 + 2.0)
        for k in range(1, 601):  # 60 s simulated in 3 s of wall time (20x)
            tlog.write_frames(_frames(mav, 100 * k), wall0 + 2.0 + 0.005 * k)
    stamps = [(s - SIM_EPOCH, m.get_type()) for s, m in read_tlog(path)]
    assert stamps[0][0] == 0.0 and stamps[-1] == (pytest.approx(60.0), "HEARTBEAT")
    assert all(b >= a for (a, _), (b, _) in zip(stamps, stamps[1:], strict=False))
    rows = [(s - SIM_EPOCH, w, m) for s, w, m in read_tlog_wall(path)]
    assert "SYSTEM_TIME" not in {m.get_type() for *_, m in rows}
    last = rows[-1]
    assert last[0] == pytest.approx(60.0) and last[1] == pytest.approx(wall0 + 5.0, abs=0.011)
    first_moving = next(r for r in rows if r[0] > 0)
    assert first_moving[1] == pytest.approx(wall0 + 2.005, abs=0.011)
    # pymavlink's own reader takes the stamps as the time: the mission's 60 s.
    log = mavutil.mavlink_connection(str(path))
    times = []
    while (m := log.recv_match(type="LOCAL_POSITION_NED")) is not None:
        times.append(m._timestamp)
    assert times[-1] - times[0] == pytest.approx(60.0)
    summary = subprocess.run([sys.executable, str(Path(sys.executable).parent / "mavsummarize.py"),
                              str(path)], capture_output=True, text=True, timeout=60)
    assert "Total time (mm:ss):   1:00" in summary.stdout, summary.stdout


def test_wall_clock_tlogs_are_unchanged(tmp_path: Path) -> None:
    path = tmp_path / "w.tlog"
    mav = M.MAVLink(None, 1, 1)
    with TlogWriter(path) as tlog:
        tlog.write_frames(_frames(mav, 5000), 1234.5)
    assert [(s, m.get_type()) for s, m in read_tlog(path)] == [(1234.5, "LOCAL_POSITION_NED"),
                                                                (1234.5, "HEARTBEAT")]
    assert [w for _, w, _ in read_tlog_wall(path)] == [1234.5, 1234.5]
    with pytest.raises(ValueError, match="clock"):
        TlogWriter(tmp_path / "x.tlog", clock="gps")


def test_a_datagram_is_written_as_its_frames_are(tmp_path: Path) -> None:
    """TlogWriter.write_datagram (the ground station's receive path) writes the bytes
    write_frames writes for the same frames: stamps, marks and simulated time alike."""
    from comms.mavframe import frame_spans

    mav = M.MAVLink(None, 2, 1)
    wall0 = 1_800_000_000.0
    datagrams = []
    for k in range(50):  # zero fields at the end are cut (t = 0: a one-byte payload)
        msgs = [mav.named_value_float_encode(100 * k, b"u_c", 0.0),
                mav.nav_controller_output_encode(0, 0, 0, 0, 0, 0.1 * k, 0, 0),
                mav.local_position_ned_encode(100 * k + 50, 1.0, 2.0, 0, 0, 0, 0),
                mav.heartbeat_encode(12, 12, 0, 0, 0)]
        datagrams.append(b"".join(bytes(m.pack(mav)) for m in msgs))
    for clock in ("sim", "wall"):
        with TlogWriter(tmp_path / f"frames-{clock}.tlog", clock=clock) as a, \
                TlogWriter(tmp_path / f"datagram-{clock}.tlog", clock=clock) as b:
            for k, data in enumerate(datagrams):
                spans = frame_spans(data)
                assert spans is not None and len(spans) == 4
                a.write_frames([data[s:e] for s, e, _ in spans], wall0 + 0.004 * k)
                b.write_datagram(data, spans, wall0 + 0.004 * k)
        frames = (tmp_path / f"frames-{clock}.tlog").read_bytes()
        assert frames == (tmp_path / f"datagram-{clock}.tlog").read_bytes()
    last = [(s - SIM_EPOCH, m.get_type()) for s, m in read_tlog(tmp_path / "datagram-sim.tlog")]
    assert last[-1] == (pytest.approx(4.95), "HEARTBEAT")
    # A mark at most every 10 ms of wall time: at datagrams 0, 3, 6, ... (4 ms apart).
    assert sum(1 for _, t in last if t == "SYSTEM_TIME") == 17

"""gcs_tools.link.tlog.read_tlog_fields: the records read_tlog_wall gives, as field values."""

from __future__ import annotations

from pathlib import Path

import pytest
from pymavlink.dialects.v20 import common as M

from gcs_tools.link import tlog
from gcs_tools.link.tlog import TlogWriter, read_tlog_fields, read_tlog_wall

FIELDS = {
    M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: ("time_boot_ms", "x", "y", "z", "vx", "vy", "vz"),
    M.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT: ("time_boot_ms", "name", "value"),
    M.MAVLINK_MSG_ID_STATUSTEXT: ("severity", "text"),
    M.MAVLINK_MSG_ID_ATTITUDE: ("yaw", "time_boot_ms"),  # any order, any subset
}


def _mav(sysid: int, signed: bool = False) -> M.MAVLink:
    mav = M.MAVLink(None, srcSystem=sysid, srcComponent=1)
    if signed:
        mav.signing.secret_key = bytes(range(32))
        mav.signing.link_id = 1
        mav.signing.sign_outgoing = True
    return mav


def _write(path: Path) -> None:
    """A "sim" tlog (with its SYSTEM_TIME marks) of what the fast path takes and what it does
    not: trailing-zero cut payloads, another vehicle signed, MAVLink 1, a bad CRC, garbage
    between records, a message nobody asked for, and a truncated last record."""
    plain, signed = _mav(1), _mav(2, signed=True)
    wall0 = 1_800_000_000.0
    with TlogWriter(path, clock="sim") as writer:
        for k in range(40):
            t_ms, wall = 100 * k, wall0 + 0.02 * k
            frames = [plain.local_position_ned_encode(t_ms, 0.5 * k, 0.0, 50.0, 1.5, 0, 0),
                      plain.named_value_float_encode(t_ms, b"u_c", 0.0 if k % 3 else 1.25),
                      plain.named_value_float_encode(t_ms, b"form_err", -0.1 * k),
                      plain.attitude_encode(t_ms, 0.0, 0.1, 3.0 - 0.01 * k, 0, 0, 0),
                      plain.heartbeat_encode(12, 0, 0, 0, 0),
                      signed.local_position_ned_encode(t_ms, 1.0, 2.0, 3.0, 0, 0, 0),
                      signed.named_value_float_encode(t_ms, b"xi", 7.0 + k)]
            raw = [bytes(m.pack(m_mav)) for m, m_mav in zip(frames, [plain] * 5 + [signed] * 2,
                                                             strict=True)]
            if k % 10 == 3:
                raw.append(bytes(plain.statustext_encode(4, b"Neighbour 2 silent").pack(plain)))
            if k % 10 == 5:  # MAVLink 1
                raw.append(bytes(plain.named_value_float_encode(t_ms, b"v1", 2.0).pack(
                    plain, force_mavlink1=True)))
            if k % 10 == 7:  # a bad CRC: not a record anyone reads
                bad = bytearray(plain.local_position_ned_encode(t_ms, 9, 9, 9, 9, 9, 9)
                                .pack(plain))
                bad[-1] ^= 0xFF
                raw.append(bytes(bad))
            writer.write_frames(raw, wall)
            if k == 20:
                writer._file.write(b"\x00\x01garbage\xfd")
    with open(path, "ab") as f:  # a run killed while writing its last record
        f.write(b"\x00" * 8 + bytes(plain.attitude_encode(0, 0, 0, 0, 0, 0, 0).pack(plain))[:9])


def test_the_same_records_and_values_as_pymavlink(tmp_path: Path,
                                                  monkeypatch: pytest.MonkeyPatch) -> None:
    path = tmp_path / "t.tlog"
    _write(path)
    theirs = [(wall, m.get_srcSystem(), m.get_srcComponent(), m.get_msgId(),
               tuple(getattr(m, n) for n in FIELDS[m.get_msgId()]))
              for _, wall, m in read_tlog_wall(path, FIELDS)]
    pymavlink_decodes = []
    decode = tlog._decode
    monkeypatch.setattr(tlog, "_decode", lambda mav, frame: pymavlink_decodes.append(1)
                        or decode(mav, frame))
    ours = list(read_tlog_fields(path, FIELDS))
    assert ours == theirs
    # Only the signed, MAVLink 1 and bad frames (and candidates after the garbage) took
    # pymavlink's decoder: 80 + 4 + 4 of some 330 records.
    assert 88 <= len(pymavlink_decodes) <= 100
    kinds = {(sysid, mid) for _, sysid, _, mid, _ in ours}
    assert (2, M.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT) in kinds  # signed: through pymavlink
    assert ("v1", 2.0) in {v[1:] for *_, mid, v in ours
                           if mid == M.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT}  # MAVLink 1
    assert (4, "Neighbour 2 silent") in {v for *_, v in ours}
    assert sum(1 for *_, mid, _ in ours if mid == M.MAVLINK_MSG_ID_LOCAL_POSITION_NED) == 80
    walls = sorted({w for w, *_ in ours})
    assert walls[0] == pytest.approx(1_800_000_000.0) and len(walls) == 40  # the marks' walls


def test_marks_and_arrays_are_refused(tmp_path: Path) -> None:
    path = tmp_path / "t.tlog"
    _write(path)
    with pytest.raises(ValueError, match="SYSTEM_TIME"):
        list(read_tlog_fields(path, {M.MAVLINK_MSG_ID_SYSTEM_TIME: ("time_unix_usec",)}))
    with pytest.raises(ValueError, match="array"):
        list(read_tlog_fields(path, {M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION_COV: ("q",)}))

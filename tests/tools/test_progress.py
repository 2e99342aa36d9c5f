"""The live status line of a run (gcs_tools.run.progress): on a terminal and in a log."""

from __future__ import annotations

import io

from pymavlink.dialects.v20 import common as mavlink

M = mavlink


def test_status_line_on_a_terminal_and_in_a_log() -> None:
    from gcs_tools.run.progress import LiveState, StatusLine

    mav = M.MAVLink(None, srcSystem=1, srcComponent=1)
    wall = [0.0]
    state = LiveState([1, 2], clock=lambda: wall[0])

    def feed(sysid: int, t: float, e_y: float, xi: float) -> None:
        mav.srcSystem = sysid
        for name, value in (("e_y", e_y), ("e_z", 0.0), ("xi", xi)):
            frame = bytes(mav.named_value_float_encode(int(t * 1e3), name.encode(),
                                                       value).pack(mav))
            state.on_datagram(sysid, frame, [(0, len(frame), M.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT)])

    class Tty(io.StringIO):
        def isatty(self) -> bool:
            return True

    tty, log_file = Tty(), io.StringIO()
    lines = [StatusLine(state, 100.0, s, clock=lambda: wall[0]) for s in (tty, log_file)]
    assert [sl.tty for sl in lines] == [True, False]
    for k in range(201):  # 20 s of wall, 0.5 sim s per 0.1 wall s: x5
        wall[0] = 0.1 * k
        feed(1, 0.5 * k, 3.0, 0.5 * k)
        feed(2, 0.5 * k, -4.0, 0.5 * k - 2.0)
        for sl in lines:
            sl.update()
    assert 19 <= tty.getvalue().count("\r") <= 22  # about once a second of wall time
    last = tty.getvalue().rsplit("\r", 1)[1]
    assert last.endswith("\x1b[K")
    assert "t  100.0/100 s" in last and "x 5.0" in last
    assert "worst |e|   4.00 m (vehicle 2)" in last and "formation error   2.00 m" in last
    plain = log_file.getvalue().splitlines()
    assert len(plain) == 10 and "\r" not in log_file.getvalue()  # a tenth of the duration
    assert plain[0].startswith("t   10.0/100 s")
    lines[0].clear()
    assert tty.getvalue().endswith("\r\x1b[K")

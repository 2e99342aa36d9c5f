"""SET_MESSAGE_INTERVAL changes what a running vehicle sends, not only its answer: one plant and
one autopilot over UDP, the clock running (lockstep, paced at 5x), the ATTITUDE stream's spacing
in simulated time (time_boot_ms) before and after each request."""

from __future__ import annotations

import subprocess
import sys
import time

import pytest
import yaml
from pymavlink.dialects.v20 import common as M

from gcs_tools.run.ports import PortAllocator
from tests.helpers import ROOT
from tests.protocol.test_autopilot_protocol import ORIGIN, Gcs, _local, stop, wait_for_origin

ATTITUDE = M.MAVLINK_MSG_ID_ATTITUDE


@pytest.fixture()
def running(tmp_path):
    """Vehicle 1 armed and in its mission, the plant's clock running; its GCS link."""
    alloc = PortAllocator()
    plant, gcs_port = alloc.udp(), alloc.udp()
    sc = {"path": [[0, 0, 10], [2000, 0, 10]], "speed": 2.0, "duration": 120.0,
          "origin": {"lat": ORIGIN[0], "lon": ORIGIN[1]}, "vehicles": [{"id": 1}]}
    (tmp_path / "s.yaml").write_text(yaml.safe_dump(sc))
    cmds = [[sys.executable, "-m", "plant_sim", "--scenario", str(tmp_path / "s.yaml"),
             "--port", f"1={plant}", "--max-speed", "5"],
            [sys.executable, "-m", "autopilot", "--sysid", "1", "--plant-port", str(plant),
             "--gcs-port", str(gcs_port), "--no-zenoh"]]
    procs = [subprocess.Popen(c, cwd=ROOT, stdout=subprocess.DEVNULL,
                              stderr=open(tmp_path / f"p{i}.log", "w")) for i, c in enumerate(cmds)]
    try:
        g = Gcs(gcs_port)
        wait_for_origin(g)
        assert g.upload([_local(0, 0, 0, 10), _local(1, 2000, 0, 10)]) == M.MAV_MISSION_ACCEPTED
        # Arming waits for fresh navigation data; on a loaded machine the first try may come
        # before it (the refusal says why in a STATUSTEXT).
        deadline = time.monotonic() + 30
        while g.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1.0) != M.MAV_RESULT_ACCEPTED:
            assert time.monotonic() < deadline, f"arming refused: {g.statustext[-3:]}"
            time.sleep(0.2)
        assert g.command(M.MAV_CMD_MISSION_START, 0.0, 0.0) == M.MAV_RESULT_ACCEPTED
        yield g
    finally:
        stop(procs)


def _stamps(g: Gcs, wall_s: float) -> dict[str, list[int]]:
    """time_boot_ms of every ATTITUDE and LOCAL_POSITION_NED received in ``wall_s`` (every
    message of every datagram: telemetry is batched, several messages a datagram)."""
    out: dict[str, list[int]] = {"ATTITUDE": [], "LOCAL_POSITION_NED": []}
    deadline = time.monotonic() + wall_s
    while time.monotonic() < deadline:
        try:
            data = g.sock.recv(65535)
        except TimeoutError:
            continue
        for m in g.mav.parse_buffer(data) or []:
            if m.get_type() in out:
                out[m.get_type()].append(m.time_boot_ms)
    return out


def _spacing_ms(g: Gcs, wall_s: float = 1.0) -> float | None:
    """Median simulated-time spacing of the ATTITUDE messages of the next ``wall_s``, ms
    (None: fewer than two arrived)."""
    stamps = _stamps(g, wall_s)["ATTITUDE"]
    gaps = sorted(b - a for a, b in zip(stamps, stamps[1:], strict=False))
    return gaps[len(gaps) // 2] if gaps else None


def _set_interval(g: Gcs, interval_us: float) -> None:
    assert g.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, ATTITUDE, interval_us) == \
        M.MAV_RESULT_ACCEPTED
    _stamps(g, 0.2)  # what may have left before the change


def test_set_message_interval_changes_the_stream_rate(running):
    g = running
    assert _spacing_ms(g) == 100  # the documented default, 10 Hz (autopilot.telemetry)
    _set_interval(g, 50_000)
    assert _spacing_ms(g) == 50
    _set_interval(g, 250_000)
    assert _spacing_ms(g) == 250
    _set_interval(g, 0)  # MAVLink: 0 = back to the default
    assert _spacing_ms(g) == 100
    _set_interval(g, -1)  # -1 = stop the stream
    after = _stamps(g, 1.0)
    assert not after["ATTITUDE"] and len(after["LOCAL_POSITION_NED"]) > 5  # the others go on

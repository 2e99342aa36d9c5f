"""A fleet whose missions disagree never starts ("DO_CHANGE_SPEED as a mission item,
the same for every vehicle of the formation: refuse a fleet whose missions disagree").

The real plant and two autopilots (``gcs_tools.fleet``'s Fleet, free ports), each mission
uploaded by a pymavlink ground station, the speed items of one vehicle differing on one segment:
arming is refused on both (naming the other vehicle, the segment and both speeds), so is the
MISSION mode of a vehicle armed before the other's upload, and a vehicle armed in MISSION mode
while the clock is held leaves it when the other's disagreeing mission arrives; the clock stays
at t = 0 throughout. With agreeing missions the same fleet arms, starts and runs to its
duration.
"""

from __future__ import annotations

import time
from pathlib import Path

import pytest
import yaml
from pymavlink.dialects.v20 import common as M

from gcs_tools.run.fleet import Fleet
from tests.protocol.test_autopilot_protocol import Gcs, _local
from tests.protocol.test_client_requests import _item, _text

pytestmark = pytest.mark.e2e
SCENARIO = {
    "duration": 4.0, "origin": {"lat": 63.44, "lon": 10.40},
    "path": [[0.0, 0.0, 20.0], [300.0, 0.0, 20.0]], "speed": 1.5,
    "formation": {"a": 0.3, "links": [[1, 2, 1.0]]},
    "vehicles": [{"id": 1}, {"id": 2, "offset": [0.0, 10.0, 0.0]}],
}  # fmt: skip
MISSION_MODE = (M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4.0, 4.0)  # PX4 AUTO / MISSION


def _mission(second_speed: float, target: int) -> list[M.MAVLink_message]:
    """Waypoints 0, 100, 200 m north; 1.8 m/s from segment 0, ``second_speed`` from segment 1."""
    items = [_local(0, 0.0, 0.0, 20.0), _item(1, M.MAV_CMD_DO_CHANGE_SPEED, (1.0, 1.8, -1, 0)),
             _local(2, 100.0, 0.0, 20.0),
             _item(3, M.MAV_CMD_DO_CHANGE_SPEED, (1.0, second_speed, -1, 0)),
             _local(4, 200.0, 0.0, 20.0)]
    for m in items:
        m.target_system = target
    return items


def _connect(port: int, j: int) -> Gcs:
    g = Gcs(port, target=j)
    deadline = time.monotonic() + 90.0  # a busy machine: the plant's first state may be slow
    while time.monotonic() < deadline:
        g.send(g.mav.heartbeat_encode(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0))
        if g.recv("HOME_POSITION", timeout=0.3) is not None:
            return g
    pytest.fail(f"vehicle {j} did not report its origin")


def _arm(g: Gcs, j: int) -> int | None:
    """The arm result, past the refusals that pass by themselves (no navigation data yet)."""
    deadline = time.monotonic() + 60.0
    while True:
        result = g.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1.0, target=j)
        if result != M.MAV_RESULT_TEMPORARILY_REJECTED or time.monotonic() > deadline:
            return result
        time.sleep(0.3)


def _heartbeat(g: Gcs, j: int) -> M.MAVLink_message:
    hb = g.recv("HEARTBEAT", timeout=3.0, cond=lambda m: m.get_srcSystem() == j)
    assert hb is not None
    return hb


def _clock(g: Gcs) -> int:
    """time_boot_ms of the next LOCAL_POSITION_NED: simulated ms since the start."""
    pos = g.recv("LOCAL_POSITION_NED", timeout=5.0)
    assert pos is not None
    return pos.time_boot_ms


def test_disagreeing_missions_never_start_and_agreeing_ones_run(tmp_path: Path) -> None:
    (tmp_path / "s.yaml").write_text(yaml.safe_dump(SCENARIO))
    armed = M.MAV_MODE_FLAG_SAFETY_ARMED
    with Fleet(tmp_path / "s.yaml", tmp_path / "fleet", ports="auto") as fleet:
        g = {j: _connect(port, j) for j, (_host, port) in fleet.gcs.items()}
        try:
            # 1. both uploaded, 1.4 m/s on vehicle 2's segment 1: neither arms
            assert g[1].upload(_mission(1.6, 1), target=1) == M.MAV_MISSION_ACCEPTED
            assert g[2].upload(_mission(1.4, 2), target=2) == M.MAV_MISSION_ACCEPTED
            assert _arm(g[1], 1) == M.MAV_RESULT_DENIED
            _text(g[1], "Arm refused: vehicle 2's mission disagrees on segment 1 (waypoints "
                  "1-2): u_d 1.4 m/s there, 1.6 m/s here")
            assert _arm(g[2], 2) == M.MAV_RESULT_DENIED
            _text(g[2], "vehicle 1's mission disagrees on segment 1 (waypoints 1-2): u_d 1.6 "
                  "m/s there, 1.4 m/s here")
            # 2. vehicle 1 armed while they agreed; vehicle 2's new mission disagrees: no start
            assert g[2].upload(_mission(1.6, 2), target=2) == M.MAV_MISSION_ACCEPTED
            assert _arm(g[1], 1) == M.MAV_RESULT_ACCEPTED
            assert g[2].upload(_mission(1.4, 2), target=2) == M.MAV_MISSION_ACCEPTED
            assert g[1].command(M.MAV_CMD_DO_SET_MODE, *MISSION_MODE, target=1) \
                == M.MAV_RESULT_DENIED
            _text(g[1], "Mission start refused: vehicle 2's mission disagrees on segment 1")
            assert g[1].command(M.MAV_CMD_MISSION_START, target=1) == M.MAV_RESULT_DENIED
            # 3. vehicle 1 armed and in MISSION mode, the clock held for vehicle 2, whose
            #    disagreeing mission comes after: vehicle 1 disarms and leaves MISSION mode
            assert g[2].upload(_mission(1.6, 2), target=2) == M.MAV_MISSION_ACCEPTED
            assert g[1].command(M.MAV_CMD_MISSION_START, target=1) == M.MAV_RESULT_ACCEPTED
            assert _heartbeat(g[1], 1).base_mode & armed
            assert g[2].upload(_mission(1.4, 2), target=2) == M.MAV_MISSION_ACCEPTED
            _text(g[1], "Disarmed before the start: vehicle 2's mission disagrees on segment 1",
                  timeout=5.0)
            hb = _heartbeat(g[1], 1)
            assert not hb.base_mode & armed and not hb.base_mode & M.MAV_MODE_FLAG_AUTO_ENABLED
            assert _arm(g[2], 2) == M.MAV_RESULT_DENIED
            assert _clock(g[1]) == 0 and _clock(g[2]) == 0  # the clock never started
            assert fleet.plant is not None and fleet.plant.poll() is None
            # 4. the same missions on both: armed, started, the clock runs to the duration
            assert g[2].upload(_mission(1.6, 2), target=2) == M.MAV_MISSION_ACCEPTED
            for j in (1, 2):
                assert _arm(g[j], j) == M.MAV_RESULT_ACCEPTED
            for j in (1, 2):
                assert g[j].command(M.MAV_CMD_MISSION_START, target=j) == M.MAV_RESULT_ACCEPTED
            deadline, t_ms = time.monotonic() + 60.0, 0
            while t_ms == 0 and time.monotonic() < deadline:
                t_ms = _clock(g[1])
            assert t_ms > 0
            assert fleet.plant.popen.wait(timeout=120) == 0  # the plant ends at the duration
            fleet.check()
        finally:
            for gcs in g.values():
                gcs.sock.close()


def test_mission_upload_to_a_running_vehicle_must_agree_with_the_formation(
    tmp_path: Path
) -> None:
    """The plan check runs on upload too, not only when arming and starting: a mission uploaded
    to one vehicle of a running formation that disagrees with the others' is refused. Armed
    or running, a vehicle refuses such an upload (MAV_MISSION_DENIED and a STATUSTEXT naming
    the other vehicle) and keeps flying its mission; an agreeing upload is still accepted."""
    (tmp_path / "s.yaml").write_text(yaml.safe_dump({**SCENARIO, "duration": 60.0}))
    with Fleet(tmp_path / "s.yaml", tmp_path / "fleet", ports="auto", max_speed=2.0) as fleet:
        g = {j: _connect(port, j) for j, (_host, port) in fleet.gcs.items()}
        try:
            for j in (1, 2):
                assert g[j].upload(_mission(1.6, j), target=j) == M.MAV_MISSION_ACCEPTED
            # armed, the clock still held: refused too (the others agreed on the old plan)
            assert _arm(g[1], 1) == M.MAV_RESULT_ACCEPTED
            assert g[1].upload(_mission(1.4, 1), target=1) == M.MAV_MISSION_DENIED
            _text(g[1], "Mission refused: armed in a formation that flies another plan: "
                  "vehicle 2's mission disagrees on segment 1 (waypoints 1-2): u_d 1.6 m/s "
                  "there, 1.4 m/s here")
            assert _arm(g[2], 2) == M.MAV_RESULT_ACCEPTED
            for j in (1, 2):
                assert g[j].command(M.MAV_CMD_MISSION_START, target=j) == M.MAV_RESULT_ACCEPTED
            deadline, t_ms = time.monotonic() + 60.0, 0
            while t_ms == 0 and time.monotonic() < deadline:
                t_ms = _clock(g[1])
            assert t_ms > 0  # running
            assert g[1].upload(_mission(1.4, 1), target=1) == M.MAV_MISSION_DENIED
            _text(g[1], "Mission refused: armed in a formation that flies another plan")
            hb = _heartbeat(g[1], 1)  # still armed, in MISSION mode, on its old mission
            assert hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
            assert (hb.custom_mode >> 16) & 0xFF == 4
            assert g[1].upload(_mission(1.6, 1), target=1) == M.MAV_MISSION_ACCEPTED
            assert _clock(g[1]) > t_ms
            fleet.check()
        finally:
            for gcs in g.values():
                gcs.sock.close()

"""The preflight plan check (u_d the same for every vehicle of a formation), pure: a
mission's speed schedule, the comparison of two, its wire format, the handshake's shell
(autopilot.fleet_plans) over the in-process bus, and the schedule as a vehicle flies it
(autopilot.mission)."""

from __future__ import annotations

import math

import pytest
from pymavlink.dialects.v20 import common as M

from autopilot.fleet_plans import FleetPlans
from autopilot.mission import Mission
from autopilot.mission_plan import plan_mission
from autopilot.plan_check import disagreement, fleet_disagreement, speed_schedule
from comms.memory_network import MemoryNetwork
from comms.mission_item import MissionItem
from comms.payload import decode_plan, encode_plan


def _wp(seq: int, n: float) -> MissionItem:
    return MissionItem(seq=seq, frame=M.MAV_FRAME_LOCAL_NED, command=M.MAV_CMD_NAV_WAYPOINT,
                       x=n, y=0.0, z=10.0)


def _speed(seq: int, u: float) -> MissionItem:
    return MissionItem(seq=seq, frame=M.MAV_FRAME_MISSION, command=M.MAV_CMD_DO_CHANGE_SPEED,
                       x=0.0, y=0.0, z=0.0, params=(1.0, u, -1.0, 0.0))


def _mission(*kinds: float | None) -> list[MissionItem]:
    """None = a waypoint (100 m apart), a number = a DO_CHANGE_SPEED to that speed."""
    items, n = [], 0.0
    for kind in kinds:
        if kind is None:
            items.append(_wp(len(items), n))
            n += 100.0
        else:
            items.append(_speed(len(items), kind))
    return items


def test_schedule_is_the_speed_in_force_per_segment():
    # FORM_UD 2.0 before the first item; 1.5 from segment 1; -1 = no change; 1.2 from segment 3
    plan = plan_mission(_mission(None, None, 1.5, None, -1.0, None, 1.2, None))
    assert speed_schedule(plan, 2.0) == (2.0, 1.5, 1.5, 1.2)
    # a speed item first: FORM_UD never applies
    plan = plan_mission(_mission(1.8, None, None, None))
    assert speed_schedule(plan, 2.0) == speed_schedule(plan, 1.0) == (1.8, 1.8)
    # no speed item: FORM_UD on every segment
    assert speed_schedule(plan_mission(_mission(None, None, None)), 1.7) == (1.7, 1.7)


def test_disagreement_names_the_vehicle_segment_and_both_speeds():
    assert disagreement((2.0, 1.5), (2.0, 1.5), 2) is None
    assert disagreement((2.0, 1.5), (2.0, 1.5 + 1e-7), 2) is None  # float32 round trip noise
    why = disagreement((2.0, 1.5), (2.0, 1.6), 3)
    assert why is not None
    assert "vehicle 3" in why and "segment 1" in why and "1.6 m/s there" in why \
        and "1.5 m/s here" in why
    why = disagreement((2.0, 1.5), (2.0, 1.5, 1.5), 2)
    assert why is not None and "3 path segment(s), this one 2" in why


def test_fleet_disagreement_takes_the_first_vehicle_and_none_without_a_mission():
    others = {4: (1.0,), 2: (1.5,), 3: (2.0,)}
    assert fleet_disagreement((1.0,), others) is not None
    assert "vehicle 2" in fleet_disagreement((1.0,), others)
    assert fleet_disagreement((1.5,), {2: (1.5,), 3: (1.5,)}) is None
    assert fleet_disagreement(None, others) is None
    assert fleet_disagreement((1.5,), {}) is None


def test_plan_wire_format_round_trip_and_refusals():
    speeds = (2.0, 1.5, float.fromhex("0x1.99999ap+0"))  # a float32 value passes exactly
    data = encode_plan(speeds)
    assert len(data) == 2 + 8 * 3 and decode_plan(data) == speeds
    for bad in ((), (1.0, math.nan), (0.0,), (-1.0,)):
        with pytest.raises(ValueError):
            encode_plan(bad)
    for raw in (b"", b"\x00\x00", data[:-1], data + b"\x00", b"\x01\x00" + b"\xff" * 8):
        with pytest.raises(ValueError):
            decode_plan(raw)


def test_handshake_shell_shares_checks_and_reports_news():
    net = MemoryNetwork()
    one = FleetPlans(1, net.bus(1, ()), fleet_ids=[1, 2])
    two = FleetPlans(2, net.bus(2, ()), fleet_ids=[1, 2])
    outsider = FleetPlans(9, net.bus(9, ()))
    assert one.check() is None  # no mission yet: nothing to compare
    one.share((2.0, 1.5))
    assert one.news() is None  # alone: its own change, nobody to disagree with
    outsider.share((3.0,))  # not of this fleet: ignored
    assert one.news() is None and one.check() is None
    two.share((2.0, 1.6))
    why = one.news()
    assert why is not None and "vehicle 2" in why and "segment 1" in why
    assert one.news() is None  # reported once per change
    assert "vehicle 1" in two.check()
    two.share((2.0, 1.5))
    assert one.news() is None and two.check() is None
    two.share(None)  # vehicle 2 cleared its mission: forgotten
    one.news()
    assert one.known == {}
    no_bus = FleetPlans(1, None)
    no_bus.share((1.0,))
    assert no_bus.check() is None and no_bus.news() is None


def test_vehicle_mission_switches_speed_at_the_segment_start_and_after_a_jump():
    """autopilot.mission: u_d changes when xi passes the start of the speed item's segment, and a
    jump ahead (MISSION_SET_CURRENT) applies the speed in force where it lands."""
    mission = Mission()
    mission.accept(_mission(None, None, 1.5, None, None), None)  # 1.5 m/s from segment 1
    assert mission.path is not None and len(mission.path.segments) == 3
    mission.restart_speeds()
    assert not mission.update_speed(-math.inf) and mission.next_speed_xi == 100.0
    assert not mission.update_speed(99.9) and mission.speed is None
    assert mission.update_speed(100.0) and mission.speed == 1.5
    assert mission.next_speed_xi == math.inf and not mission.update_speed(250.0)
    assert mission.set_current(99.0) == "item 99 not in 0..4"
    assert mission.set_current(3.0) == 1  # item 3 = waypoint 2: fly segment 1
    mission.restart_speeds()
    assert mission.update_speed(-math.inf) and mission.speed == 1.5
    assert (mission.current_seq(1), mission.reached_seq(2)) == (3, 3)

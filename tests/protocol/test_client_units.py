"""What the ground-station clients read, the pure parts: the mode encoding read by the clients'
own code (pymavlink's PX4 table and decoder, MAVSDK's documented union), AUTOPILOT_VERSION's
claims, and the mission plan (DO_CHANGE_SPEED, current item, short segments)."""

from __future__ import annotations

import math

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as M

from autopilot import identity
from autopilot.mission_plan import plan_mission, short_segment, speed_at
from autopilot.mission_store import MissionItem
from comms.flight_modes import (
    AUTOPILOT,
    MODE_NAMES,
    FlightMode,
    ModeRefusal,
    mode_name,
    requested_mode,
    set_mode_params,
)


def _heartbeat(mode: FlightMode) -> M.MAVLink_heartbeat_message:
    return M.MAVLink_heartbeat_message(M.MAV_TYPE_SUBMARINE, AUTOPILOT,
                                       M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, mode.custom_mode, 3, 3)


@pytest.mark.parametrize("mode", list(FlightMode))
def test_pymavlink_names_each_mode_as_we_do(mode):
    """mavutil.mode_string_v10 is what MAVProxy and pymavlink's .flightmode show."""
    assert mavutil.mode_string_v10(_heartbeat(mode)) == mode.name == mode_name(mode.custom_mode)


@pytest.mark.parametrize("name", ["MISSION", "MANUAL"])
def test_pymavlink_set_mode_px4_request_is_understood(name):
    """pymavlink's set_mode('MISSION') on a PX4 vehicle sends DO_SET_MODE with px4_map's
    (base, main, sub): the same triple MAVSDK and QGroundControl send."""
    base, main, sub = mavutil.px4_map[name]
    assert requested_mode(base, main, sub) is FlightMode[name]


def test_the_mode_names_a_user_types_request_their_modes():
    """What gcs_tools.mavproxy_auv sends for ``mode AUTO`` / ``MISSION`` / ``MANUAL``."""
    assert set(MODE_NAMES) == {"AUTO", "MISSION", "MANUAL"}
    for name, mode in MODE_NAMES.items():
        assert requested_mode(*set_mode_params(mode)) is mode, name
    assert MODE_NAMES["AUTO"] is FlightMode.MISSION
    assert set_mode_params(FlightMode.MISSION) == (M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4, 4)


def test_standard_base_modes_and_refusals():
    assert requested_mode(M.MAV_MODE_AUTO_ARMED) is FlightMode.MISSION
    assert requested_mode(M.MAV_MODE_MANUAL_ARMED) is FlightMode.MANUAL  # set_mode_manual()
    for base, main, sub in ((1, 3, 0), (1, 4, 3), (1, 19, 0), (0, 0, 0)):
        refusal = requested_mode(base, main, sub)
        assert isinstance(refusal, ModeRefusal) and not refusal.malformed, (base, main, sub)
        assert "MISSION" in refusal.reason
    for bad in ((1, math.nan, 0), (1e38, 4, 4)):  # 1e38: a whole float, but no uint8
        refusal = requested_mode(*bad)
        assert isinstance(refusal, ModeRefusal) and refusal.malformed, bad


def test_autopilot_version_claims_what_is_true():
    mav = M.MAVLink(None, 3, 1)
    msg = identity.autopilot_version(mav, 3)
    caps = msg.capabilities
    for bit in (M.MAV_PROTOCOL_CAPABILITY_MISSION_INT, M.MAV_PROTOCOL_CAPABILITY_MAVLINK2,
                M.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT, M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT,
                M.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT):
        assert caps & bit, bit
    for bit in (M.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET, M.MAV_PROTOCOL_CAPABILITY_FTP,
                M.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE, M.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY,
                M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED,
                M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE, M.MAV_PROTOCOL_CAPABILITY_TERRAIN):
        assert not caps & bit, bit
    assert msg.uid == 3
    major, minor, patch = (int(x) for x in identity.package_version().split(".")[:3])
    assert msg.flight_sw_version == (major << 24 | minor << 16 | patch << 8 | 255)
    assert identity.software_version("1.2.3rc1") == 0x010203FF


def _wp(seq: int, n: float, e: float = 0.0) -> MissionItem:
    return MissionItem(seq, M.MAV_FRAME_LOCAL_NED, M.MAV_CMD_NAV_WAYPOINT, n, e, 10.0,
                       (0.0, 2.0, 0.0, math.nan))


def _speed(seq: int, u: float, kind: float = 1.0) -> MissionItem:
    return MissionItem(seq, M.MAV_FRAME_MISSION, M.MAV_CMD_DO_CHANGE_SPEED, 0, 0, 0,
                       (kind, u, -1.0, 0.0))


def test_speed_items_apply_from_the_waypoint_before_them():
    items = [_speed(0, 1.6), _wp(1, 0), _wp(2, 100), _speed(3, 1.8), _wp(4, 200),
             _speed(5, -1.0), _wp(6, 300)]
    plan = plan_mission(items)
    assert [w.seq for w in plan.waypoints] == [1, 2, 4, 6]
    assert plan.speeds == ((0, 1.6), (1, 1.8))  # -1 = no change
    thresholds, speeds = plan.speed_thresholds([0.0, 100.0, 200.0])
    assert speed_at(thresholds, speeds, -50.0) == 1.6  # from the start
    assert speed_at(thresholds, speeds, 99.9) == 1.6
    assert speed_at(thresholds, speeds, 100.0) == 1.8  # the reference enters segment 1
    assert speed_at(*plan_mission([_wp(0, 0), _wp(1, 10)]).speed_thresholds([0.0]), 5.0) is None


def test_current_item_maps_to_the_segment_flown_towards_it():
    plan = plan_mission([_wp(0, 0), _wp(1, 100), _speed(2, 1.8), _wp(3, 200), _wp(4, 300)])
    assert [plan.segment_of_seq(s) for s in range(5)] == [0, 0, 1, 1, 2]
    assert plan.segment_of_seq(5) is None and plan.segment_of_seq(-1) is None
    assert [plan.seq_of_waypoint(i) for i in range(4)] == [0, 1, 3, 4]


@pytest.mark.parametrize("items, words", [
    ([_wp(0, 0), _speed(1, 1.5, kind=2.0), _wp(2, 10)], "type 2"),
    ([_wp(0, 0), _speed(1, math.nan), _wp(2, 10)], "speed nan"),
    ([_wp(0, 0), _speed(1, 1.5)], "1 waypoint"),
    ([_wp(0, 0), MissionItem(1, 1, M.MAV_CMD_NAV_LOITER_UNLIM, 0, 0, 0), _wp(2, 9)], "command"),
])
def test_unflyable_plans_say_why(items, words):
    with pytest.raises(ValueError, match=words):
        plan_mission(items)


def test_a_mission_sent_in_metres_is_refused_naming_the_scaling():
    """100 m sent as 100 in MISSION_ITEM_INT x is 1 cm: refused, the reason names x 1e4."""
    plan = plan_mission([_wp(0, 0.0), _wp(1, 0.01)])
    reason = short_segment([(0.0, 0.0, 10.0), (0.01, 0.0, 10.0)], plan)
    assert reason is not None and "1e4" in reason and "segment 0" in reason
    assert short_segment([(0.0, 0.0, 10.0), (1.5, 0.0, 10.0)], plan) is None

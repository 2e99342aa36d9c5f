"""What QGroundControl, MAVSDK and pymavlink scripts ask on connect and in planning, against a
real autopilot over UDP (the plant holds the clock at t = 0):

- identification: AUTOPILOT_VERSION (REQUEST_MESSAGE and REQUEST_AUTOPILOT_CAPABILITIES),
  HOME_POSITION (GET_HOME_POSITION), EXTENDED_SYS_STATE, SYS_STATUS's "not sent" battery;
- every command the same as COMMAND_LONG and COMMAND_INT; SET_MESSAGE_INTERVAL refusals that
  name the message; REQUEST_DATA_STREAM refused visibly;
- missions as planners write them: NAV_WAYPOINT params returned, DO_CHANGE_SPEED items, a
  mission in metres instead of metres x 1e4 refused with the reason, the current item;
- pymavlink's own helpers (waypoint_*, arducopter_arm, set_mode, set_mode_manual, the legacy
  SET_MODE message) and QGroundControl's connect sequence, scripted.
"""

from __future__ import annotations

import math
import time

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as M

from comms.flight_modes import FlightMode
from tests.protocol import test_autopilot_protocol as proto
from tests.protocol.test_autopilot_protocol import ORIGIN, Gcs, _local

SPEED = M.MAV_CMD_DO_CHANGE_SPEED
vehicle = proto.vehicle  # the same plant and autopilots (a module of their own here)
gcs = proto.gcs


def _command_int(g: Gcs, cmd: int, *p: float) -> int | None:
    p4 = (list(p) + [0.0] * 7)[:7]
    g.send(g.mav.command_int_encode(1, 1, M.MAV_FRAME_GLOBAL, cmd, 0, 0, *p4[:4],
                                    int(p4[4]), int(p4[5]), p4[6]))
    ack = g.recv("COMMAND_ACK", cond=lambda m: m.command == cmd)
    return None if ack is None else ack.result


def _request(g: Gcs, want: str, cmd: int, *p: float, as_int: bool = False
             ) -> M.MAVLink_message | None:
    """Send a command and return the ``want`` message it makes the vehicle send (which may
    come before or after the COMMAND_ACK, which must say ACCEPTED)."""
    p7 = (list(p) + [0.0] * 7)[:7]
    if as_int:
        g.send(g.mav.command_int_encode(1, 1, M.MAV_FRAME_GLOBAL, cmd, 0, 0, *p7[:4],
                                        int(p7[4]), int(p7[5]), p7[6]))
    else:
        g.send(g.mav.command_long_encode(1, 1, cmd, 0, *p7))
    got, acked = None, False
    deadline = time.monotonic() + 3.0
    while time.monotonic() < deadline and (got is None or not acked):
        m = g.recv((want, "COMMAND_ACK"), timeout=0.5)
        if m is None:
            continue
        if m.get_type() == want:
            got = m
        elif m.command == cmd:
            assert m.result == M.MAV_RESULT_ACCEPTED, m
            acked = True
    assert acked, cmd
    return got


def _item(seq: int, cmd: int, params: tuple[float, ...], n: float = 0.0, e: float = 0.0,
          d: float = 0.0, frame: int = M.MAV_FRAME_LOCAL_NED) -> M.MAVLink_message:
    return M.MAVLink_mission_item_int_message(1, 1, seq, frame, cmd, 0, 1, *params,
                                              int(round(n * 1e4)), int(round(e * 1e4)), d, 0)


def _text(g: Gcs, words: str, timeout: float = 2.0) -> str:
    g.recv("NO_SUCH_MESSAGE", timeout=0.0)
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        joined = "".join(g.statustext)  # a long text comes in 50-byte chunks, in order
        if words in joined:
            start = joined.index(words)
            return joined[max(0, start - 80):start + 120]
        g.recv("STATUSTEXT", timeout=0.2)
    pytest.fail(f"no STATUSTEXT with {words!r}; got {g.statustext}")


def test_identification_on_request(gcs):
    ver = _request(gcs, "AUTOPILOT_VERSION", M.MAV_CMD_REQUEST_MESSAGE,
                   M.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    assert ver is not None and ver.uid == 1
    assert ver.capabilities & M.MAV_PROTOCOL_CAPABILITY_MISSION_INT
    assert not ver.capabilities & M.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
    assert _request(gcs, "AUTOPILOT_VERSION", M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES,
                    1.0) is not None
    home = _request(gcs, "HOME_POSITION", M.MAV_CMD_GET_HOME_POSITION, as_int=True)
    assert home is not None and home.latitude == round(ORIGIN[0] * 1e7)
    ext = _request(gcs, "EXTENDED_SYS_STATE", M.MAV_CMD_REQUEST_MESSAGE,
                   M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE)
    assert ext is not None and ext.landed_state == M.MAV_LANDED_STATE_ON_GROUND
    status = gcs.recv("SYS_STATUS", timeout=3.0)
    assert status is not None
    assert (status.voltage_battery, status.current_battery, status.battery_remaining) == (
        65535, -1, -1)  # the spec's "not sent": there is no battery model


def test_every_command_answers_the_same_as_command_int(gcs):
    cases = [(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION),
             (M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 1.0),
             (M.MAV_CMD_GET_HOME_POSITION,),
             (M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE, 0.0),
             (M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_HOME_POSITION, 1e6),
             (M.MAV_CMD_DO_SET_MODE, 1.0, 3.0),  # PX4's POSCTL: refused
             (M.MAV_CMD_DO_SET_MODE, 1.0, 1.0),  # MANUAL
             (M.MAV_CMD_DO_CHANGE_SPEED, 1.0, 2.0),
             (M.MAV_CMD_DO_CHANGE_SPEED, 1.0, 9.0),  # outside (3.50): refused
             (M.MAV_CMD_MISSION_START,),  # not armed: refused
             (M.MAV_CMD_DO_FLIGHTTERMINATION, 1.0)]
    results = {}
    for cmd, *p in cases:
        results[(cmd, *p)] = (gcs.command(cmd, *p), _command_int(gcs, cmd, *p))
    for case, (long_result, int_result) in results.items():
        assert long_result is not None and long_result == int_result, case
    assert {r for r, _ in results.values()} >= {M.MAV_RESULT_ACCEPTED, M.MAV_RESULT_DENIED,
                                                M.MAV_RESULT_UNSUPPORTED}


def test_message_intervals_refused_by_name(gcs):
    assert gcs.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE,
                       1e6) == M.MAV_RESULT_ACCEPTED  # what it is: 1 Hz
    assert gcs.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_HEARTBEAT,
                       5e5) == M.MAV_RESULT_DENIED
    assert "HEARTBEAT (0): fixed at 1 Hz" in _text(gcs, "HEARTBEAT (0)")
    assert gcs.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_HOME_POSITION,
                       1e6) == M.MAV_RESULT_UNSUPPORTED
    assert "REQUEST_MESSAGE" in _text(gcs, "HOME_POSITION (242)")
    assert gcs.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, 9999, 1e6) == M.MAV_RESULT_UNSUPPORTED
    _text(gcs, "message 9999")


def test_request_data_stream_is_refused_visibly(gcs):
    gcs.send(gcs.mav.request_data_stream_encode(1, 1, M.MAV_DATA_STREAM_ALL, 4, 1))
    _text(gcs, "REQUEST_DATA_STREAM ignored: set rates with MAV_CMD_SET_MESSAGE_INTERVAL")


def test_planner_mission_params_kept_and_speed_items_accepted(gcs):
    wp_params = (1.5, 2.0, 0.0, math.nan)  # hold, acceptance radius, pass radius, yaw: QGC's
    items = [_item(0, M.MAV_CMD_NAV_WAYPOINT, wp_params, 0, 0, 10),
             _item(1, SPEED, (1.0, 1.8, -1.0, 0.0), frame=M.MAV_FRAME_MISSION),
             _item(2, M.MAV_CMD_NAV_WAYPOINT, wp_params, 100, 0, 10),
             _item(3, M.MAV_CMD_NAV_WAYPOINT, wp_params, 200, 50, 10)]
    assert gcs.upload(items) == M.MAV_MISSION_ACCEPTED
    for back in (gcs.download(), gcs.download(use_int=False)):
        assert [i.command for i in back] == [i.command for i in items]
        for sent, got in zip(items, back, strict=True):
            assert [got.param1, got.param2, got.param3] == pytest.approx(
                [sent.param1, sent.param2, sent.param3])
            assert math.isnan(got.param4) == math.isnan(sent.param4)
    # A speed outside the envelope [U_min, U_max] is refused at upload (this vehicle has no
    # links: the formation band of (3.50) is not its condition; tests/laws/test_lone_speed.py).
    too_fast = [items[0], _item(1, SPEED, (1.0, 5.0, -1.0, 0.0)), items[2]]
    assert gcs.upload(too_fast) == M.MAV_MISSION_INVALID
    assert "outside the speed envelope [U_min, U_max] = [0.5, 3] m/s (3.49" in _text(
        gcs, "mission speed for segment 0")


def test_a_local_mission_in_metres_is_refused_naming_the_scaling(gcs):
    """x = 100 in MISSION_ITEM_INT LOCAL_NED is 1 cm, not 100 m."""
    metres = [M.MAVLink_mission_item_int_message(1, 1, k, M.MAV_FRAME_LOCAL_NED,
                                                 M.MAV_CMD_NAV_WAYPOINT, 0, 1, 0, 0, 0, 0,
                                                 100 * k, 0, 10.0, 0) for k in range(3)]
    assert gcs.upload(metres) == M.MAV_MISSION_INVALID
    assert "metres x 1e4" in _text(gcs, "under 1 m")


def test_current_item_and_speed_command(gcs):
    items = [_local(0, 0, 0, 10), _local(1, 100, 0, 10),
             _item(2, SPEED, (1.0, 1.8, -1.0, 0.0)), _local(3, 200, 0, 10),
             _local(4, 300, 0, 10)]
    assert gcs.upload(items) == M.MAV_MISSION_ACCEPTED
    gcs.send(gcs.mav.mission_set_current_encode(1, 1, 3))
    cur = gcs.recv("MISSION_CURRENT", cond=lambda m: m.seq == 3)
    assert cur is not None and cur.total == 5
    cur = _request(gcs, "MISSION_CURRENT", M.MAV_CMD_DO_SET_MISSION_CURRENT, 4)
    assert cur is not None and cur.seq == 4
    assert gcs.command(M.MAV_CMD_DO_SET_MISSION_CURRENT, 9) == M.MAV_RESULT_DENIED
    ud = _request(gcs, "PARAM_VALUE", SPEED, 1.0, 1.7)
    assert ud is not None and ud.param_value == pytest.approx(1.7)
    assert gcs.command(SPEED, 1.0, 5.0) == M.MAV_RESULT_DENIED
    assert gcs.param("FORM_UD") == pytest.approx(1.7)
    assert gcs.command(SPEED, 1.0, 2.0) == M.MAV_RESULT_ACCEPTED


def _pymavlink(port: int) -> mavutil.mavfile:
    """A pymavlink script's connection: heartbeat first, then the vehicle's heartbeat."""
    master = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=250,
                                        source_component=190, dialect="common")
    deadline = time.monotonic() + 10.0
    while time.monotonic() < deadline:
        master.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        if master.wait_heartbeat(timeout=0.5) is not None:
            return master
    pytest.fail("no HEARTBEAT")


def _ack(master: mavutil.mavfile, cmd: int) -> int:
    msg = master.recv_match(type="COMMAND_ACK", blocking=True, timeout=3.0,
                            condition=f"COMMAND_ACK.command=={cmd}")
    assert msg is not None, cmd
    return msg.result


def _wait(master: mavutil.mavfile, check, timeout: float = 5.0) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        master.recv_match(type="HEARTBEAT", blocking=True, timeout=0.5)
        if check():
            return
    pytest.fail("condition never held")


def test_pymavlink_helpers(vehicle):
    master = _pymavlink(vehicle[0])
    try:
        assert master.flightmode == "MANUAL" and master.mode_mapping() is mavutil.px4_map
        pts = [(0.0, 0.0, 10.0), (120.0, 0.0, 10.0), (240.0, 40.0, 12.0)]
        master.waypoint_clear_all_send()
        master.recv_match(type="MISSION_ACK", blocking=True, timeout=3.0)
        master.waypoint_count_send(len(pts))
        for _ in pts:
            req = master.recv_match(type=["MISSION_REQUEST", "MISSION_REQUEST_INT"],
                                    blocking=True, timeout=3.0)
            assert req is not None
            n, e, d = pts[req.seq]
            master.mav.mission_item_int_send(1, 1, req.seq, M.MAV_FRAME_LOCAL_NED,
                                             M.MAV_CMD_NAV_WAYPOINT, 0, 1, 0, 3.0, 0, 0,
                                             int(n * 1e4), int(e * 1e4), d)
        ack = master.recv_match(type="MISSION_ACK", blocking=True, timeout=3.0)
        assert ack is not None and ack.type == M.MAV_MISSION_ACCEPTED
        master.waypoint_request_list_send()
        count = master.recv_match(type="MISSION_COUNT", blocking=True, timeout=3.0)
        assert count is not None and count.count == 3
        master.waypoint_request_send(2)  # legacy MISSION_REQUEST: MISSION_ITEM, floats
        item = master.recv_match(type="MISSION_ITEM", blocking=True, timeout=3.0)
        assert (item.x, item.y, item.z, item.param2) == pytest.approx((240.0, 40.0, 12.0, 3.0))

        master.arducopter_arm()
        assert _ack(master, M.MAV_CMD_COMPONENT_ARM_DISARM) == M.MAV_RESULT_ACCEPTED
        _wait(master, master.motors_armed)
        master.set_mode("MISSION")  # pymavlink's PX4 path: DO_SET_MODE (base, 4, 4)
        assert _ack(master, M.MAV_CMD_DO_SET_MODE) == M.MAV_RESULT_ACCEPTED
        _wait(master, lambda: master.flightmode == "MISSION")
        master.set_mode_manual()  # DO_SET_MODE with the standard MAV_MODE_MANUAL_ARMED
        assert _ack(master, M.MAV_CMD_DO_SET_MODE) == M.MAV_RESULT_ACCEPTED
        _wait(master, lambda: master.flightmode == "MANUAL")
        # The legacy SET_MODE message (pymavlink's set_mode_send, older ground stations).
        master.mav.set_mode_send(1, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                                 FlightMode.MISSION.custom_mode)
        assert _ack(master, M.MAV_CMD_DO_SET_MODE) == M.MAV_RESULT_ACCEPTED
        _wait(master, lambda: master.flightmode == "MISSION")
        master.set_mode("MANUAL")
        assert _ack(master, M.MAV_CMD_DO_SET_MODE) == M.MAV_RESULT_ACCEPTED
        master.set_mode_auto()  # MAV_CMD_MISSION_START
        assert _ack(master, M.MAV_CMD_MISSION_START) == M.MAV_RESULT_ACCEPTED
        _wait(master, lambda: master.flightmode == "MISSION")
    finally:
        master.arducopter_disarm()
        master.close()


def test_qgroundcontrol_connect_sequence(vehicle):
    """What QGroundControl (PX4 plugin) asks on connect, in its order, and a mode change."""
    g = Gcs(vehicle[0], sysid=255, target=1)
    g.send(g.mav.heartbeat_encode(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0))
    hb = g.recv("HEARTBEAT", timeout=3.0)
    assert hb is not None and hb.autopilot == M.MAV_AUTOPILOT_PX4
    assert _request(g, "AUTOPILOT_VERSION", M.MAV_CMD_REQUEST_MESSAGE,
                    M.MAVLINK_MSG_ID_AUTOPILOT_VERSION) is not None
    assert g.command(M.MAV_CMD_REQUEST_MESSAGE, 300) == M.MAV_RESULT_UNSUPPORTED  # PROTOCOL_
    # VERSION: QGC then keeps the MAVLink 2 it already sees.
    g.send(g.mav.param_request_list_encode(1, 1))
    names: dict[int, str] = {}
    deadline = time.monotonic() + 5.0
    while time.monotonic() < deadline:
        pv = g.recv("PARAM_VALUE", timeout=0.5)
        if pv is not None:
            names[pv.param_index] = pv.param_id
            if len(names) == pv.param_count:
                break
    assert len(names) == pv.param_count and "FORM_UD" in names.values()
    for mission_type in (M.MAV_MISSION_TYPE_MISSION, M.MAV_MISSION_TYPE_FENCE,
                         M.MAV_MISSION_TYPE_RALLY):
        g.send(g.mav.mission_request_list_encode(1, 1, mission_type))
        count = g.recv("MISSION_COUNT", cond=lambda m, t=mission_type: m.mission_type == t)
        assert count is not None, mission_type
    assert _request(g, "HOME_POSITION", M.MAV_CMD_REQUEST_MESSAGE,
                    M.MAVLINK_MSG_ID_HOME_POSITION) is not None
    base = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert g.command(M.MAV_CMD_DO_SET_MODE, base, 1, 0) == M.MAV_RESULT_ACCEPTED  # Manual

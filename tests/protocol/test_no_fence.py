"""The vehicle has no geofence and says so in SYS_STATUS, so that MAVProxy's fence module does
not print "fence breach" (which a GEOFENCE health bit of 0 makes it do): not present, not
enabled, no error. The MAVProxy end of it: tests/protocol/test_mavproxy_interop.py."""

from __future__ import annotations

from pymavlink.dialects.v20 import common as M

from autopilot.telemetry import sys_status

FENCE = M.MAV_SYS_STATUS_GEOFENCE


def test_sys_status_reports_no_fence_and_no_fence_error() -> None:
    mav = M.MAVLink(None)
    for navigating in (False, True):
        msg = M.MAVLink(None).decode(bytearray(sys_status(mav, navigating, 0).pack(mav)))
        assert not msg.onboard_control_sensors_present & FENCE
        assert not msg.onboard_control_sensors_enabled & FENCE
        assert msg.onboard_control_sensors_health & FENCE  # 1 = no error
        gyro = M.MAV_SYS_STATUS_SENSOR_3D_GYRO
        assert bool(msg.onboard_control_sensors_health & gyro) == navigating

"""What a ground station asks a vehicle about itself on connect: AUTOPILOT_VERSION
and EXTENDED_SYS_STATE.

``AUTOPILOT_VERSION`` (on ``MAV_CMD_REQUEST_MESSAGE`` 148 and on the older
``MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES``) claims only what this autopilot does
(:data:`CAPABILITIES`): the legacy and the int mission protocol, float parameters, COMMAND_INT,
MAVLink 2. Not claimed: bytewise or C-cast parameter encoding (every parameter is a REAL32, so
the two are the same bytes), mission fences and rally points, FTP, terrain, the SET_*_TARGET
offboard messages (SET_ATTITUDE_TARGET, SET_POSITION_TARGET_*: the vehicle follows its mission
only), flight termination, compass calibration. MAVSDK reads MISSION_INT from it to choose
MISSION_ITEM_INT over the legacy MISSION_ITEM.

``flight_sw_version`` is the package version in PX4's layout (major, minor, patch, type in the
four bytes from the top; type 255 = release); ``uid`` is the MAVLink system id, so each vehicle
of a fleet has its own and a ground station that keys vehicles by uid keeps them apart.

``EXTENDED_SYS_STATE``: no VTOL state; landed state ``ON_GROUND`` while disarmed ("not under
way") and ``IN_AIR`` while armed (under way: PX4's states have no word for water).
"""

from __future__ import annotations

import re
from importlib import metadata

from pymavlink.dialects.v20 import common as mavlink2

M = mavlink2
PACKAGE = "auv-formation-sitl"
CAPABILITIES = (M.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT
                | M.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
                | M.MAV_PROTOCOL_CAPABILITY_MISSION_INT
                | M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                | M.MAV_PROTOCOL_CAPABILITY_MAVLINK2)
FIRMWARE_RELEASE = 255  # PX4's FIRMWARE_VERSION_TYPE_OFFICIAL


def package_version() -> str:
    try:
        return metadata.version(PACKAGE)
    except metadata.PackageNotFoundError:  # a source tree that was never installed
        return "0.0.0"


def software_version(version: str) -> int:
    """``major.minor.patch`` (extra parts and suffixes ignored) in PX4's uint32 layout."""
    parts = []
    for piece in version.split(".")[:3]:
        digits = re.match(r"\d*", piece).group() or "0"  # "3rc1" -> 3
        parts.append(min(int(digits), 255))
    major, minor, patch = (parts + [0, 0, 0])[:3]
    return major << 24 | minor << 16 | patch << 8 | FIRMWARE_RELEASE


def autopilot_version(mav: mavlink2.MAVLink, sysid: int) -> mavlink2.MAVLink_message:
    version = software_version(package_version())
    return mav.autopilot_version_encode(
        CAPABILITIES, version, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, sysid, [0] * 18)


def extended_sys_state(mav: mavlink2.MAVLink, armed: bool) -> mavlink2.MAVLink_message:
    landed = M.MAV_LANDED_STATE_IN_AIR if armed else M.MAV_LANDED_STATE_ON_GROUND
    return mav.extended_sys_state_encode(M.MAV_VTOL_STATE_UNDEFINED, landed)

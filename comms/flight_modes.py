"""The vehicle's MAVLink identity and its flight modes, PX4's encoding.

A vehicle declares ``MAV_TYPE_SUBMARINE`` and ``MAV_AUTOPILOT_PX4`` in its HEARTBEAT, and its
``custom_mode`` holds PX4's main and sub mode (``main << 16 | sub << 24``, px4_custom_mode.h).
Two modes exist:

==========  ==================================  ==============================================
mode        PX4 main / sub mode                 meaning
==========  ==================================  ==============================================
MANUAL      1 (MANUAL) / 0                      idle: propeller stopped, fins centred
MISSION     4 (AUTO) / 4 (AUTO_MISSION)         following the uploaded mission (the formation)
==========  ==================================  ==============================================

Why PX4's and not ArduSub's numbers under ``MAV_AUTOPILOT_GENERIC`` (the encoding before issue
15): MAVSDK reads ``custom_mode`` as PX4's for every autopilot that is not ArduPilot, and sets
modes (``mission_raw.start_mission()`` is "set flight mode Mission") with PX4's encoding; under
ArduPilot's identity it has no mode table for a submarine at all. pymavlink
(``mode_string_v10``, ``set_mode('MISSION')``), QGroundControl's PX4 plugin and MAVSDK all name
and set PX4's modes. MAVProxy names them (``MISSION``, ``MANUAL``) but its ``mode`` command cannot
set a PX4 vehicle's mode (MAVProxy 1.8.75 passes pymavlink's tuple to ``set_mode``, which fails,
and has no ``AUTO`` for PX4): from MAVProxy, ``mode AUTO`` with the project's MAVProxy module
(gcs_tools.mavproxy_auv, :data:`MODE_NAMES`), else ``mode 4`` (the standard base mode below) or
``long MISSION_START``.

Requests understood (:func:`requested_mode`), from ``MAV_CMD_DO_SET_MODE`` (param1 base mode,
param2 main mode, param3 sub mode) or the legacy ``SET_MODE`` message (base mode, custom mode):

- base mode with ``MAV_MODE_FLAG_CUSTOM_MODE_ENABLED``: the main / sub mode above. PX4's AUTO
  with sub mode 0 (pymavlink ``set_mode_px4(4, ...)`` style) counts as MISSION too; any other
  main or sub mode (POSCTL, AUTO_LOITER...) is refused, naming the two modes there are.
- base mode without it (the standard ``MAV_MODE`` values, e.g. pymavlink ``set_mode_manual``):
  ``MAV_MODE_FLAG_AUTO_ENABLED`` -> MISSION, else ``MAV_MODE_FLAG_MANUAL_INPUT_ENABLED`` -> MANUAL.

The base mode's ``SAFETY_ARMED`` bit never arms or disarms: arming is
``MAV_CMD_COMPONENT_ARM_DISARM`` only.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink2

M = mavlink2
VEHICLE_TYPE = M.MAV_TYPE_SUBMARINE
AUTOPILOT = M.MAV_AUTOPILOT_PX4
PX4_MAIN_MANUAL = 1
PX4_MAIN_AUTO = 4
PX4_SUB_AUTO_MISSION = 4


class FlightMode(enum.Enum):
    """The vehicle's modes; the value is (PX4 main mode, PX4 sub mode)."""

    MANUAL = (PX4_MAIN_MANUAL, 0)
    MISSION = (PX4_MAIN_AUTO, PX4_SUB_AUTO_MISSION)

    @property
    def custom_mode(self) -> int:
        """``HEARTBEAT.custom_mode``: PX4's union (main mode in byte 2, sub mode in byte 3)."""
        main, sub = self.value
        return main << 16 | sub << 24


MODE_HELP = "MISSION (PX4 main 4 / sub 4) or MANUAL (main 1)"
MODE_NAMES = {"AUTO": FlightMode.MISSION, "MISSION": FlightMode.MISSION,
              "MANUAL": FlightMode.MANUAL}
"""What a ground station's user may type for the modes (AUTO: ArduPilot's and MAVProxy's word for
flying the mission; gcs_tools.mavproxy_auv)."""


def set_mode_params(mode: FlightMode) -> tuple[int, int, int]:
    """``MAV_CMD_DO_SET_MODE`` param1-3 that request ``mode``: base mode with
    ``MAV_MODE_FLAG_CUSTOM_MODE_ENABLED``, PX4 main mode, sub mode (as PX4's GCSs send them)."""
    main, sub = mode.value
    return M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, main, sub


@dataclass(frozen=True)
class ModeRefusal:
    """Why a mode request cannot be met: ``malformed`` (not numbers a request can hold:
    MAV_RESULT_DENIED) or a mode this vehicle does not have (MAV_RESULT_UNSUPPORTED)."""

    reason: str
    malformed: bool = False


def mode_name(custom_mode: int) -> str:
    """The name of a ``custom_mode`` as this vehicle sends it (else ``Mode(0x...)``)."""
    main, sub = (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF
    for mode in FlightMode:
        if mode.value == (main, sub):
            return mode.name
    return f"Mode(0x{custom_mode:08x})"


def requested_mode(base_mode: float, main: float = 0.0, sub: float = 0.0
                   ) -> FlightMode | ModeRefusal:
    """The mode a DO_SET_MODE / SET_MODE asks for, or why it cannot be set (see module doc)."""
    if not all(math.isfinite(v) and v == int(v) and 0 <= v <= 255 for v in (base_mode, main, sub)):
        return ModeRefusal(f"mode request {base_mode:g}/{main:g}/{sub:g} not whole numbers in "
                           "0..255", malformed=True)
    base, main_i, sub_i = int(base_mode), int(main), int(sub)
    if base & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
        if main_i == PX4_MAIN_MANUAL:
            return FlightMode.MANUAL
        if main_i == PX4_MAIN_AUTO and sub_i in (0, PX4_SUB_AUTO_MISSION):
            return FlightMode.MISSION
        return ModeRefusal(f"mode main {main_i} sub {sub_i} unsupported: {MODE_HELP}")
    if base & M.MAV_MODE_FLAG_AUTO_ENABLED:
        return FlightMode.MISSION
    if base & M.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED:
        return FlightMode.MANUAL
    return ModeRefusal(f"base mode {base} names no mode: {MODE_HELP}")


def split_custom_mode(custom_mode: int) -> tuple[int, int]:
    """(main, sub) of a SET_MODE ``custom_mode``."""
    return (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF

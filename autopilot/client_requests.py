"""What MAVLink clients (QGroundControl, MAVSDK, MAVProxy, planners) ask of a vehicle beyond
arming and starting: a part of :class:`autopilot.vehicle.Vehicle`.

Commands (``COMMAND_LONG`` or ``COMMAND_INT``, answered with ``COMMAND_ACK``):

=====================================  ========================================================
``MAV_CMD_REQUEST_MESSAGE``            also AUTOPILOT_VERSION (148) and EXTENDED_SYS_STATE (245)
``REQUEST_AUTOPILOT_CAPABILITIES``     AUTOPILOT_VERSION (autopilot.identity)
``MAV_CMD_GET_HOME_POSITION``          HOME_POSITION (the scenario's origin, once known)
``MAV_CMD_DO_SET_MODE``                MISSION / MANUAL (comms.flight_modes)
``MAV_CMD_DO_CHANGE_SPEED``            param2 m/s (-1 none): sets FORM_UD, checked against (3.50)
``MAV_CMD_DO_SET_MISSION_CURRENT``     param1 = item seq (autopilot.mission_plan)
``MAV_CMD_SET_MESSAGE_INTERVAL``       a refusal names the message and says why
=====================================  ========================================================

Messages: ``SET_MODE`` (11, the legacy mode request: answered with a COMMAND_ACK for
``MAV_CMD_DO_SET_MODE``, as PX4 and ArduPilot do); ``MISSION_SET_CURRENT`` (answered with
``MISSION_CURRENT``); ``REQUEST_DATA_STREAM`` (66, ArduPilot's stream rates) is refused visibly: a
``STATUSTEXT`` to that ground station, once per address, that names ``SET_MESSAGE_INTERVAL``
(PX4 ignores it silently; its groups do not match this vehicle's streams).

Current item, for the formation: every vehicle's tracker jumps to the segment of the item (its
reference point follows that segment from where it is now: xi = S_k + x_p), and the along-path
positions the vehicles exchange are then all measured on the new segment. So the ground station
must send it to every vehicle of the formation (as it uploads one mission to all), e.g. one
``MISSION_SET_CURRENT`` per vehicle; a vehicle that jumps alone looks, to its neighbours, far
ahead or behind, and the coordination law (3.51) slows or hurries them by at most ``FORM_A``.
"""

from __future__ import annotations

import math
from typing import Protocol

from pymavlink.dialects.v20 import common as mavlink2

from autopilot.arming import speed_problem
from autopilot.control_step import ControlStep
from autopilot.gcs_link import GcsLink
from autopilot.mission import Mission
from autopilot.mission_plan import SPEED_NO_CHANGE
from autopilot.params import ParamStore
from comms.flight_modes import FlightMode, ModeRefusal, requested_mode, split_custom_mode

M = mavlink2
Result = tuple[int, str | None]


class Replies(Protocol):
    """The messages a request is answered with (autopilot.telemetry_sender.TelemetrySender)."""

    def request_message(self, msg_id: int) -> Result: ...
    def send_identity(self, msg_id: int) -> Result: ...
    def mission_current(self) -> mavlink2.MAVLink_message: ...


class VehicleControls(Protocol):
    """What the requests read and act on (autopilot.vehicle.Vehicle)."""

    params: ParamStore
    gcs: GcsLink | None
    mission: Mission
    control: ControlStep
    auto: bool
    telemetry: Replies

    def status(self, text: str, severity: int = M.MAV_SEVERITY_INFO) -> None: ...
    def start(self) -> Result: ...
    def refresh(self) -> None: ...
    def update_mission_speed(self, xi: float) -> None: ...


class ClientRequests:
    """The commands and messages of the table above, for ``vehicle``."""

    def __init__(self, vehicle: VehicleControls) -> None:
        self.vehicle = vehicle

    def client_command(self, cmd: int, prm: tuple[float, ...]) -> Result | None:
        """The result of a command handled here, None for the vehicle's own."""
        replies = self.vehicle.telemetry
        if cmd == M.MAV_CMD_REQUEST_MESSAGE and _param(prm, 0) in (
                M.MAVLINK_MSG_ID_AUTOPILOT_VERSION, M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE):
            return replies.send_identity(int(_param(prm, 0)))
        if cmd == M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            if _param(prm, 0) != 1.0:
                return M.MAV_RESULT_DENIED, "capabilities request: param1 must be 1"
            return replies.send_identity(M.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
        if cmd == M.MAV_CMD_GET_HOME_POSITION:
            return replies.request_message(M.MAVLINK_MSG_ID_HOME_POSITION)
        if cmd == M.MAV_CMD_DO_SET_MODE:
            return self.set_mode(_param(prm, 0), _param(prm, 1), _param(prm, 2))
        if cmd == M.MAV_CMD_DO_CHANGE_SPEED:
            return self.change_speed(_param(prm, 0), _param(prm, 1))
        if cmd == M.MAV_CMD_DO_SET_MISSION_CURRENT:
            return self.set_current(_param(prm, 0))
        return None

    def client_message(self, msg: mavlink2.MAVLink_message) -> Result | None:
        """SET_MODE / MISSION_SET_CURRENT: the result to acknowledge (SET_MODE only)."""
        mid = msg.get_msgId()
        if mid == M.MAVLINK_MSG_ID_SET_MODE:
            main, sub = split_custom_mode(msg.custom_mode)
            return self.set_mode(float(msg.base_mode), float(main), float(sub))
        if mid == M.MAVLINK_MSG_ID_MISSION_SET_CURRENT:
            result, reason = self.set_current(float(msg.seq))
            if reason:
                self.vehicle.status(reason, M.MAV_SEVERITY_INFO if result == M.MAV_RESULT_ACCEPTED
                                    else M.MAV_SEVERITY_WARNING)
        return None

    # ------------------------------------------------------------------ modes
    def set_mode(self, base: float, main: float, sub: float) -> Result:
        mode = requested_mode(base, main, sub)
        if isinstance(mode, ModeRefusal):
            result = M.MAV_RESULT_DENIED if mode.malformed else M.MAV_RESULT_UNSUPPORTED
            return result, f"Mode refused: {mode.reason}"
        v = self.vehicle
        if mode is FlightMode.MISSION:
            if v.auto:
                return M.MAV_RESULT_ACCEPTED, None  # flying the mission already: no restart
            return v.start()
        v.auto = False
        return M.MAV_RESULT_ACCEPTED, "mode MANUAL"

    # ------------------------------------------------------------------ speed
    def change_speed(self, kind: float, speed: float) -> Result:
        if kind not in (0.0, 1.0) or not math.isfinite(speed):
            return M.MAV_RESULT_DENIED, (f"Speed change refused: type {kind:g}, speed {speed:g} "
                                         "(type 0 or 1, speed in m/s)")
        if speed == SPEED_NO_CHANGE:
            return M.MAV_RESULT_ACCEPTED, None
        v = self.vehicle
        problem = speed_problem(v.params, speed)
        if problem is not None:
            return M.MAV_RESULT_DENIED, f"Speed change refused: {problem}"
        reason = v.params.set("FORM_UD", speed)
        if reason is not None:
            return M.MAV_RESULT_DENIED, f"Speed change refused: {reason}"
        v.mission.speed = None  # the command holds until the next speed item is reached
        v.refresh()
        if v.gcs is not None:
            v.gcs.announce_param("FORM_UD")
        return M.MAV_RESULT_ACCEPTED, f"FORM_UD = {speed:g} m/s"

    # ------------------------------------------------------------------ current item
    def set_current(self, seq_f: float) -> Result:
        v = self.vehicle
        k = v.mission.set_current(seq_f)
        if isinstance(k, str):
            return M.MAV_RESULT_DENIED, f"Set current refused: {k}"
        tracker = v.control.tracker
        if tracker is not None and v.auto:
            tracker.reset(k)
            v.update_mission_speed(-math.inf)
        if v.gcs is not None:
            v.gcs.broadcast(v.telemetry.mission_current())
        seq = int(seq_f)
        return M.MAV_RESULT_ACCEPTED, f"Current item {seq}: segment {k}"


def command_param(prm: tuple[float, ...], k: int) -> float:
    """Command parameter k (0-based); a short tuple (an in-process caller) reads as 0."""
    return float(prm[k]) if k < len(prm) else 0.0


_param = command_param

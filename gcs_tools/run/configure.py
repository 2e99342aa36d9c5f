"""Configuring one vehicle over its link: the mission uploaded and read back, the scenario's
parameters (:func:`scenario.parameters.vehicle_parameters`) set and read back, then armed,
retrying while the vehicle says the refusal is temporary."""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Sequence

from pymavlink.dialects.v20 import common as mavlink

from comms.mission_item import LOCAL_INT_SCALE, MissionItem
from gcs_tools.link.client import CommandError, VehicleLink
from gcs_tools.link.protocols import float32
from gcs_tools.run.options import POLL_PERIOD, RunFailed
from scenario.model import Scenario
from scenario.parameters import vehicle_parameters

ARM_RETRY_TIME = 60.0  # wall s to keep retrying an arm refused as temporary (e.g. no state from
# the plant yet: its start-up, imports and compiled-code cache, took over 10 s on a loaded machine)

log = logging.getLogger("mission")


def mission_mismatch(sent: Sequence[Sequence[float]], got: Sequence[MissionItem]) -> str | None:
    """Why the read-back mission differs from the uploaded waypoints (None: equal).

    x, y travel as int32 of metres * 1e4 (half a step of rounding) and z as float32.
    """
    if len(got) != len(sent):
        return f"{len(got)} items read back, {len(sent)} uploaded"
    tol_xy = 0.5 / LOCAL_INT_SCALE + 1e-9
    for k, (p, item) in enumerate(zip(sent, got, strict=True)):
        if item.frame != mavlink.MAV_FRAME_LOCAL_NED:
            return f"item {k}: frame {item.frame}, expected MAV_FRAME_LOCAL_NED"
        if item.command != mavlink.MAV_CMD_NAV_WAYPOINT:
            return f"item {k}: command {item.command}, expected MAV_CMD_NAV_WAYPOINT"
        close = (
            abs(item.x - p[0]) <= tol_xy
            and abs(item.y - p[1]) <= tol_xy
            and abs(item.z - float32(p[2])) <= 1e-6 * max(1.0, abs(p[2]))
        )
        if not close:
            return f"item {k}: ({item.x:g}, {item.y:g}, {item.z:g}), expected {tuple(p)}"
    return None


def configure_vehicle(link: VehicleLink, scenario: Scenario, check: Callable[[], None]) -> str:
    """Upload and read back the vehicle's mission and parameters; ``check`` raises if a
    process died meanwhile. Returns the line that reports it done."""
    j = link.sysid
    path = scenario.path
    link.upload_mission(path)
    why = mission_mismatch(path, link.download_mission())
    if why is not None:
        raise RunFailed(f"vehicle {j}: mission read back differs: {why}")
    params = vehicle_parameters(scenario, j)
    for name, value in params:
        log.debug("vehicle %d: set %s = %r", j, name, value)
        link.set_param(name, value)
        got = link.get_param(name)
        if got != float32(value):
            raise RunFailed(f"vehicle {j}: {name} reads back {got:g}, set {value:g}")
    check()
    return f"vehicle {j}: mission of {len(path)} waypoints and {len(params)} parameters OK"


def arm_vehicle(link: VehicleLink, check: Callable[[], None], hint: str = "") -> None:
    """Arm, retrying while the vehicle says the refusal is temporary (no sensor data yet);
    ``hint`` follows the error if it never arms."""
    deadline = time.monotonic() + ARM_RETRY_TIME
    while True:
        try:
            link.arm()
            return
        except CommandError as e:
            if e.result != mavlink.MAV_RESULT_TEMPORARILY_REJECTED:
                raise
            if time.monotonic() > deadline:
                raise RunFailed(f"{e} (still after {ARM_RETRY_TIME:g} s){hint}") from None
        check()
        time.sleep(POLL_PERIOD)

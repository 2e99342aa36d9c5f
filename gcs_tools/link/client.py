"""A small pymavlink GCS client for one vehicle (MAVLink 2, common dialect): the transport
(:mod:`gcs_tools.link.transport`: UDP, heartbeats, the receive thread, the tlog, listeners) with
the mission, parameter and command clients (:mod:`gcs_tools.link.protocols`) on top.

:class:`VehicleLink` is what the tools use: one object per vehicle, the transport's methods
and the protocols' steps (``upload_mission``, ``set_param``, ``arm`` ...). Every failure is
a :class:`LinkError` naming the vehicle and the step.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence

from comms.mission_item import MissionItem
from gcs_tools.link.protocols import (
    CommandClient,
    CommandError,
    MissionClient,
    MissionError,
    ParamClient,
    ParamRefused,
)
from gcs_tools.link.transport import (
    GCS_COMPID,
    GCS_SYSID,
    LinkError,
    LinkTimeout,
    MavlinkTransport,
    message_ids,
)

__all__ = [
    "GCS_COMPID", "GCS_SYSID", "CommandError", "LinkError", "LinkTimeout", "MissionError",
    "ParamRefused", "VehicleLink", "message_ids",
]  # fmt: skip


class VehicleLink(MavlinkTransport):
    """GCS side of the MAVLink link to the autopilot of vehicle ``sysid``: the transport,
    and the protocol clients as ``missions``, ``parameters`` and ``commands``."""

    @functools.cached_property
    def missions(self) -> MissionClient:
        return MissionClient(self)

    @functools.cached_property
    def parameters(self) -> ParamClient:
        return ParamClient(self)

    @functools.cached_property
    def commands(self) -> CommandClient:
        return CommandClient(self)

    def upload_mission(self, waypoints_ned: Sequence[Sequence[float]]) -> None:
        """Upload NED waypoints (m) as the mission (:meth:`MissionClient.upload`)."""
        self.missions.upload(waypoints_ned)

    def download_mission(self) -> list[MissionItem]:
        """Read the mission back (:meth:`MissionClient.download`)."""
        return self.missions.download()

    def set_param(self, name: str, value: float) -> float:
        """Set a parameter and check its echo (:meth:`ParamClient.set`)."""
        return self.parameters.set(name, value)

    def get_param(self, name: str) -> float:
        """Read a parameter (:meth:`ParamClient.get`)."""
        return self.parameters.get(name)

    def arm(self) -> None:
        self.commands.arm()

    def disarm(self) -> None:
        self.commands.disarm()

    def start_mission(self) -> None:
        self.commands.start_mission()

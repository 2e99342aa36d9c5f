"""Supervision of a vehicle's two links, the plant's sensor data and the ground stations, on their
two clocks (the watches and their timeouts are autopilot.failsafe): what is reported, and when
the vehicle must disarm.
"""

from __future__ import annotations

from collections.abc import Callable

from pymavlink.dialects.v20 import common as mavlink2

from autopilot.failsafe import GCS_MIN_WALL, GCS_TIMEOUT, PLANT_TIMEOUT, LinkWatch

M = mavlink2
Status = Callable[[str, int], None]  # a STATUSTEXT: text, MAV_SEVERITY


class LinkSupervisor:
    """The plant and GCS link watches of one vehicle; reports go to ``status``."""

    def __init__(self, status: Status, plant_timeout: float = PLANT_TIMEOUT) -> None:
        self.status = status
        self.plant = LinkWatch(0.0, plant_timeout)
        self.gcs = LinkWatch(GCS_TIMEOUT, GCS_MIN_WALL)

    def plant_lost(self, t: float, wall: float, last_sample_wall: float | None,
                   armed: bool) -> bool:
        """True once, when the plant's sensor data stop (the vehicle must disarm and drop its
        navigation state); ``last_sample_wall``: wall time of the newest sample (None before
        the first). Says when the data come back."""
        watch = self.plant
        if last_sample_wall is not None and last_sample_wall != watch.last_wall:
            outage = watch.contact(t, last_sample_wall)
            if outage is not None:
                self.status(f"Sensor data back after {outage[1]:.1f} s wall", M.MAV_SEVERITY_INFO)
        if not watch.check(t, wall):
            return False
        self.status(f"Plant lost: no sensor data {wall - (watch.last_wall or wall):.1f} s wall"
                    + (": disarmed" if armed else ""), M.MAV_SEVERITY_CRITICAL)
        return True

    def watch_gcs(self, t: float, wall: float, last_contact: float | None,
                  running: bool) -> None:
        """Report a GCS link lost or regained (the mission continues either way: failsafe)."""
        watch = self.gcs
        if last_contact is not None and last_contact != watch.last_wall:
            outage = watch.contact(t, last_contact)
            if outage is not None:
                self.status(f"GCS link regained after {outage[0]:.1f} s sim, {outage[1]:.1f} s "
                            "wall", M.MAV_SEVERITY_INFO)
        if watch.check(t, wall):
            action = "continuing mission" if running else "vehicle idle"
            self.status(f"GCS link lost ({t - (watch.last_sim or 0.0):.1f} s sim): {action}",
                        M.MAV_SEVERITY_WARNING)

"""The USBL fix's way from the station to the vehicle: the scenario's acoustic link, in the plant.

A stand-in until the acoustic medium lives in the simulated world, kept to one
small class that the medium can take over: each fix is one packet from the station (sender
id 0) to vehicle j, decided by the same link model the vehicles' own packets use
(comms.link_model.ReceivingLink, or comms.acoustic.link.AcousticReceivingLink with its
medium) at the TRUE station-vehicle range: its loss, its max range, and its travel time
range / c (+ the frame's airtime with the acoustic model). Seeded from (comms.seed, 0, j),
so a run is reproducible and the vehicles' own links draw what they always drew.
"""

from __future__ import annotations

from comms.acoustic.link import AcousticReceivingLink, medium_for
from comms.config import LinkConfig
from comms.link_model import SOUND_SPEED, ReceivingLink

STATION_ID = 0  # the link's sender id: no vehicle has it (vehicle ids are 1..)


class UsblLink:
    """Station -> vehicle ``receiver``: when (if ever) a fix sent at t arrives."""

    def __init__(self, config: LinkConfig, receiver: int) -> None:
        medium = medium_for(config)
        self._link: ReceivingLink = (
            ReceivingLink(config, STATION_ID, receiver) if medium is None
            else AcousticReceivingLink(config, STATION_ID, receiver, medium))
        self._acoustic = medium is not None
        self._airtime = config.airtime
        self.sent = 0
        self.delivered = 0

    def arrival(self, t_sent: float, station: tuple[float, float, float],
                vehicle: tuple[float, float, float]) -> float | None:
        """Simulated s the fix sent at ``t_sent`` reaches the vehicle, or None (lost, out
        of range)."""
        self.sent += 1
        d = self._link.decide(t_sent, station, vehicle)
        if d is None or not self._link.survives(d):
            return None
        self.delivered += 1
        if self._acoustic:
            return d.due
        return t_sent + self._range(station, vehicle) / SOUND_SPEED + self._airtime

    @staticmethod
    def _range(a: tuple[float, float, float], b: tuple[float, float, float]) -> float:
        return sum((x - y) ** 2 for x, y in zip(a, b, strict=True)) ** 0.5

    @property
    def stats(self) -> dict[str, int]:
        """Fixes sent, delivered, lost (loss model) and out of range."""
        return {"sent": self.sent, "delivered": self.delivered, "lost": self._link.lost,
                "out_of_range": self._link.out_of_range}

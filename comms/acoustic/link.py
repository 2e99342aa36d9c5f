"""The receiving link of the acoustic model: per packet, range -> PER draw, delay, and the
receiver's medium (half-duplex, collisions), in simulated time and from the seeded stream.

:class:`AcousticReceivingLink` replaces comms.link_model.ReceivingLink's loss draw: a packet from
range d is lost with probability PER(d) (comms.acoustic.physics.LinkBudget), one uniform draw per
packet in range or not (as ReceivingLink: the stream does not depend on the geometry), and is due
when its reception ends, t_s + d / c + airtime. Packets beyond max_range (default: the reach,
PER > 1 - 1e-6) are out of range and are not heard at all. Every packet in range is registered
in the receiver's :class:`comms.acoustic.mac.Medium` as interference; when it is due,
:meth:`survives` asks the medium for half-duplex and collisions, then applies the PER draw, so a
lost packet is counted under one cause, in that order: half_duplex, collision, lost (SNR).
"""

from __future__ import annotations

import math

from comms.acoustic.mac import Frame, Medium, effective_max_range
from comms.acoustic.physics import LinkBudget, airtime_s, transmission_loss_db
from comms.config import AcousticConfig, LinkConfig
from comms.link_model import Delivery, LinkStats, ReceivingLink


def medium_for(config: LinkConfig) -> Medium | None:
    """The receiver's medium of the acoustic model (None for the other loss models)."""
    acoustic = config.loss.acoustic
    if acoustic is None:
        return None
    return Medium(airtime_s(acoustic), acoustic.capture_db)


class AcousticReceivingLink(ReceivingLink):
    """Sender -> receiver over the acoustic channel (module docstring)."""

    def __init__(self, config: LinkConfig, sender: int, receiver: int, medium: Medium) -> None:
        super().__init__(config, sender, receiver)
        acoustic = config.loss.acoustic
        assert isinstance(acoustic, AcousticConfig)
        self._acoustic = acoustic
        self._medium = medium
        self._reach = effective_max_range(config)
        self._c = acoustic.sound_speed_m_s
        self._t_air = airtime_s(acoustic)
        # Packets in flight by send time (the channel may re-time their Delivery; a replay
        # shares a send time, hence the lists): frame, lost to the SNR draw.
        self._frames: dict[float, list[tuple[Frame, bool]]] = {}
        self.collision = 0
        self.half_duplex = 0

    def decide(self, t_sent: float, sender_pos: tuple[float, float, float],
               receiver_pos: tuple[float, float, float]) -> Delivery | None:
        u = self._rng.random()
        distance = math.dist(sender_pos, receiver_pos)
        if distance > self._reach:
            self.out_of_range += 1
            return None
        start = t_sent + distance / self._c
        delivery = Delivery(t_sent, start + self._t_air, distance)
        frame = Frame(self.sender, t_sent, start, delivery.due,
                      -transmission_loss_db(distance, self._acoustic.frequency_khz,
                                            self._acoustic.spreading))
        self._medium.heard(frame)
        snr_lost = u < LinkBudget.at(self._acoustic, distance).per
        self._frames.setdefault(t_sent, []).append((frame, snr_lost))
        return delivery

    def survives(self, delivery: Delivery) -> bool:
        waiting = self._frames[delivery.t_sent]
        frame, snr_lost = waiting.pop(0)
        if not waiting:
            del self._frames[delivery.t_sent]
        cause = self._medium.fate(frame)
        if cause == "half_duplex":
            self.half_duplex += 1
        elif cause == "collision":
            self.collision += 1
        elif snr_lost:
            self.lost += 1
        else:
            return True
        return False

    def stats(self, t_now: float) -> LinkStats:
        base = super().stats(t_now)
        return LinkStats(base.delivered, base.lost, base.out_of_range, base.late,
                         base.newest_age, self.collision, self.half_duplex)

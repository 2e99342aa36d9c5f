"""Channel access and the receiver's medium: ALOHA's schedule, the TDMA sizing check, and
half-duplex modems and collisions at a receiver (pure: simulated time only, seeded draws).

**ALOHA** (``comms.mac: aloha``, comms.schedule.AlohaSchedule): vehicle k broadcasts once per
period P, its m-th frame at t = m P + u_m (P - T) with u_m uniform in [0, 1) and T the airtime,
drawn from its own generator seeded (seed, k, ALOHA_STREAM): unslotted, each vehicle at its own
random instant of every period, and never while its previous frame is still on the air (a modem
has one transmitter: consecutive frames are at least T apart).

**Medium** (:class:`Medium`, one per receiver): a frame sent at t_s from range d occupies the
receiver over [t_s + d/c, t_s + d/c + T], T the airtime. It is lost at this receiver, in this
order of causes, if (1) the receiver transmitted during any part of it (``half_duplex``: an
acoustic modem cannot hear while it sends), (2) another frame it heard overlaps it (``collision``;
with ``capture_db`` the frame survives if it arrives that many dB above every overlapping one,
levels SL - TL(d)). Every frame within max_range counts as interference, whether or not it is
itself received (its energy reaches the hydrophone all the same); frames from vehicles the
receiver does not listen to (not linked to it) are not seen, so a sparse linkage graph
underestimates collisions.

The collision and half-duplex rates ALOHA should give (an analytic model the tests check the
medium against) are tests/helpers/aloha.py's. With TDMA slots sized by :func:`check_tdma`,
frames never overlap.
"""

from __future__ import annotations

from dataclasses import dataclass

from comms.acoustic.physics import airtime_s, reach_m
from comms.config import ConfigError, LinkConfig
from comms.schedule import airtime_of


def effective_max_range(config: LinkConfig) -> float:
    """comms.max_range, or for the acoustic model the reach of its link budget
    (comms.acoustic.physics.reach_m)."""
    if config.max_range is not None:
        return config.max_range
    assert config.loss.acoustic is not None
    return reach_m(config.loss.acoustic)


def check_tdma(config: LinkConfig, n_vehicles: int, prefix: str = "comms") -> None:
    """With the acoustic model and TDMA, the slot period / n must hold airtime + the largest
    propagation delay (max_range / c) + guard; with ALOHA the period must exceed the airtime.
    ConfigError naming ``comms.period`` if not."""
    acoustic = config.loss.acoustic
    if config.mac == "aloha":
        if airtime_of(config) >= config.period:
            raise ConfigError(f"{prefix}.period", f"must exceed a frame's airtime "
                              f"({airtime_of(config):.3g} s) for ALOHA, got {config.period:g}")
        return
    if acoustic is None or n_vehicles < 2:
        return
    slot = config.period / n_vehicles
    t_air = airtime_s(acoustic)
    max_range = effective_max_range(config)
    delay = max_range / acoustic.sound_speed_m_s
    need = t_air + delay + config.guard
    if slot < need:
        raise ConfigError(
            f"{prefix}.period",
            f"TDMA slot {slot:.3g} s (period {config.period:g} s / {n_vehicles} vehicles) is "
            f"shorter than airtime {t_air:.3g} s + propagation delay {delay:.3g} s (max_range "
            f"{max_range:.0f} m) + guard {config.guard:g} s = {need:.3g} s: lengthen the "
            f"period to >= {need * n_vehicles:.3g} s, set a smaller comms.max_range, or use "
            "comms.mac: aloha")


@dataclass(frozen=True, slots=True)
class Frame:
    """A frame as the receiver hears it: [start, end] of simulated time, level in dB re the
    source level (-TL)."""

    sender: int
    t_sent: float
    start: float
    end: float
    level_db: float


class Medium:
    """One receiver's acoustic medium: its own transmissions and the frames it heard."""

    def __init__(self, airtime: float, capture_db: float | None, keep: float = 10.0) -> None:
        self.airtime = airtime
        self.capture_db = capture_db
        self._keep = keep + 2.0 * airtime  # s of history kept behind the newest event
        self._own: list[float] = []  # start times of own frames
        self._heard: list[Frame] = []

    def transmitted(self, t0: float) -> None:
        self._own.append(t0)
        self._prune(t0)

    def heard(self, frame: Frame) -> None:
        self._heard.append(frame)
        self._prune(frame.start)

    def _prune(self, t_now: float) -> None:
        # Frames come in roughly in time order: the oldest first says when to sweep.
        horizon = t_now - self._keep
        if self._own and self._own[0] < horizon:
            self._own = [t for t in self._own if t >= horizon]
        if self._heard and (self._heard[0].end < horizon or len(self._heard) > 1024):
            self._heard = [f for f in self._heard if f.end >= horizon]

    def fate(self, frame: Frame) -> str | None:
        """``half_duplex``, ``collision`` or None (the medium let it through)."""
        t_air = self.airtime
        for t0 in self._own:
            if t0 < frame.end and frame.start < t0 + t_air:
                return "half_duplex"
        for other in self._heard:
            if other.start < frame.end and frame.start < other.end and not (
                    other.sender == frame.sender and other.t_sent == frame.t_sent):
                if self.capture_db is None or frame.level_db < other.level_db + self.capture_db:
                    return "collision"
        return None

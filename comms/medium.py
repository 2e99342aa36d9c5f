"""The acoustic medium of the simulated world: every packet's fate at every receiver, decided
once, in simulated time, from the true positions (pure: no clock, no socket).

The vehicles only hand packets to their modems (comms.modem); the medium, run beside the plant
(plant_sim.medium_link, or bench.inprocess in one process), takes each transmitted packet with
its sender's true position, and for every receiver draws its fate with today's link models:
the loss model (comms.link_model: none, Bernoulli, Gilbert-Elliott), maximum range, latency
(fixed, or range / sound speed + airtime), the blackout windows, and with ``comms.loss.model:
acoustic`` the link budget's packet error at the true range, the propagation delay and the
receiver's half-duplex modem and collisions (comms.acoustic). Each link (sender, receiver)
draws from its own generator seeded (seed, sender, receiver), one draw per packet in the
sender's order: the same fates as when each receiver drew them, now from true positions.

When: a packet sent at t_s has its fate drawn at the first
step at or after t_s + lag, lag = max(L_min, step), with the receiver's true position of that
step, and a surviving one is due at the first step at or after max(t_s + latency, t_s + step).
Each :meth:`Medium.step` returns the :class:`comms.payload.Record` of every fate settled at that
step, per receiver: a delivered packet (its bytes, the step it is due at and the instant its
reception ended) or a lost one with its cause, at the step the old per-receiver counters moved
(out of range, blackout and the loss draw when drawn; half-duplex, collision and the SNR's
packet error of the acoustic model when due).

Fixed stations (e.g. a USBL transceiver, :meth:`Medium.transmit` with ``receivers``): a packet
from a station id outside the fleet, at a fixed position, to the vehicles named; the same loss,
range, travel time, half-duplex and collisions apply (a station frame is interference for every
vehicle in range). A station does not receive (its own modem is not simulated).

Admission (:meth:`Medium.admit`, before a vehicle's packet is transmitted): the bytes on a
vehicle's key must decode (``bad``), must not lie in the future of the medium's clock by more
than ``FUTURE_SLACK`` (``future``), and their seq must not run ahead of the sender's newest by
more than the broadcasts its time allows (``implausible``); a refused packet becomes a record of
that cause for every other vehicle, so the receivers' ``lnk_rej`` still counts it. Replays (seq
not newer) pass: the receiver's estimator drops them (autopilot.neighbours).
"""

from __future__ import annotations

import heapq
import itertools
import math
from collections.abc import Iterable, Mapping, Sequence

from comms.acoustic.link import AcousticReceivingLink, medium_for
from comms.acoustic.mac import check_tdma
from comms.config import LinkConfig
from comms.link_model import Delivery, ReceivingLink
from comms.payload import Payload, Record, decode, encode_records

SLACK = 5e-4
"""s: sample times travel in whole milliseconds; step times come from integer microseconds."""
FUTURE_SLACK = 1.0
"""s of simulated time a packet may be ahead of the medium's clock (in lockstep it never is; in
real time a vehicle may lead the plant's loop by a few control periods)."""
SEQ_SLACK = 2
"""broadcasts a sender may be ahead of its time (a slot fires at the first step at or after it,
so a jittery step can put two broadcasts closer than one period)."""

Position = tuple[float, float, float]
_CAUSES = ("half_duplex", "collision", "lost")  # the order comms.acoustic.link counts them in


def _counters(link: ReceivingLink) -> tuple[int, int, int]:
    return (getattr(link, "half_duplex", 0), getattr(link, "collision", 0), link.lost)


class Medium:
    """The medium of one fleet (module docstring). ``vehicle_ids``: the receivers."""

    def __init__(self, config: LinkConfig, vehicle_ids: Iterable[int], step: float) -> None:
        self.config = config
        self.vehicles = tuple(sorted(set(vehicle_ids)))
        self.deaf_to: dict[int, frozenset[int]] | None = None  # Relay's address filters
        check_tdma(config, len(self.vehicles))
        self.dt = step
        min_latency = config.airtime if config.range_latency else float(config.latency)
        self.lag = max(min_latency, step)
        self._acoustic = config.loss.acoustic is not None
        # One receiver medium (half-duplex, collisions) per vehicle with the acoustic model.
        self._media = {j: medium_for(config) for j in self.vehicles} if self._acoustic else {}
        self._links: dict[tuple[int, int], ReceivingLink] = {}
        self._blackout = tuple(config.blackout)
        self._period_ms = config.period * 1000.0
        self._newest: dict[int, tuple[int, int]] = {}  # sender -> (seq, t_ms) newest in time
        # Packets in, fates not drawn: (t_s + lag, order, sender, t_s, data, position, receivers)
        self._pending: list[tuple[float, int, int, float, bytes, Position, tuple[int, ...]]] = []
        # Drawn, not yet due: (due, order, receiver, sender, data, delivery, arrival)
        self._due: list[tuple[float, int, int, int, bytes, Delivery, float]] = []
        self._refused: list[tuple[int, str, float]] = []  # (sender, cause, t) for the next step
        self._order = itertools.count()
        self.transmitted = 0
        self.unknown_sender = 0

    # -- the links ----------------------------------------------------------------------------
    def _link(self, sender: int, receiver: int) -> ReceivingLink:
        link = self._links.get((sender, receiver))
        if link is None:
            link = (AcousticReceivingLink(self.config, sender, receiver, self._media[receiver])
                    if self._acoustic else ReceivingLink(self.config, sender, receiver))
            self._links[(sender, receiver)] = link
        return link

    # -- packets in ---------------------------------------------------------------------------
    def admit(self, sender: int, data: bytes, t_now: float) -> Payload | None:
        """A vehicle's packet as its key carried it: the payload, or None if refused (bad,
        future or implausible: module docstring; its records go out at the next step)."""
        if sender not in self.vehicles:
            self.unknown_sender += 1
            return None
        try:
            payload = decode(data)
        except ValueError:
            self._refused.append((sender, "bad", t_now))
            return None
        if payload.t > t_now + FUTURE_SLACK:
            self._refused.append((sender, "future", t_now))
            return None
        newest = self._newest.get(sender)
        if newest is not None:
            seq0, t0_ms = newest
            if payload.seq <= seq0:
                return payload  # a replay or a restarted sender: the estimator's to judge
            if payload.seq - seq0 > (payload.t_ms - t0_ms) / self._period_ms + SEQ_SLACK:
                self._refused.append((sender, "implausible", t_now))
                return None
        self._newest[sender] = (payload.seq, payload.t_ms)
        return payload

    def transmit(self, sender: int, t_sent: float, data: bytes, position: Position,
                 receivers: Sequence[int] | None = None) -> None:
        """A frame leaves ``sender`` (a vehicle, or a fixed station) at simulated ``t_sent``
        from its true ``position``, for ``receivers`` (default: every other vehicle)."""
        to = tuple(j for j in (self.vehicles if receivers is None else receivers)
                   if j != sender and j in self.vehicles)
        if self.deaf_to is not None and sender in self.vehicles:
            # Without the acoustic model a frame a receiver ignores changes nothing of its other
            # links (each link draws from its own generator): its fate need not be drawn.
            to = tuple(j for j in to if sender not in self.deaf_to[j])
        if sender in self._media:
            self._media[sender].transmitted(t_sent)  # its own modem is deaf meanwhile
        self.transmitted += 1
        heapq.heappush(self._pending, (t_sent + self.lag, next(self._order), sender, t_sent,
                                       data, position, to))

    # -- fates --------------------------------------------------------------------------------
    def step(self, t: float, positions: Mapping[int, Position]) -> dict[int, list[Record]]:
        """The records settled at step t, per receiver (``positions``: every vehicle's true
        position now)."""
        out: dict[int, list[Record]] = {}
        t_us = round(t * 1e6)
        for sender, cause, _t in self._refused:
            for j in self.vehicles:
                if j != sender:
                    out.setdefault(j, []).append(Record(sender, cause, t_us, math.nan, _t, b""))
        self._refused.clear()
        pending = self._pending
        while pending and pending[0][0] <= t + SLACK:
            _key, _n, sender, t_sent, data, pos, to = heapq.heappop(pending)
            blacked = any(t0 <= t_sent < t1 for t0, t1 in self._blackout)
            for j in to:
                link = self._link(sender, j)
                if blacked:
                    out.setdefault(j, []).append(Record(sender, "blackout", t_us, math.nan,
                                                        t_sent, b""))
                    continue
                before = (link.lost, link.out_of_range)
                delivery = link.decide(t_sent, pos, positions[j])
                if delivery is None:
                    cause = "lost" if link.lost != before[0] else "out_of_range"
                    out.setdefault(j, []).append(Record(sender, cause, t_us, math.nan, t_sent,
                                                        b""))
                    continue
                due = max(delivery.due, t_sent + self.dt)
                if self.dt > 0.0:
                    due = math.ceil((due - SLACK) / self.dt) * self.dt
                heapq.heappush(self._due, (due, next(self._order), j, sender, data,
                                           Delivery(delivery.t_sent, due, delivery.range),
                                           delivery.due))
        heap = self._due
        while heap and heap[0][0] <= t + SLACK:
            due, _n, j, sender, data, delivery, arrival = heapq.heappop(heap)
            link = self._link(sender, j)
            before = _counters(link)
            if not link.survives(delivery):
                after = _counters(link)
                cause = next(c for c, b, a in zip(_CAUSES, before, after, strict=True) if a != b)
                out.setdefault(j, []).append(Record(sender, cause, t_us, math.nan,
                                                    delivery.t_sent, b""))
                continue
            link.handed_over(t, delivery, SLACK)
            out.setdefault(j, []).append(Record(sender, "delivered", round(due * 1e6), arrival,
                                                delivery.t_sent, data))
        return out

    def idle_at(self, t: float) -> bool:
        """True if :meth:`step` at t would settle nothing (it need not be called)."""
        return (not self._refused and (not self._pending or self._pending[0][0] > t + SLACK)
                and (not self._due or self._due[0][0] > t + SLACK))

    @property
    def in_flight(self) -> int:
        return len(self._pending) + len(self._due)


class Relay:
    """What every transport of the medium does around it (plant_sim.medium_link over Zenoh,
    comms.memory_network.MemoryNetwork in one process): vehicles' packets in (admitted, then
    transmitted from the sender's true position), each step's records out as one encoded batch
    per receiver, and the count of records sent to each receiver so far (the ``rx_due`` the
    plant's state carries) and of packets taken from each sender (what its ``tx_count`` is
    compared with).

    ``listeners`` ({receiver: the vehicles it listens to}, None: every one): the modems' address
    filters. Every fate is still drawn for every receiver (a frame a receiver ignores still
    collides with the ones it wants, and each link keeps its own draws), but a receiver is sent
    only the records of the vehicles it listens to (and of fixed stations): in a ring of 30 the
    records of the 27 others would cost each vehicle a batch every control step."""

    def __init__(self, medium: Medium,
                 listeners: Mapping[int, Iterable[int]] | None = None) -> None:
        self.medium = medium
        self.taken = dict.fromkeys(medium.vehicles, 0)
        self.sent_to = dict.fromkeys(medium.vehicles, 0)
        self.listeners = (None if listeners is None else
                          {j: frozenset(listeners.get(j, ())) for j in medium.vehicles})
        if self.listeners is not None and medium.config.loss.acoustic is None:
            medium.deaf_to = {j: frozenset(medium.vehicles) - heard
                              for j, heard in self.listeners.items()}

    def take(self, sender: int, data: bytes, t_now: float,
             positions: Mapping[int, Position]) -> None:
        """One packet from ``sender``'s key at the medium's time ``t_now``."""
        if sender in self.taken:
            self.taken[sender] += 1
        payload = self.medium.admit(sender, data, t_now)
        if payload is not None:
            self.medium.transmit(sender, payload.t, data, positions[sender])

    def step(self, t: float, positions: Mapping[int, Position]) -> dict[int, bytes]:
        """{receiver: its batch of records settled at step t} (receivers with none left out)."""
        out = {}
        listeners, vehicles = self.listeners, self.medium.vehicles
        for j, records in self.medium.step(t, positions).items():
            if listeners is not None:
                heard = listeners[j]
                records = [r for r in records if r.sender in heard or r.sender not in vehicles]
                if not records:
                    continue
            self.sent_to[j] += len(records)
            out[j] = encode_records(records)
        return out

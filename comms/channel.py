"""One vehicle's formation link: TDMA broadcast, reception through the simulated links.

:class:`FormationChannel` is the I/O shell around the pure models: it publishes through a bus
when its TDMA slot is due, and at each control step drains the bus, decodes each packet (a bad
one is counted, never raised), asks the receiving link (comms.link_model) whether and when it
arrives, holds it in a heap until its due time in simulated time, and hands over the due ones.

The bus is injected (anything with publish/drain/drain_events, see :class:`Bus`):
comms.bus.FormationBus in the autopilot, :class:`MemoryNetwork` buses in one process (unit tests,
the in-process loop of bench.inprocess). Both also have what the autopilot's formation calls
besides (:class:`NeighbourBus`).

When: a sample sent at t_s over a link of latency L is handed over at the first
control step at or after max(t_s + L, t_s + step), step being the control period (L = 0: the
next step). Its fate (lost, out of range, blacked out, its latency) is drawn at a fixed instant
too, the step at or after t_s + lag (lag = max(L_min, step), comms.arrivals), with the receiver's
position of that step; every counter moves then. Nothing therefore depends on when the
transport brought the packet, provided it is in before that step: :meth:`owed` names the
neighbours whose owed broadcasts (by the TDMA schedule, comms.arrivals) have not arrived yet,
and the caller waits for them (autopilot.formation, bounded in wall time) or gives up on one
(:meth:`give_up`: the run may then differ from another; the next packet from it ends that). The
per-link random draws follow the sender's order (Zenoh keeps a publisher's order). A sample
handed over at a later step than its due one is counted ``late``: in lockstep only after a
give-up, in real time when the transport or a skipped step made it miss its step.

Faults and intruders, each dropped and counted per sending link, before the link model
draws anything:

- ``blackout``: the packet was sent inside one of the scenario's ``comms.blackout`` windows
  [t0, t1) of simulated time: the medium is down (a comms blackout, every link at once).
- ``bad``: the payload does not decode (wrong length, NaN/inf).
- ``future``: its sample time lies more than ``FUTURE_SLACK`` after the receiver's clock. All
  vehicles share the plant's clock, so no genuine sample can; a forged one would otherwise sit in
  the delay heap, and block the neighbour's later samples in the estimator.
- ``implausible``: its seq runs ahead of the highest seq seen from that sender by more than the
  broadcasts its time allows (one per ``period``, plus ``SEQ_SLACK``; a higher seq with an older
  time too): a forged high seq would make the estimator drop the sender's genuine samples as
  replays.

Replays and duplicates (seq not newer) are the estimator's to drop and count
(:class:`autopilot.neighbours.NeighbourEstimator`), as are senders outside the linkage.
"""

from __future__ import annotations

import heapq
import itertools
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

from comms.acoustic.link import AcousticReceivingLink, medium_for
from comms.acoustic.mac import AlohaSchedule, AlohaTimes, airtime_of, check_tdma
from comms.arrivals import SLACK, ExpectedBroadcasts, owed_through
from comms.config import LinkConfig
from comms.link_model import BroadcastSchedule, Delivery, LinkStats, ReceivingLink
from comms.payload import Payload, decode, encode

FUTURE_SLACK = 1.0
"""s of simulated time a sample may be ahead of the receiver's clock (in lockstep it never is; in
real time a receiver may lag the plant by a few control periods)."""
SEQ_SLACK = 2
"""broadcasts a sender may be ahead of its time (the TDMA slot fires at the first step at or
after it, so a jittery step can put two broadcasts closer than one period)."""

_T_MS_SLACK = SLACK
"""s: the sample time travels in whole milliseconds, so a due time computed from it may lie up to
half a millisecond after the same instant computed by the receiver from its own clock."""


class Bus(Protocol):
    """What the channel calls: publish its samples, drain what arrived and the bus's events."""

    def publish(self, payload: bytes) -> None: ...
    def drain(self) -> list[tuple[int, bytes, float]]: ...
    def drain_events(self) -> list[Any]: ...


class NeighbourBus(Bus, Protocol):
    """A :class:`Bus` as autopilot.formation.Formation uses it: it also subscribes to the
    neighbours the linkage names, shares each vehicle's linkage row (its FORM_G_<i>) so an
    arming vehicle can check the whole matrix (Theorem 3.5), and each vehicle's preflight plan
    (comms.bus, autopilot.plan_check), outside the simulated channel."""

    def set_neighbours(self, neighbours: Iterable[int]) -> None: ...
    def publish_gamma(self, row: dict[int, float]) -> None: ...
    def query_gamma_rows(self, timeout: float) -> dict[int, dict[int, float]]: ...
    def publish_plan(self, speeds: tuple[float, ...] | None) -> None: ...
    def query_plans(self, timeout: float) -> dict[int, tuple[float, ...]]: ...
    def drain_plans(self) -> list[tuple[int, tuple[float, ...] | None]]: ...


@dataclass(frozen=True, slots=True)
class Sample:
    """A sample handed over to the receiver. t: sample time at the sender (simulated s);
    due: the step the link made it due at (module docstring); late: handed over at a later
    step."""

    sender: int
    seq: int
    t: float
    xi: float
    due: float
    late: bool


@dataclass(frozen=True, slots=True)
class ChannelStats:
    """sent/unsent: own broadcasts (unsent: skipped for a non-finite value); links: per
    neighbour, the receiving link's counters plus ``bad`` (payloads that did not decode),
    ``future``, ``implausible`` and ``blackout`` (see the module docstring);
    unknown_sender: packets from ids that are not neighbours; in_flight: packets not yet due
    (or whose fate is not drawn yet)."""

    sent: int
    unsent: int
    links: dict[int, dict[str, int | float | None]]
    unknown_sender: int
    in_flight: int

    def as_dict(self) -> dict[str, Any]:
        return {"sent": self.sent, "unsent": self.unsent, "links": self.links,
                "unknown_sender": self.unknown_sender, "in_flight": self.in_flight}


class FormationChannel:
    """Formation link of vehicle ``own_id`` (see the module docstring)."""

    def __init__(self, config: LinkConfig, own_id: int, fleet_ids: Sequence[int],
                 neighbour_ids: Iterable[int], bus: Bus, *, step: float = 0.0) -> None:
        self.own_id = own_id
        self._bus = bus
        check_tdma(config, len(set(fleet_ids) | {own_id}))
        self._schedule = (AlohaSchedule(config.period, config.seed, own_id, airtime_of(config))
                          if config.mac == "aloha" else
                          BroadcastSchedule.for_fleet(config.period, own_id, list(fleet_ids)))
        # The acoustic model's medium: own frames (half-duplex) and every frame heard.
        self._medium = medium_for(config)
        medium = self._medium
        self._links = {i: ReceivingLink(config, i, own_id) if medium is None
                       else AcousticReceivingLink(config, i, own_id, medium)
                       for i in sorted(set(neighbour_ids) - {own_id})}
        self._bad = dict.fromkeys(self._links, 0)
        self._future = dict.fromkeys(self._links, 0)
        self._implausible = dict.fromkeys(self._links, 0)
        self._blacked_out = dict.fromkeys(self._links, 0)
        self._newest: dict[int, tuple[int, int]] = {}  # sender -> (seq, t_ms) newest in time
        self._blackout = tuple(config.blackout)
        self._period_ms = config.period * 1000.0
        self.step = step
        min_latency = config.airtime if config.range_latency else float(config.latency)
        self.lag = max(min_latency, step)  # comms.arrivals
        # When each neighbour broadcasts (what a step may owe): its TDMA slot, or its seeded
        # ALOHA draws, which a receiver replays as it knows the slots.
        self._expected = (AlohaTimes(config.period, config.seed, fleet_ids, step,
                                     airtime_of(config)) if config.mac == "aloha"
                          else ExpectedBroadcasts(config.period, fleet_ids, step))
        self._start: float | None = None  # the first step this channel took
        self._next: dict[int, float] = {}  # sender -> time of the next broadcast owed
        self._given_up: set[int] = set()
        # Packets in, fate not drawn yet: (t_s + lag, order, sender, payload).
        self._pending: list[tuple[float, int, int, Payload]] = []
        self._heap: list[tuple[float, int, int, Payload, Delivery]] = []
        self._order = itertools.count()  # heap tie-break: equal due times keep arrival order
        self._seq = 0
        self.sent = 0
        self.unsent = 0
        self.unknown_sender = 0

    @property
    def neighbours(self) -> tuple[int, ...]:
        return tuple(self._links)

    def maybe_publish(self, t_sim: float, xi: float, pos_ned: tuple[float, float, float]
                      ) -> bool:
        """Broadcast (seq, t_sim, xi, pos) if this vehicle's TDMA slot is due; True if sent."""
        if not self._schedule.due(t_sim):
            return False
        try:
            data = encode(self._seq, round(t_sim * 1000.0), xi, pos_ned)
        except ValueError:
            # A NaN/inf state must not reach the neighbours (they would drop it anyway).
            self.unsent += 1
            return False
        self._bus.publish(data)
        if self._medium is not None:
            self._medium.transmitted(round(t_sim * 1000.0) / 1000.0)  # the time neighbours see
        self._seq += 1
        self.sent += 1
        return True

    def poll(self, t_sim: float, own_pos: tuple[float, float, float]) -> list[Sample]:
        """Samples due at t_sim, oldest due first (drains the bus, never raises on bad data):
        :meth:`ingest` then :meth:`take`, without waiting for anything owed."""
        self.ingest(t_sim)
        return self.take(t_sim, own_pos)

    def ingest(self, t_sim: float) -> None:
        """Move what the bus holds into the channel (callable several times a step)."""
        if self._start is None:
            self._start = t_sim
        for sender, data, _t_wall in self._bus.drain():
            link = self._links.get(sender)
            if link is None:
                self.unknown_sender += 1
                continue
            try:
                payload = decode(data)
            except ValueError:
                self._bad[sender] += 1
                continue
            if self._rejected(sender, payload, t_sim):
                continue
            heapq.heappush(self._pending, (payload.t + self.lag, next(self._order), sender,
                                           payload))
            nxt = self._expected.next_after(sender, payload.t)
            if nxt > self._next.get(sender, -math.inf):
                self._next[sender] = nxt
            self._given_up.discard(sender)

    def owed(self, t_sim: float, senders: Iterable[int]) -> list[int]:
        """The senders (of ``senders``, not given up) with a broadcast that can be due at t_sim
        and has not arrived yet (comms.arrivals)."""
        limit = owed_through(t_sim, self.lag)
        out = []
        for i in senders:
            if i in self._given_up or i not in self._links:
                continue
            nxt = self._next.get(i)
            if nxt is None:
                start = self._start if self._start is not None else t_sim
                nxt = self._next[i] = self._expected.first_from(i, start)
            if nxt <= limit:
                out.append(i)
        return out

    def give_up(self, sender: int) -> None:
        """Stop waiting for ``sender`` until a packet from it arrives (it died or stalled)."""
        self._given_up.add(sender)

    @property
    def given_up(self) -> frozenset[int]:
        return frozenset(self._given_up)

    def take(self, t_sim: float, own_pos: tuple[float, float, float]) -> list[Sample]:
        """Draw the fate of the packets whose instant has come, hand over the due samples."""
        pending = self._pending
        while pending and pending[0][0] <= t_sim + _T_MS_SLACK:
            _key, _n, sender, payload = heapq.heappop(pending)
            if any(t0 <= payload.t < t1 for t0, t1 in self._blackout):
                self._blacked_out[sender] += 1
                continue
            delivery = self._links[sender].decide(payload.t, payload.pos_ned, own_pos)
            if delivery is None:
                continue
            # The step it is due at: the first at or after max(t_s + latency, t_s + step).
            due = max(delivery.due, payload.t + self.step)
            if self.step > 0.0:
                due = math.ceil((due - _T_MS_SLACK) / self.step) * self.step
            delivery = Delivery(delivery.t_sent, due, delivery.range)
            heapq.heappush(self._heap, (due, next(self._order), sender, payload, delivery))
        out: list[Sample] = []
        heap = self._heap
        while heap and heap[0][0] <= t_sim + _T_MS_SLACK:
            _due, _n, sender, payload, delivery = heapq.heappop(heap)
            link = self._links[sender]
            if not link.survives(delivery):  # acoustic: half-duplex, collision, SNR
                continue
            late = link.handed_over(t_sim, delivery, _T_MS_SLACK)
            out.append(Sample(sender, payload.seq, payload.t, payload.xi, delivery.due, late))
        return out

    def _rejected(self, sender: int, payload: Payload, t_sim: float) -> bool:
        """Future or implausible (module docstring): count it and return True. (A packet sent
        in a blackout is counted when its fate is drawn, in :meth:`take`.)"""
        t = payload.t
        if t > t_sim + FUTURE_SLACK:
            self._future[sender] += 1
            return True
        newest = self._newest.get(sender)
        if newest is not None:
            seq0, t0_ms = newest
            if payload.seq <= seq0:
                # Not newer: a replay or a restarted sender (seq from 0 again), the estimator's
                # to judge. The reference stays: a forged low seq must not lower it.
                return False
            if payload.seq - seq0 > (payload.t_ms - t0_ms) / self._period_ms + SEQ_SLACK:
                self._implausible[sender] += 1
                return True
        self._newest[sender] = (payload.seq, payload.t_ms)
        return False

    @property
    def rejected(self) -> int:
        """Packets dropped as bad, future, implausible or from a sender outside the fleet."""
        return (self.unknown_sender + sum(self._bad.values()) + sum(self._future.values())
                + sum(self._implausible.values()))

    @property
    def blacked_out(self) -> int:
        return sum(self._blacked_out.values())

    def drain_events(self) -> list[Any]:
        """The bus's liveliness events (wall-clock information, for logs only)."""
        return self._bus.drain_events()

    def link_stats(self, t_sim: float) -> dict[int, LinkStats]:
        return {i: link.stats(t_sim) for i, link in self._links.items()}

    def stats(self, t_sim: float) -> ChannelStats:
        links = {}
        for i, link_stats in self.link_stats(t_sim).items():
            entry = link_stats.as_dict()
            entry["bad"] = self._bad[i]
            entry["future"] = self._future[i]
            entry["implausible"] = self._implausible[i]
            entry["blackout"] = self._blacked_out[i]
            links[i] = entry
        return ChannelStats(self.sent, self.unsent, links, self.unknown_sender,
                            len(self._heap) + len(self._pending))


class MemoryNetwork:
    """In-process stand-in for Zenoh: a bus's publish reaches, at once and in order, every bus of
    the same network that lists the sender among its neighbours."""

    def __init__(self) -> None:
        self._buses: list[MemoryBus] = []
        self.gamma_rows: dict[int, dict[int, float]] = {}  # published linkage rows, by sysid
        self.plans: dict[int, tuple[float, ...]] = {}  # published preflight plans, by sysid

    def bus(self, sysid: int, neighbours: Iterable[int]) -> MemoryBus:
        bus = MemoryBus(self, sysid, neighbours)
        self._buses.append(bus)
        return bus

    def _deliver(self, sender: int, payload: bytes) -> None:
        for bus in self._buses:
            if sender in bus.neighbours:
                bus.inbox.append((sender, payload, 0.0))


class MemoryBus:
    """One vehicle's bus on a :class:`MemoryNetwork` (wall time reported as 0.0); a
    :class:`NeighbourBus`."""

    def __init__(self, network: MemoryNetwork, sysid: int, neighbours: Iterable[int]) -> None:
        self._network = network
        self.sysid = sysid
        self.neighbours = frozenset(neighbours) - {sysid}
        self.inbox: list[tuple[int, bytes, float]] = []
        self.published = 0
        self.plan_inbox: list[tuple[int, tuple[float, ...] | None]] = []

    def publish(self, payload: bytes) -> None:
        self.published += 1
        self._network._deliver(self.sysid, payload)

    def drain(self) -> list[tuple[int, bytes, float]]:
        out, self.inbox = self.inbox, []
        return out

    def drain_events(self) -> list[Any]:
        return []

    def set_neighbours(self, neighbours: Iterable[int]) -> None:
        self.neighbours = frozenset(neighbours) - {self.sysid}

    def publish_gamma(self, row: dict[int, float]) -> None:
        self._network.gamma_rows[self.sysid] = dict(row)

    def query_gamma_rows(self, timeout: float) -> dict[int, dict[int, float]]:
        """Every published linkage row (at once: ``timeout`` is not needed in one process)."""
        return {i: dict(row) for i, row in self._network.gamma_rows.items()}

    def publish_plan(self, speeds: tuple[float, ...] | None) -> None:
        if speeds is None:
            self._network.plans.pop(self.sysid, None)
        else:
            self._network.plans[self.sysid] = tuple(speeds)
        for bus in self._network._buses:
            bus.plan_inbox.append((self.sysid, speeds))

    def query_plans(self, timeout: float) -> dict[int, tuple[float, ...]]:
        return dict(self._network.plans)

    def drain_plans(self) -> list[tuple[int, tuple[float, ...] | None]]:
        out, self.plan_inbox = self.plan_inbox, []
        return out

"""One vehicle's acoustic modem: it hands its packet to the medium at its TDMA slot (or ALOHA
draw) and takes the deliveries the medium sends it, each with its reception time.

Nothing of the channel is decided here: which packet arrives, when, and what was lost to what
is the medium's (comms.medium, in the simulated world). The modem knows its MAC
(comms.schedule), its own packets, and the records the medium sent it
(comms.payload.Record, over a bus: comms.bus.FormationBus on Zenoh,
comms.memory_network.MemoryBus in one process).

Lockstep: the plant tells the vehicle, with each state, how many records the medium has sent it
by that step (``rx_due``, comms.hil's count frame); :meth:`Modem.owed` is True until the bus has
brought that many, and the caller waits for them (autopilot.formation, bounded in wall time) or
gives up (:meth:`Modem.give_up`: the run may then differ). A record taken at a later step than
its due one is counted ``late``. The plant in turn learns from each answer how many packets the
vehicle has handed over (:attr:`Modem.tx_count`), so the medium has every packet sent before a
step when it takes that step.

Counters per sending neighbour (``lnk_*`` telemetry, autopilot.formation): delivered, late,
newest_age, and the medium's causes (lost, out_of_range, collision, half_duplex, blackout,
bad, future, implausible). These are the simulator's bookkeeping reported through the vehicle
for the run's statistics; the control law reads only the delivered samples.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

from comms.config import LinkConfig
from comms.payload import CAUSES, Record, decode, decode_records, encode
from comms.schedule import schedule_for

FUTURE_SLACK = 1.0
"""s: a record due more than this after the receiver's clock is refused (no genuine one is: the
medium sends a record at its due step)."""
_SLACK = 5e-4  # s: due steps travel in whole microseconds, sample times in milliseconds


class Bus(Protocol):
    """What the modem calls: hand its packet on, drain the medium's record batches."""

    def publish(self, payload: bytes) -> None: ...
    def drain(self) -> list[bytes]: ...
    def drain_events(self) -> list[Any]: ...


class NeighbourBus(Bus, Protocol):
    """A :class:`Bus` as autopilot.formation.Formation uses it: it also watches the neighbours
    the linkage names, shares each vehicle's linkage row (its FORM_G_<i>) so an arming vehicle
    can check the whole matrix (Theorem 3.5), and each vehicle's preflight plan (comms.bus,
    autopilot.plan_check), outside the simulated channel."""

    def set_neighbours(self, neighbours: Iterable[int]) -> None: ...
    def publish_gamma(self, row: dict[int, float]) -> None: ...
    def query_gamma_rows(self, timeout: float) -> dict[int, dict[int, float]]: ...
    def publish_plan(self, speeds: tuple[float, ...] | None) -> None: ...
    def query_plans(self, timeout: float) -> dict[int, tuple[float, ...]]: ...
    def drain_plans(self) -> list[tuple[int, tuple[float, ...] | None]]: ...


@dataclass(frozen=True, slots=True)
class Sample:
    """A sample handed over to the receiver. t: sample time at the sender (simulated s);
    due: the step the medium made it due at; arrival: the instant its reception ended
    (simulated s); late: handed over at a later step than due."""

    sender: int
    seq: int
    t: float
    xi: float
    due: float
    late: bool
    arrival: float = math.nan


@dataclass(frozen=True, slots=True)
class ModemStats:
    """sent/unsent: own broadcasts (unsent: skipped for a non-finite value); links: per sender,
    its counters (module docstring); bad_batches: record batches that did not decode;
    ignored: deliveries from senders outside the linkage (a modem's address filter)."""

    sent: int
    unsent: int
    links: dict[int, dict[str, int | float | None]]
    bad_batches: int
    ignored: int

    def as_dict(self) -> dict[str, Any]:
        return {"sent": self.sent, "unsent": self.unsent, "links": self.links,
                "bad_batches": self.bad_batches, "ignored": self.ignored}


class _Link:
    __slots__ = ("counts", "late", "newest")

    def __init__(self) -> None:
        self.counts = dict.fromkeys(CAUSES, 0)
        self.late = 0
        self.newest: float | None = None


class Modem:
    """Vehicle ``own_id``'s modem (module docstring)."""

    def __init__(self, config: LinkConfig, own_id: int, fleet_ids: Sequence[int],
                 neighbour_ids: Iterable[int], bus: Bus, *, step: float = 0.0) -> None:
        self.own_id = own_id
        self._bus = bus
        self._schedule = schedule_for(config, own_id, sorted(set(fleet_ids) | {own_id}))
        self.step = step
        self._fleet = frozenset(fleet_ids) | {own_id}
        self._neighbours = frozenset(neighbour_ids) - {own_id}
        self._stations: list[Record] = []  # records from senders outside the fleet
        self._links: dict[int, _Link] = {i: _Link() for i in sorted(self._neighbours)}
        self._inbox: list[Record] = []
        self._seq = 0
        self.sent = 0
        self.unsent = 0
        self.received = 0  # records taken from the bus
        self._rx_due: int | None = None  # records the medium says it sent by now
        self._written_off = 0  # records never to come: before this modem's start, given up on
        self.bad_batches = 0
        self.ignored = 0
        self.gave_up = 0

    @property
    def neighbours(self) -> tuple[int, ...]:
        return tuple(sorted(self._neighbours))

    def set_neighbours(self, neighbours: Iterable[int]) -> None:
        self._neighbours = frozenset(neighbours) - {self.own_id}
        for i in self._neighbours:
            self._links.setdefault(i, _Link())

    # -- transmit -----------------------------------------------------------------------------
    def prepare(self, t_sim: float, xi: float) -> bytes | None:
        """The packet to hand over at this step if the MAC says so (slot due), else None."""
        if not self._schedule.due(t_sim):
            return None
        try:
            data = encode(self._seq, round(t_sim * 1000.0), xi)
        except ValueError:
            self.unsent += 1  # a NaN/inf state must not reach the neighbours
            return None
        self._seq += 1
        return data

    def transmit(self, data: bytes) -> None:
        self._bus.publish(data)
        self.sent += 1

    # -- receive ------------------------------------------------------------------------------
    def ingest(self) -> None:
        """Move what the bus holds into the modem (callable several times a step)."""
        for batch in self._bus.drain():
            try:
                records = decode_records(batch)
            except ValueError:
                self.bad_batches += 1
                continue
            self.received += len(records)
            self._inbox.extend(records)

    @property
    def rx_due(self) -> int | None:
        """Records the medium says it has sent this vehicle by this step (None: not told)."""
        return self._rx_due

    @rx_due.setter
    def rx_due(self, count: int) -> None:
        if self._rx_due is None or count < self._rx_due:
            # The first count (a modem started, or restarted, while the fleet ran; a new plant):
            # what was sent before cannot be owed to it.
            self._written_off = count - self.received
        self._rx_due = count

    def owed(self) -> bool:
        """True while the medium has sent records by this step that have not arrived."""
        due = self._rx_due
        return due is not None and self.received + self._written_off < due

    def give_up(self) -> None:
        """Go on without the records still owed at this step (they count as late if they
        come)."""
        if self._rx_due is not None:
            self._written_off = max(self._written_off, self._rx_due - self.received)
        self.gave_up += 1

    def take(self, t_sim: float) -> list[Sample]:
        """The samples due by t_sim, in the medium's order; counts every record."""
        out: list[Sample] = []
        keep: list[Record] = []
        limit = round((t_sim + _SLACK) * 1e6)
        for r in self._inbox:
            if r.due_us > limit:
                if r.due_us > limit + FUTURE_SLACK * 1e6:
                    self._count(r.sender, "future")
                else:
                    keep.append(r)  # real time: a record may come a step early
                continue
            if r.sender not in self._fleet:
                self._stations.append(r)  # a fixed station's (comms.medium): take_stations()
                continue
            if r.cause != "delivered":
                self._count(r.sender, r.cause)
                continue
            if r.sender not in self._neighbours:
                self.ignored += 1
                continue
            try:
                p = decode(r.data)
            except ValueError:
                self._count(r.sender, "bad")
                continue
            link = self._links[r.sender]
            link.counts["delivered"] += 1
            due = r.due_us * 1e-6
            late = t_sim > due + _SLACK
            if late:
                link.late += 1
            if link.newest is None or r.t_sent > link.newest:
                link.newest = r.t_sent
            out.append(Sample(r.sender, p.seq, p.t, p.xi, due, late, r.arrival))
        self._inbox = keep
        return out

    def take_stations(self) -> list[Record]:
        """The records from fixed stations (senders outside the fleet, e.g. a USBL
        transceiver) that :meth:`take` reached since the last call, in the medium's order:
        delivered ones with their bytes and ``arrival`` instant, lost ones with their cause."""
        out, self._stations = self._stations, []
        return out

    def _count(self, sender: int, cause: str) -> None:
        link = self._links.get(sender)
        if link is None:
            self.ignored += 1
        else:
            link.counts[cause] += 1

    # -- statistics ---------------------------------------------------------------------------
    @property
    def rejected(self) -> int:
        """Packets refused as bad, future or implausible (by the medium or here)."""
        return self.bad_batches + sum(link.counts[c] for link in self._links.values()
                                      for c in ("bad", "future", "implausible"))

    @property
    def blacked_out(self) -> int:
        return sum(link.counts["blackout"] for link in self._links.values())

    def drain_events(self) -> list[Any]:
        """The bus's liveliness events (wall-clock information, for logs only)."""
        return self._bus.drain_events()

    def stats(self, t_sim: float) -> ModemStats:
        links: dict[int, dict[str, int | float | None]] = {}
        for i, link in self._links.items():
            entry: dict[str, int | float | None] = dict(link.counts)
            entry["late"] = link.late
            entry["newest_age"] = None if link.newest is None else t_sim - link.newest
            links[i] = entry
        return ModemStats(self.sent, self.unsent, links, self.bad_batches, self.ignored)

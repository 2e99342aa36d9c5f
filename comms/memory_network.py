"""The in-process network: the vehicles' buses and the medium in one process, without sockets.

:class:`MemoryNetwork` stands in for Zenoh where the whole fleet runs in one process (unit
tests, the in-process loop of bench.inprocess): a :class:`MemoryBus`'s publish puts the
vehicle's packet in the network's outbox, :meth:`MemoryNetwork.settle` hands every packet of
the step to the medium (comms.medium.Relay, the same code the plant runs) with the senders'
true positions, and :meth:`MemoryNetwork.deliver` puts the records of the next step in the
receivers' inboxes and tells each how many it is owed (``rx_due``), as the plant's state does
over MAVLink. Without a medium the packets go nowhere (the linkage rows and the plans still
travel: they never go through the simulated channel).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import Any

from comms.medium import Medium, Position, Relay


class MemoryNetwork:
    """In-process stand-in for Zenoh and the plant's medium (module docstring)."""

    def __init__(self, medium: Medium | None = None) -> None:
        self._buses: dict[int, MemoryBus] = {}
        self.relay = Relay(medium) if medium is not None else None
        self.outbox: list[tuple[int, bytes]] = []
        self.gamma_rows: dict[int, dict[int, float]] = {}  # published linkage rows, by sysid
        self.plans: dict[int, tuple[float, ...]] = {}  # published preflight plans, by sysid

    def bus(self, sysid: int, neighbours: Iterable[int] = ()) -> MemoryBus:
        bus = MemoryBus(self, sysid, neighbours)
        self._buses[sysid] = bus
        return bus

    def settle(self, t: float, positions: Mapping[int, Position]) -> None:
        """The medium takes every packet handed over at step t, in the order of the senders'
        ids (as plant_sim.medium_link does)."""
        outbox, self.outbox = self.outbox, []
        if self.relay is not None:
            for sender, data in sorted(outbox, key=lambda item: item[0]):
                self.relay.take(sender, data, t, positions)

    def deliver(self, t: float, positions: Mapping[int, Position]) -> None:
        """The records settled at step t, into the receivers' inboxes."""
        if self.relay is None:
            return
        for j, batch in self.relay.step(t, positions).items():
            bus = self._buses.get(j)
            if bus is not None:
                bus.inbox.append(batch)

    def rx_due(self, sysid: int) -> int:
        """Records sent to vehicle ``sysid`` so far (what the plant's state would carry)."""
        return self.relay.sent_to.get(sysid, 0) if self.relay is not None else 0


class MemoryBus:
    """One vehicle's bus on a :class:`MemoryNetwork`; a comms.modem.NeighbourBus."""

    def __init__(self, network: MemoryNetwork, sysid: int, neighbours: Iterable[int]) -> None:
        self._network = network
        self.sysid = sysid
        self.neighbours = frozenset(neighbours) - {sysid}
        self.inbox: list[bytes] = []
        self.published = 0
        self.plan_inbox: list[tuple[int, tuple[float, ...] | None]] = []

    def publish(self, payload: bytes) -> None:
        self.published += 1
        self._network.outbox.append((self.sysid, payload))

    def drain(self) -> list[bytes]:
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
        for bus in self._network._buses.values():
            bus.plan_inbox.append((self.sysid, speeds))

    def query_plans(self, timeout: float) -> dict[int, tuple[float, ...]]:
        return dict(self._network.plans)

    def drain_plans(self) -> list[tuple[int, tuple[float, ...] | None]]:
        out, self.plan_inbox = self.plan_inbox, []
        return out

"""The acoustic medium beside the plant: its I/O shell in the plant process.

The plant owns the simulated world, so the medium (comms.medium) lives here, where every
vehicle's true position is: the packets the vehicles' modems hand over on Zenoh
(``formation/<fleet>/<i>/along``, comms.bus.MediumBus) are taken in at the step they were sent,
with the sender's true position of that step; at each step the records the medium settles go
to each receiver on ``formation/<fleet>/<j>/rx``, before the plant sends that step's state.

Lockstep, exact both ways (comms.hil's count frames):

- each answer of vehicle i carries ``modem_tx``, the packets its modem has handed over so far;
  before it integrates past step t the plant waits (:meth:`MediumLink.settle`, bounded by
  ``wait`` wall s) until the medium has taken that many from i: so the medium has every packet
  sent before a step when it takes that step;
- each state to vehicle j carries ``modem_rx``, the records the medium has sent j by then; the
  vehicle's step waits until it holds that many (comms.modem, autopilot.formation).

No schedule is inferred anywhere, and the only wall-clock waits are these bounded ones for
data that is announced.

The hooks in plant_sim.server are :meth:`take_answer` (in the answer's fast path),
:meth:`state_prefix` (in front of each state), :meth:`settle` (which also steps the world,
while the packets travel) and :meth:`deliver`.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Iterable, Mapping
from typing import Protocol

from comms import hil
from comms.config import LinkConfig
from comms.medium import Medium, Position, Relay
from plant_sim import dynamics as dyn
from plant_sim.world import World


def _sender(item: tuple[int, bytes]) -> int:
    return item[0]


SETTLE_WAIT = 1.0
"""wall s the plant waits for a packet a vehicle announced before it steps on without it
(logged: the run may then differ from another with the same seed)."""
_SWEEP_EVERY = 100
"""steps between two drains of the packets bus when nothing announced is missing (what comes
then is not the fleet's: an intruder's, without access control)."""


def true_positions(world: World) -> dict[int, Position]:
    """Every vehicle's true NED position now (the world's state, never the navigation's)."""
    rows = world.states[:, dyn.IX:dyn.IZ + 1].tolist()
    return {i: (r[0], r[1], r[2]) for i, r in zip(world.ids, rows, strict=True)}


class Transport(Protocol):
    """What the link calls (comms.bus.MediumBus on Zenoh)."""

    def drain(self) -> list[tuple[int, bytes]]: ...
    def wait(self, timeout: float) -> bool: ...
    def send(self, receiver: int, batch: bytes) -> None: ...


class _Port(Protocol):
    sysid: int
    addr: object
    dead: bool
    framer: hil.Framer


class MediumLink:
    """The medium of one plant (module docstring)."""

    def __init__(self, world: World, config: LinkConfig, transport: Transport,
                 log: logging.Logger, wait: float = SETTLE_WAIT,
                 listeners: Mapping[int, Iterable[int]] | None = None) -> None:
        self.world = world
        self.medium = Medium(config, world.ids, 1.0 / world.control_rate)
        self.relay = Relay(self.medium, listeners)  # comms.medium.Relay: the address filters
        self.transport = transport
        self.log = log
        self.wait = wait
        self.announced = dict.fromkeys(world.ids, 0)  # packets owed, on the relay's count
        self._base = dict.fromkeys(world.ids, 0)  # the relay's count at the vehicle's start
        self._told = dict.fromkeys(world.ids, -1)  # modem_rx before this step's deliver
        self._steps = 0
        self.gave_up = 0

    def positions(self) -> dict[int, Position]:
        return true_positions(self.world)

    # -- hooks of plant_sim.server ------------------------------------------------------------
    def take_answer(self, port: _Port, data: bytes, addr: object) -> bytes:
        """The answer without its ``modem_tx`` frame, whose count is noted if it came from the
        vehicle's own address."""
        count, rest = hil.split_count(data, hil.TX_COUNT)
        if count is not None and (port.addr is None or port.addr == addr):
            i = port.sysid
            if count < self.announced[i] - self._base[i]:  # a restarted autopilot counts anew
                self._base[i] = self.relay.taken[i]
            self.announced[i] = self._base[i] + count
        return rest

    def state_prefix(self, port: _Port, t_us: int) -> bytes:
        """The ``modem_rx`` frame, in front of the states of the steps where the count moved
        (and of the first): the vehicle keeps the last count it was told, and a state it
        missed is sent again whole until it answers."""
        i = port.sysid
        count = self.relay.sent_to[i]
        if count == self._told[i]:
            return b""
        return hil.count_frame(port.framer, hil.RX_COUNT, t_us, count)

    def settle(self, t_us: int, ports: list[_Port], advance: Callable[[], None],
               wait: bool = True) -> None:
        """Take every packet handed over at step t_us (waiting, in lockstep, for the announced
        ones of the live vehicles), in the order of the senders' ids (each sender's in its
        own order): the medium's draws and records do not depend on which came first.

        ``advance`` steps the world past t_us. It runs here, once the true positions of t_us
        are taken, before the wait: the integration overlaps the announced packets' last hop
        instead of following it (bench/README.md, "the world steps while the packets travel").
        """
        self._steps += 1
        if wait and not self._owed(ports, []) and self._steps % _SWEEP_EVERY:
            advance()
            return  # nothing announced is missing: no packet can be in (but strays, swept)
        got = self.transport.drain()
        positions = self.positions()  # of t_us: the senders' true positions when they sent
        advance()
        if wait:
            owed = self._owed(ports, got)
            deadline = time.monotonic() + self.wait
            while owed:
                left = deadline - time.monotonic()
                if left <= 0.0:
                    self.gave_up += 1
                    self.log.warning("t=%.2f: the medium steps on without packets announced "
                                     "by vehicle(s) %s: this run may differ from another with "
                                     "the same seed", t_us * 1e-6, owed)
                    break
                self.transport.wait(left)  # woken by the packet's arrival
                got += self.transport.drain()
                owed = self._owed(ports, got)
        t = t_us * 1e-6
        for sender, data in sorted(got, key=_sender):
            self.relay.take(sender, data, t, positions)
        if wait:
            for i in self._owed(ports, []):  # given up on: not waited for again
                self._base[i] += self.relay.taken[i] - self.announced[i]
                self.announced[i] = self.relay.taken[i]

    def deliver(self, t_us: int) -> None:
        """The records settled at step t_us, to their receivers (before the state of t_us)."""
        self._told.update(self.relay.sent_to)
        t = t_us * 1e-6
        if self.medium.idle_at(t):
            return
        for j, batch in self.relay.step(t, self.positions()).items():
            self.transport.send(j, batch)

    # -- inside -------------------------------------------------------------------------------
    def _owed(self, ports: list[_Port], got: list[tuple[int, bytes]]) -> list[int]:
        """The live vehicles whose announced packets are not all in (taken or in ``got``)."""
        have = dict(self.relay.taken)
        for sender, _data in got:
            if sender in have:
                have[sender] += 1
        announced = self.announced
        return [p.sysid for p in ports if not p.dead and have[p.sysid] < announced[p.sysid]]

    def stats(self) -> dict[str, object]:
        return {"transmitted": self.medium.transmitted,
                "unknown_sender": self.medium.unknown_sender, "gave_up": self.gave_up,
                "in_flight": self.medium.in_flight,
                "records_sent": dict(self.relay.sent_to)}

"""The plant's medium link (plant_sim.medium_link) steps the world while the announced packets
travel, yet takes them with the senders' true positions of the step they were sent at."""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

from comms import hil
from comms.payload import encode
from plant_sim.medium_link import MediumLink
from plant_sim.world import World
from scenario.loader import load_scenario
from tests.helpers.e2e import SCENARIOS


@dataclass
class LatePackets:
    """A transport whose packets arrive only after the first wait."""

    late: list[tuple[int, bytes]]
    events: list[str] = field(default_factory=list)

    def drain(self) -> list[tuple[int, bytes]]:
        self.events.append("drain")
        return []

    def wait(self, timeout: float) -> bool:
        self.events.append("wait")
        self.drain = lambda: self.late  # type: ignore[method-assign]
        return True

    def send(self, receiver: int, batch: bytes) -> None:
        pass


@dataclass
class Port:
    sysid: int
    framer: hil.Framer
    addr: object = None
    dead: bool = False


def test_settle_advances_the_world_before_it_waits_and_keeps_the_positions_of_the_send():
    sc = load_scenario(SCENARIOS / "paper-fig3.4.yaml")
    world = World(sc)
    transport = LatePackets([(1, encode(0, 0, 1.5))])
    link = MediumLink(world, sc.comms, transport, logging.getLogger("test"))
    port = Port(1, hil.Framer(200, 1))
    link.take_answer(port, hil.count_frame(port.framer, hil.TX_COUNT, 0, 1), None)
    before = link.positions()
    taken: list[dict] = []
    real_take = link.relay.take
    link.relay.take = lambda s, d, t, pos: (taken.append(dict(pos)), real_take(s, d, t, pos))

    def advance() -> None:
        transport.events.append("advance")
        world.advance(0.01)

    link.settle(0, [port], advance)
    assert transport.events == ["drain", "advance", "wait"]
    assert link.positions() != before  # the world moved on during the wait
    assert taken == [before]  # but the packet is placed where its sender was when it sent
    assert link.relay.taken[1] == 1 and link.gave_up == 0

"""A fleet of modems on the in-process medium (comms.memory_network.MemoryNetwork + comms.medium),
stepped as the plant and the autopilots step it: records of step t delivered, every modem takes
its samples, the due ones transmit, the medium takes the packets of step t."""

from __future__ import annotations

from collections.abc import Callable, Iterable

from comms.config import LinkConfig
from comms.medium import Medium
from comms.memory_network import MemoryNetwork
from comms.modem import Modem, Sample

Positions = dict[int, tuple[float, float, float]]


class FleetOnMedium:
    """Modems of ``ids`` (each listening to every other) over one medium."""

    def __init__(self, cfg: LinkConfig, ids: Iterable[int], step: float,
                 network: MemoryNetwork | None = None) -> None:
        self.ids = sorted(ids)
        self.step_s = step
        self.medium = Medium(cfg, self.ids, step)
        self.network = network if network is not None else MemoryNetwork()
        if self.network.relay is None:
            from comms.medium import Relay
            self.network.relay = Relay(self.medium)
        self.modems = {j: Modem(cfg, j, self.ids, [i for i in self.ids if i != j],
                                self.network.bus(j), step=step) for j in self.ids}

    def step(self, t: float, positions: Positions,
             xi: Callable[[int, float], float] = lambda j, t: 0.0,
             wait: Callable[[], None] | None = None) -> dict[int, list[Sample]]:
        """One control step at t: {receiver: samples handed over}."""
        net = self.network
        net.deliver(t, positions)
        got = {}
        for j, modem in self.modems.items():
            modem.rx_due = net.rx_due(j)
            modem.ingest()
            while modem.owed():
                assert wait is not None, "an instant network never owes anything"
                wait()
                modem.ingest()
            got[j] = modem.take(t)
        for j, modem in self.modems.items():
            data = modem.prepare(t, xi(j, t))
            if data is not None:
                modem.transmit(data)
        net.settle(t, positions)
        return got

    def run(self, n_steps: int, positions: Positions, **kw) -> dict[int, list[Sample]]:
        out: dict[int, list[Sample]] = {j: [] for j in self.ids}
        for k in range(n_steps):
            for j, samples in self.step(k * self.step_s, positions, **kw).items():
                out[j] += samples
        return out

    def counts(self, t: float) -> dict[str, int]:
        """Every link's counters summed (delivered, lost, collision, half_duplex, out_of_range)."""
        total = {"delivered": 0, "lost": 0, "collision": 0, "half_duplex": 0, "out_of_range": 0}
        for modem in self.modems.values():
            for entry in modem.stats(t).links.values():
                for name in total:
                    total[name] += entry[name]
        return total

"""Port planning of a run (gcs_tools.run.ports): the contract layout, and free ports drawn below the
ephemeral range."""

from __future__ import annotations

import random
import socket

import pytest
from pymavlink.dialects.v20 import common as mavlink

from gcs_tools.run import ports
from gcs_tools.run.ports import PortAllocator, VehiclePorts, plan_ports

M = mavlink


def test_port_allocator_never_repeats_and_ports_are_free() -> None:
    alloc = PortAllocator()
    ports = [alloc.udp() for _ in range(40)] + [alloc.tcp() for _ in range(40)]
    assert len(set(ports)) == len(ports)
    assert all(1024 <= p <= 65535 for p in ports)
    for p in ports[:5]:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.bind(("127.0.0.1", p))  # raises if not free


def _bind_below_ephemeral(start: int) -> socket.socket:
    """A UDP socket bound to the first free port from ``start`` that the allocator may draw."""
    for port in range(start, ports.ephemeral_range()[0]):
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            sock.bind(("127.0.0.1", port))
            return sock
        except OSError:
            sock.close()
    raise AssertionError("no free port below the ephemeral range")


def test_port_allocator_draws_below_the_ephemeral_range() -> None:
    """Ports the kernel may hand to any client socket (bind(0), connect) meanwhile are never
    drawn, and a drawn port that something holds already is skipped."""
    lo, _ = ports.ephemeral_range()
    got = [PortAllocator().free(socket.SOCK_DGRAM, socket.SOCK_STREAM) for _ in range(20)]
    assert all(ports.LOWEST_PORT <= p < lo for p in got)
    with _bind_below_ephemeral(ports.LOWEST_PORT) as taken:
        busy = taken.getsockname()[1]
        with _bind_below_ephemeral(busy + 1) as probe:
            free = probe.getsockname()[1]
        draws = _Scripted([busy, free])
        got = PortAllocator(rng=draws).udp()
        # The held port was drawn first and skipped. The probe's port is the next draw, unless
        # a process beside this one (a parallel suite) bound it meanwhile: then a later draw.
        assert got != busy and draws.values == [] and ports.LOWEST_PORT <= got < lo


def test_port_allocator_without_room_below_the_ephemeral_range(monkeypatch) -> None:
    monkeypatch.setattr(ports, "ephemeral_range", lambda: (ports.LOWEST_PORT + 10, 65000))
    alloc = PortAllocator()
    got = [alloc.udp() for _ in range(5)]
    assert len(set(got)) == 5 and all(1024 <= p <= 65535 for p in got)


class _Scripted(random.Random):
    def __init__(self, values: list[int]) -> None:
        super().__init__()
        self.values = values

    def randint(self, a: int, b: int) -> int:
        return self.values.pop(0) if self.values else super().randint(a, b)


def test_plan_ports_contract_and_auto() -> None:
    contract = plan_ports([1, 3])
    assert contract[1] == VehiclePorts(1, 4560, 14540, 7447)
    assert contract[3] == VehiclePorts(3, 4562, 14542, 7449)
    auto = plan_ports([1, 2, 3], "auto")
    numbers = [n for p in auto.values() for n in (p.plant, p.gcs, p.zenoh)]
    assert len(set(numbers)) == 9
    with pytest.raises(ValueError, match="port mode"):
        plan_ports([1], "random")  # type: ignore[arg-type]


def test_a_port_drawn_by_one_process_is_not_drawn_by_another_until_it_exits() -> None:
    """Two runs started at once must not both get a port that neither has bound yet: the
    allocator of another process skips a port this one holds (gcs_tools.run.ports.reserve), and
    gets it once this one has exited; within one process two allocators never share one."""
    import subprocess
    import sys

    from tests.helpers import ROOT

    # A probed port is released before the holder reserves it: another suite on this machine
    # may take it meanwhile, so a port the holder could not reserve is probed anew.
    for attempt in range(20):
        with _bind_below_ephemeral(ports.LOWEST_PORT + 500 + 50 * attempt) as probe:
            port = probe.getsockname()[1]
        holder = subprocess.Popen(
            [sys.executable, "-c", "import sys; from gcs_tools.run import ports; "
             f"print(ports.reserve({port}), flush=True); sys.stdin.read()"],
            cwd=ROOT, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
        assert holder.stdout is not None
        if holder.stdout.readline().strip() == "True":
            break
        holder.communicate("", timeout=30)
    else:
        pytest.fail("no port could be reserved in 20 tries")
    try:
        draws = _Scripted([port])
        assert PortAllocator(rng=draws).udp() != port and draws.values == []  # held elsewhere
    finally:
        holder.communicate("", timeout=30)
    assert PortAllocator(rng=_Scripted([port])).udp() == port  # free again after its exit
    with pytest.raises(OSError, match="no free port"):
        PortAllocator(attempts=1, rng=_Scripted([port])).udp()  # this process has it now

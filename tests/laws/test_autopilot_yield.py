"""The autopilot's CPU yield between its answer and the rest of its step (autopilot.__main__,
``--no-yield``), and the layout that asks for it (gcs_tools.run.placement)."""

from __future__ import annotations

import logging
import os
import socket
from pathlib import Path

import pytest

import autopilot.__main__ as entry
from bench.inprocess import make_vehicle
from comms import hil
from comms.memory_network import MemoryNetwork
from gcs_tools.run import placement
from gcs_tools.run.launch import CpuPinning
from plant_sim.world import World
from scenario.loader import load_scenario

PAPER = Path(__file__).resolve().parents[2] / "scenarios" / "paper-fig3.4.yaml"


@pytest.mark.parametrize("yield_cpu", [True, False])
def test_the_answer_is_followed_by_a_yield_unless_told_not_to(
        yield_cpu: bool, monkeypatch: pytest.MonkeyPatch) -> None:
    sc = load_scenario(PAPER)
    vehicle = make_vehicle(sc, 1, MemoryNetwork(), logging.getLogger("test"))
    row = World(sc).navigation(0)[0]
    plant_side, vehicle_side = socket.socketpair(socket.AF_UNIX, socket.SOCK_DGRAM)
    yields = []
    monkeypatch.setattr(os, "sched_yield", lambda: yields.append(1))
    try:
        vehicle_side.setblocking(False)
        plant_side.send(hil.Framer(1, 1).state(10_000, row))
        served = entry._serve_plant(vehicle_side, hil.new_mavlink(1, hil.AUTOPILOT_COMPID),
                                    hil.Framer(1, hil.AUTOPILOT_COMPID), hil.SensorAssembler(),
                                    vehicle, None, yield_cpu)
        assert served
        answer = plant_side.recv(4096)
        assert hil.decode_actuators_datagram(hil.split_count(answer, hil.TX_COUNT)[1])
        assert len(yields) == (1 if yield_cpu else 0)
    finally:
        plant_side.close()
        vehicle_side.close()


def test_the_flag_parses() -> None:
    assert entry.parse_args(["--sysid", "1"]).yield_cpu
    assert not entry.parse_args(["--sysid", "1", "--no-yield"]).yield_cpu


def test_only_an_autopilot_alone_beside_the_plant_skips_the_yield() -> None:
    paper = placement.plan([0, 1], [1, 2, 3])
    assert paper is not None and paper.no_yield == {3}  # the paper layout: vehicle 3 beside it
    ten = placement.plan([0, 1], list(range(1, 11)))
    assert ten is not None and ten.no_yield == frozenset()  # several beside the plant: they yield
    two = placement.plan([0, 1], [1, 2])
    assert two is not None and two.no_yield == frozenset()  # none beside the plant


def test_the_launcher_passes_the_flags_of_the_plan() -> None:
    pinning = CpuPinning(say=lambda _msg: None)
    assert pinning.autopilot_flags(3) == []  # not pinned: nothing
    pinning.placement = placement.plan([0, 1], [1, 2, 3])
    assert "--no-yield" in pinning.autopilot_flags(3)
    assert "--no-yield" not in pinning.autopilot_flags(1)

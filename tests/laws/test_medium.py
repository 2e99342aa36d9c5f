"""The medium decides from the true positions, whatever the vehicle's navigation believes, and
carries a fixed station's packets to a vehicle."""

from __future__ import annotations

import math

import pytest

from autopilot.formation import Formation
from comms.config import parse_comms
from comms.medium import Medium
from comms.memory_network import MemoryNetwork
from comms.payload import Record

DT = 0.01
COMMS = {"period": 0.5, "latency": "range", "max_range": 300.0, "seed": 2}


def _formations(net: MemoryNetwork, cfg) -> dict[int, Formation]:
    import logging

    out = {}
    for j in (1, 2):
        f = Formation(j, cfg, [1, 2], net.bus(j), DT, logging.getLogger("t23"), fleet_known=True)
        f.configure({3 - j: 4.0}, 2.0, 1.0)
        f.rx_due = 0
        out[j] = f
    return out


def _run(medium_positions, nav_offset: float) -> dict[str, int | float]:
    """60 s of two vehicles 100 m apart (true), vehicle 2's navigation offset by nav_offset m;
    the medium is fed ``medium_positions(true)``. Vehicle 2's link counters at the end."""
    cfg = parse_comms(COMMS)
    net = MemoryNetwork(Medium(cfg, [1, 2], DT))
    forms = _formations(net, cfg)
    true = {1: (0.0, 0.0, 50.0), 2: (100.0, 0.0, 50.0)}
    nav = {1: true[1], 2: (100.0 + nav_offset, 0.0, 50.0)}  # what each vehicle believes
    for k in range(6000):
        t = k * DT
        net.deliver(t, medium_positions(true))
        for j, f in forms.items():
            f.rx_due = net.rx_due(j)
            f.step(t, 0.0, 2.0, nav[j])
            f.publish()
        net.settle(t, medium_positions(true))
    stats = forms[2].modem.stats(60.0).links[1]
    return stats | {"sent": forms[1].modem.sent}


def test_a_vehicle_200_m_off_in_its_navigation_gets_what_its_true_range_gives():
    # True range 100 m < max_range 300 m; the navigation says 300 m + (a stand-in for the
    # navigation filter: the plant's truth differs from the vehicle's estimate).
    got = _run(lambda true: true, nav_offset=200.0)
    assert got["out_of_range"] == 0 and got["sent"] - 1 <= got["delivered"] <= got["sent"]
    assert got["sent"] >= 100
    # the same medium fed with what the navigation believes would lose them all: the test
    # can tell the two apart
    believed = _run(lambda true: {1: true[1], 2: (300.0 + 1.0, 0.0, 50.0)}, nav_offset=200.0)
    assert believed["delivered"] == 0 and believed["out_of_range"] == got["delivered"]


def test_travel_time_is_the_true_range_over_the_sound_speed():
    cfg = parse_comms(COMMS)
    net = MemoryNetwork(Medium(cfg, [1, 2], DT))
    forms = _formations(net, cfg)
    pos = {1: (0.0, 0.0, 50.0), 2: (150.0, 0.0, 50.0)}
    samples = []
    for k in range(200):
        t = k * DT
        net.deliver(t, pos)
        forms[2].rx_due = net.rx_due(2)
        forms[2].modem.ingest()
        samples += forms[2].modem.take(t)
        data = forms[1].modem.prepare(t, 1.0)
        if data is not None:
            forms[1].modem.transmit(data)
        net.settle(t, pos)
    s = samples[0]
    assert s.arrival == pytest.approx(s.t + 150.0 / 1500.0)  # airtime 0 here
    assert s.due == pytest.approx(math.ceil((s.arrival - 1e-9) / DT) * DT)


def test_a_fixed_station_reaches_one_vehicle_through_the_medium():
    cfg = parse_comms({"period": 1.0, "latency": "range", "max_range": 500.0,
                       "loss": {"model": "bernoulli", "p": 0.3}, "seed": 5})
    net = MemoryNetwork(Medium(cfg, [1, 2], DT))
    forms = _formations(net, cfg)
    station, at = 100, (0.0, 0.0, 0.0)
    pos = {1: (300.0, 400.0, 0.0), 2: (600.0, 0.0, 0.0)}  # 500 m from the station; 600 m
    got: dict[int, list[Record]] = {1: [], 2: []}
    medium = net.relay.medium
    for k in range(20_000):
        t = k * DT
        net.deliver(t, pos)
        for j, f in forms.items():
            f.rx_due = net.rx_due(j)
            f.step(t, 0.0, 2.0)
            f.publish()
            got[j] += f.modem.take_stations()
        if k % 100 == 0:  # a fix every second, to vehicle 1 only
            medium.transmit(station, t, b"fix", at, receivers=[1])
            medium.transmit(station, t, b"far", at, receivers=[2])
        net.settle(t, pos)
    delivered = [r for r in got[1] if r.cause == "delivered"]
    n = len(got[1])
    assert n >= 198 and {r.cause for r in got[1]} == {"delivered", "lost"}
    assert abs(len(delivered) / n - 0.7) <= 4.0 * math.sqrt(0.21 / n)  # Bernoulli 0.3 applies
    assert all(r.data == b"fix" and r.sender == station for r in delivered)
    r = delivered[0]
    assert r.arrival == pytest.approx(r.t_sent + 500.0 / 1500.0)
    assert {r.cause for r in got[2]} == {"out_of_range"}  # 600 m > max_range
    assert forms[1].modem.stats(200.0).links[2]["delivered"] > 0  # the fleet's link goes on

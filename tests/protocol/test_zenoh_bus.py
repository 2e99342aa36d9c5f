"""FormationBus over real Zenoh sessions on free loopback ports (in-process and subprocesses)."""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap
import time
from collections.abc import Callable

import pytest
import zenoh

from comms.bus import FormationBus, MediumBus, session_config
from comms.payload import Record, decode, decode_records, encode, encode_plan, encode_records
from tests.helpers.faults import free_port


def endpoint(port: int) -> str:
    return f"tcp/127.0.0.1:{port}"


def wait_until(predicate: Callable[[], bool], timeout: float) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.005)
    return predicate()


def neighbours_alive(bus: FormationBus, timeout: float) -> bool:
    """Every neighbour's liveliness token seen (its subscribers are declared by then)."""
    return wait_until(lambda: set(bus.neighbours) <= bus.alive_neighbours(), timeout)


def relay_until_routed(vehicles: dict[int, FormationBus], medium: MediumBus,
                       timeout: float = 5.0) -> None:
    """Each vehicle's packet reaches the medium and the medium's batch reaches each vehicle
    (declarations travel after a session opens: repeat until both ways are routed)."""
    seen: set[int] = set()
    heard: set[int] = set()

    def routed() -> bool:
        for j, bus in vehicles.items():
            if j not in seen:
                bus.publish(encode(0, 0, 0.0))
            if j not in heard:
                medium.send(j, b"")
        time.sleep(0.02)
        seen.update(sender for sender, _ in medium.drain())
        for j, bus in vehicles.items():
            if bus.drain():
                heard.add(j)
        return seen >= set(vehicles) and heard >= set(vehicles)

    assert wait_until(routed, timeout), (seen, heard)
    time.sleep(0.1)
    medium.drain()
    for bus in vehicles.values():
        bus.drain()


def collect(drain: Callable[[], list], expected: int, timeout: float = 3.0) -> list:
    got: list = []
    wait_until(lambda: bool(got.extend(drain()) or len(got) >= expected), timeout)
    time.sleep(0.1)  # anything beyond what is expected would show up now
    return got + drain()


@pytest.mark.parametrize("mesh", [False, True], ids=["gossip-chain", "low-latency-mesh"])
def test_vehicles_reach_each_other_only_through_the_medium(mesh: bool):
    """Packets go to the medium and records to their receiver only, whether gossip completes a
    chain of explicit links or the links given are the full mesh (what mission.py launches:
    each vehicle connects to the lower ids, the medium to all; gossip off, low-latency
    transport), and the vehicles' handshakes (liveliness, linkage rows) reach each other."""
    ports = [free_port() for _ in range(4)]
    ids = [1, 2, 3]
    if mesh:
        connects = {j: [endpoint(ports[i]) for i in range(k)] for k, j in enumerate(ids)}
        medium_connect = [endpoint(p) for p in ports[:3]]
    else:  # a chain of explicit connections, 3 -> 2 -> 1 and the medium -> 3: gossip completes it
        connects = {j: [endpoint(ports[k - 1])] if k else [] for k, j in enumerate(ids)}
        medium_connect = [endpoint(ports[2])]
    vehicles = {
        j: FormationBus("alpha", j, set(ids) - {j}, listen=[endpoint(ports[k])],
                        connect=connects[j], mesh=mesh)
        for k, j in enumerate(ids)
    }
    medium = MediumBus("alpha", ids, listen=[endpoint(ports[3])], connect=medium_connect,
                       mesh=mesh)
    try:
        for bus in vehicles.values():
            bus.open()
        medium.open()
        assert all(neighbours_alive(bus, 5.0) for bus in vehicles.values())
        for j, bus in vehicles.items():
            bus.publish_gamma({i: 1.0 for i in ids if i != j})
        assert sorted(vehicles[3].query_gamma_rows(2.0)) == ids  # vehicle to vehicle
        relay_until_routed(vehicles, medium)
        for j, bus in vehicles.items():
            bus.publish(encode(1, 1000 * j, float(j)))
        got = collect(medium.drain, expected=3)
        assert sorted((i, decode(d).xi) for i, d in got) == [(1, 1.0), (2, 2.0), (3, 3.0)]
        time.sleep(0.1)
        assert all(bus.drain() == [] for bus in vehicles.values())  # nothing vehicle to vehicle
        records = {j: [Record(i, "delivered", 1_010_000, 1.0, 1.0, d) for i, d in got if i != j]
                   for j in ids}
        for j in ids:
            medium.send(j, encode_records(records[j]))
        for j, bus in vehicles.items():
            (batch,) = collect(bus.drain, expected=1)
            assert decode_records(batch) == records[j]  # its own records, and only those
    finally:
        medium.close()
        for bus in vehicles.values():
            bus.close()
    assert all(bus.closed for bus in vehicles.values())


def test_the_mesh_turns_gossip_off_and_the_low_latency_transport_on():
    def get(config: zenoh.Config, key: str) -> object:
        return json.loads(config.get_json(key))

    plain, mesh = session_config(), session_config(mesh=True)
    assert get(plain, "scouting/gossip/enabled") is True
    assert get(plain, "transport/unicast/lowlatency") is False
    assert get(mesh, "scouting/gossip/enabled") is False
    assert get(mesh, "transport/unicast/lowlatency") is True
    assert get(mesh, "transport/unicast/qos/enabled") is False  # Zenoh requires it off


def test_a_mesh_peer_falls_back_to_the_default_transport_with_another():
    """Both ends negotiate the low-latency transport: a mesh vehicle and a medium started
    without --zenoh-mesh still exchange packets and records."""
    port = free_port()
    vehicle = FormationBus("mix", 1, [], listen=[endpoint(port)], mesh=True)
    medium = MediumBus("mix", [1], connect=[endpoint(port)])
    try:
        vehicle.open()
        medium.open()
        relay_until_routed({1: vehicle}, medium)
        vehicle.publish(encode(5, 0, 2.5))
        assert [(s, decode(d).seq) for s, d in collect(medium.drain, 1)] == [(1, 5)]
    finally:
        medium.close()
        vehicle.close()


def test_drain_keeps_the_order_and_the_newest_maxlen():
    """Batches wait in the subscriber's ring until drained: in publication order, and past
    ``maxlen`` undrained ones the oldest go (the control loop drains every step)."""
    port = free_port()
    rx = FormationBus("order", 1, set(), listen=[endpoint(port)], maxlen=4)
    medium = MediumBus("order", [1, 2], connect=[endpoint(port)])
    try:
        rx.open()
        medium.open()
        relay_until_routed({1: rx}, medium)
        for k in range(3):
            medium.send(1, bytes([k]))
        assert collect(rx.drain, expected=3) == [b"\x00", b"\x01", b"\x02"]
        for k in range(3, 13):
            medium.send(1, bytes([k]))
        time.sleep(0.3)  # all ten arrive before the one drain
        assert rx.drain() == [bytes([k]) for k in (9, 10, 11, 12)]
    finally:
        medium.close()
        rx.close()


def test_fleet_names_isolate_two_groups():
    port = free_port()
    red = FormationBus("red", 1, [2], listen=[endpoint(port)])
    blue = FormationBus("blue", 1, [2], connect=[endpoint(port)])
    red_medium = MediumBus("red", [1, 2], connect=[endpoint(port)])
    blue_medium = MediumBus("blue", [1, 2], connect=[endpoint(port)])
    try:
        for bus in (red, blue, red_medium, blue_medium):
            bus.open()
        relay_until_routed({1: red}, red_medium)
        relay_until_routed({1: blue}, blue_medium)
        red.publish(encode(1, 0, 10.0))
        blue.publish(encode(1, 0, 110.0))
        assert [(i, decode(d).xi) for i, d in collect(red_medium.drain, 1)] == [(1, 10.0)]
        assert [(i, decode(d).xi) for i, d in collect(blue_medium.drain, 1)] == [(1, 110.0)]
    finally:
        for bus in (red_medium, blue_medium, red, blue):
            bus.close()
    with pytest.raises(ValueError, match="fleet name"):
        FormationBus("a/b", 1, [2])
    with pytest.raises(ValueError, match="fleet name"):
        MediumBus("a b", [1])


def test_preflight_plans_are_queried_pushed_cleared_and_garbage_is_counted():
    """The plan handshake outside the simulated channel: a vehicle's plan is the
    answer of its queryable and a put to every vehicle of the fleet (graph neighbours or not),
    a cleared mission a delete; undecodable puts and foreign keys are counted, never raised."""
    port, port2 = free_port(), free_port()
    one = FormationBus("plans", 1, [], listen=[endpoint(port)])
    two = FormationBus("plans", 2, [], listen=[endpoint(port2)],
                       connect=[endpoint(port)])  # no linkage between them
    intruder = None
    try:
        one.open()
        two.open()
        intruder = zenoh.open(session_config(connect=[endpoint(port2)]))
        assert one.query_plans(2.0) == {}  # no mission anywhere: no answer
        assert wait_until(lambda: two.query_plans(0.5) == {}, 5.0)
        one.publish_plan((2.0, 1.5))
        assert wait_until(lambda: two.query_plans(0.5) == {1: (2.0, 1.5)}, 5.0)
        got: list = []

        def pushed() -> bool:
            # A put reaches only the subscribers its session has heard of: two's subscriber
            # declaration can still be on its way (a loaded machine, CI) after two's query
            # reached one's queryable, so the same plan is put again until it has been routed.
            one.publish_plan((2.0, 1.5))
            time.sleep(0.05)
            got.extend(two.drain_plans())
            return (1, (2.0, 1.5)) in got

        assert wait_until(pushed, 5.0)
        assert (1, (2.0, 1.5)) in one.drain_plans()  # its own put too (FleetPlans skips it)
        one.publish_plan(None)
        got.clear()
        assert wait_until(lambda: got.extend(two.drain_plans()) or (1, None) in got, 5.0)
        assert two.query_plans(0.5) == {}
        junk: list = []

        def forged() -> bool:  # put until the intruder's session is routed to vehicle 2
            intruder.put("formation/plans/7/plan", b"\x01")  # too short
            intruder.put("formation/plans/x/plan", encode_plan((1.0,)))  # not a sysid
            time.sleep(0.05)
            junk.extend(two.drain_plans())
            return two.bad_plans >= 2

        assert wait_until(forged, 5.0) and junk == []
    finally:
        if intruder is not None:
            intruder.close()
        two.close()
        one.close()


def test_client_mode_through_a_router():
    port = free_port()
    config = zenoh.Config()
    config.insert_json5("mode", json.dumps("router"))
    config.insert_json5("scouting/multicast/enabled", "false")
    config.insert_json5("listen/endpoints", json.dumps([endpoint(port)]))
    router = zenoh.open(config)
    buses = {j: FormationBus("alpha", j, [3 - j], router=endpoint(port)) for j in (1, 2)}
    medium = MediumBus("alpha", [1, 2], router=endpoint(port))
    try:
        for bus in buses.values():
            bus.open()
        medium.open()
        assert all(neighbours_alive(bus, 5.0) for bus in buses.values())
        relay_until_routed(buses, medium)
        buses[1].publish(encode(3, 0, 1.0))
        assert [(s, decode(d).seq) for s, d in collect(medium.drain, 1)] == [(1, 3)]
    finally:
        medium.close()
        for bus in buses.values():
            bus.close()
        router.close()
    assert json.loads(session_config(router="tcp/h:1").get_json("mode")) == "client"
    with pytest.raises(ValueError, match="router"):
        session_config(connect=["tcp/h:1"], router="tcp/h:2")
    with pytest.raises(ValueError, match="mesh"):
        session_config(router="tcp/h:1", mesh=True)


CHILD = textwrap.dedent("""
    import sys, time
    from comms.bus import FormationBus
    from comms.payload import encode
    port, mode = int(sys.argv[1]), sys.argv[2]
    with FormationBus("alpha", 2, [1], connect=[f"tcp/127.0.0.1:{port}"]) as bus:
        deadline = time.monotonic() + 5.0  # the neighbours' liveliness tokens
        while not set(bus.neighbours) <= bus.alive_neighbours() and time.monotonic() < deadline:
            time.sleep(0.01)
        time.sleep(0.2)  # the medium's subscriber reaches this session
        bus.publish(encode(0, 0, 42.0))
        print("published", flush=True)
        if mode == "hold":
            time.sleep(60)
        time.sleep(0.2)
    print("closed", flush=True)
""")


def spawn_child(port: int, mode: str) -> subprocess.Popen:
    # A fresh interpreter: Zenoh does not survive os.fork.
    return subprocess.Popen(
        [sys.executable, "-c", CHILD, str(port), mode], stdout=subprocess.PIPE, text=True
    )


def test_liveliness_reports_a_killed_process():
    port = free_port()
    with FormationBus("alpha", 1, [2], listen=[endpoint(port)]) as bus, \
            MediumBus("alpha", [1, 2], connect=[endpoint(port)]) as medium:
        child = spawn_child(port, "hold")
        try:
            assert child.stdout is not None
            assert child.stdout.readline().strip() == "published"
            assert wait_until(lambda: 2 in bus.alive_neighbours(), 5.0)
            samples = []
            assert wait_until(lambda: bool(samples.extend(medium.drain()) or samples), 2.0)
            assert decode(samples[0][1]).xi == 42.0  # a packet crossed the process boundary
            events = bus.drain_events()
            assert [(e.sender, e.alive) for e in events] == [(2, True)]
            t_kill = time.monotonic()
            child.kill()
            child.wait(5.0)
            assert wait_until(lambda: 2 not in bus.alive_neighbours(), 1.0)
            (gone,) = bus.drain_events()
            assert (gone.sender, gone.alive) == (2, False)
            assert gone.t_wall - t_kill < 1.0
        finally:
            if child.poll() is None:
                child.kill()
                child.wait(5.0)


def test_a_process_using_the_bus_exits_promptly():
    port = free_port()
    with FormationBus("alpha", 1, [2], listen=[endpoint(port)]) as bus:
        child = spawn_child(port, "exit")
        try:
            assert child.stdout is not None
            assert child.stdout.readline().strip() == "published"
            assert child.stdout.readline().strip() == "closed"
            t_closed = time.monotonic()
            assert child.wait(5.0) == 0
            assert time.monotonic() - t_closed < 2.0
            # its token went with the closed session
            assert wait_until(lambda: 2 not in bus.alive_neighbours(), 1.0)
        finally:
            if child.poll() is None:
                child.kill()
                child.wait(5.0)


def test_waits_return_when_the_hop_arrives_and_time_out_when_nothing_comes():
    """FormationBus.wait (the medium's records) and MediumBus.wait (a vehicle's packet) poll
    their ring channel: True once a sample is in (and drain then holds it), False after the
    timeout when nothing was sent, whether or not they spin first."""
    port = free_port()
    with FormationBus("waits", 1, [], listen=[endpoint(port)]) as bus, \
            MediumBus("waits", [1], connect=[endpoint(port)]) as medium:
        relay_until_routed({1: bus}, medium)
        for spin in (0.0, 0.5e-3):
            bus.spin = medium.spin = spin
            t0 = time.monotonic()
            assert not bus.wait(0.05) and not medium.wait(0.05)
            assert time.monotonic() - t0 >= 0.095
            medium.send(1, encode_records([Record(2, "delivered", 10_000, 0.01, 0.0, b"x")]))
            assert bus.wait(5.0)
            assert [r.data for b in bus.drain() for r in decode_records(b)] == [b"x"]
            bus.publish(encode(3, 0, 7.0))
            assert medium.wait(5.0)
            assert [(i, decode(d).xi) for i, d in medium.drain()] == [(1, 7.0)]
            assert bus.drain() == [] and medium.drain() == []


@pytest.mark.parametrize("module", ["autopilot", "plant_sim"])
@pytest.mark.parametrize("extra", [["--zenoh-mesh"], ["--zenoh-connect", "tcp/127.0.0.1:2"]])
def test_a_router_endpoint_with_peer_flags_is_a_usage_error(module, extra, capsys):
    import importlib

    parse_args = importlib.import_module(f"{module}.__main__").parse_args
    base = ["--sysid", "1"] if module == "autopilot" else ["--scenario", "s.yaml"]
    with pytest.raises(SystemExit) as exit_info:
        parse_args([*base, "--zenoh-router", "tcp/127.0.0.1:1", *extra])
    assert exit_info.value.code == 2
    assert "--zenoh-router (client of that router) excludes" in capsys.readouterr().err

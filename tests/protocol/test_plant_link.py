"""The plant link's sockets (comms.plant_link): the Unix datagram link beside the UDP port, and
a plant that answers an autopilot on whichever socket it was heard on."""

from __future__ import annotations

import logging
import socket

import pytest

from comms import busy_wait, hil
from comms.plant_link import (
    UNIX_AVAILABLE,
    AutopilotEndpoint,
    describe,
    local_name,
    plant_local_socket,
)
from plant_sim.server import PlantServer
from plant_sim.world import World
from scenario.loader import load_scenario
from tests.helpers.faults import free_port

pytestmark = pytest.mark.skipif(not UNIX_AVAILABLE, reason="abstract Unix sockets are Linux's")


def test_the_unix_endpoint_connects_once_the_plant_is_up_and_datagrams_keep_their_bounds():
    port = free_port()
    ap = AutopilotEndpoint("unix", "127.0.0.1", port)
    try:
        assert not ap.connected  # nobody has bound the name yet
        with pytest.raises(OSError):
            ap.sock.send(b"hello")
        plant = plant_local_socket(port)
        assert plant is not None
        try:
            assert ap.connect()
            ap.sock.send(b"one")
            ap.sock.send(b"two")
            busy_wait.wait_readable([plant], 2.0)
            first, addr = plant.recvfrom(100)
            second, _ = plant.recvfrom(100)
            assert (first, second) == (b"one", b"two")
            plant.sendto(b"state", addr)  # the plant answers the address it heard
            assert busy_wait.wait_readable([ap.sock], 2.0)
            assert ap.sock.recv(100) == b"state"
            assert describe(addr) == "unix (local link)"
            # A second plant on this host cannot take the same name: it runs UDP only.
            assert plant_local_socket(port) is None
        finally:
            plant.close()
    finally:
        ap.close()


def test_udp_endpoint_and_bad_kind():
    ap = AutopilotEndpoint("udp", "127.0.0.1", free_port())
    try:
        assert ap.connected and ap.sock.family == socket.AF_INET
        assert ap.describe().startswith("127.0.0.1:")
    finally:
        ap.close()
    with pytest.raises(ValueError, match="udp, unix"):
        AutopilotEndpoint("tcp", "127.0.0.1", 1)
    assert local_name(4560) == "\0auv-sitl/plant/4560"
    assert describe(("127.0.0.1", 4560)) == "127.0.0.1:4560"


def test_the_plant_answers_on_the_socket_it_heard_the_vehicle_on():
    """PlantServer: a vehicle heard on the Unix socket gets its origin and states there, one
    heard on UDP on UDP (tests the wiring, not a whole run)."""
    sc = load_scenario("scenarios/paper-fig3.4.yaml")
    world = World(sc)
    ports = {v.id: free_port() for v in sc.vehicles}
    server = PlantServer(world, ports, "127.0.0.1", 1.0, False, 1.0, logging.getLogger("t"))
    unix = AutopilotEndpoint("unix", "127.0.0.1", ports[1])
    udp = AutopilotEndpoint("udp", "127.0.0.1", ports[2])
    try:
        framer1, framer2 = hil.Framer(1, hil.AUTOPILOT_COMPID), hil.Framer(2, hil.AUTOPILOT_COMPID)
        unix.sock.send(framer1.actuators(0, 0.0, 0.0, 0.0, 0))
        udp.sock.send(framer2.actuators(0, 0.0, 0.0, 0.0, 0))
        for _ in range(10):
            server._receive(0.2)
            if all(p.addr is not None for p in server.ports[:2]):
                break
        assert server.ports[0].tx is server.ports[0].local
        assert server.ports[1].tx is server.ports[1].sock
        server._send_state()
        for ep in (unix, udp):
            got = b""
            for _ in range(5):  # the origin first, then the state
                if not busy_wait.wait_readable([ep.sock], 2.0):
                    break
                got = ep.sock.recv(65535)
                if hil.decode_sensors(hil.split_count(got, hil.RX_COUNT)[1]) is not None:
                    break
            assert hil.decode_sensors(hil.split_count(got, hil.RX_COUNT)[1]) is not None
    finally:
        unix.close()
        udp.close()
        server.close()

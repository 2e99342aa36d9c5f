"""Loopback port allocation and each run's port plan.

The contract's default ports per vehicle are :mod:`comms.ports` (plant 4560+j-1, GCS
14540+j-1, Zenoh 7447+j-1). Tests and parallel runs on one machine use
:class:`PortAllocator` instead, which asks the OS for free ports.
"""

from __future__ import annotations

import fcntl
import os
import random
import socket
import tempfile
import threading
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

from comms.ports import gcs_port, plant_port, zenoh_port

LOOPBACK = "127.0.0.1"

PortMode = Literal["contract", "auto"]


EPHEMERAL_RANGE = Path("/proc/sys/net/ipv4/ip_local_port_range")
LOWEST_PORT = 20000  # above the contract's fixed ports and most registered services


def ephemeral_range() -> tuple[int, int]:
    """The ports the kernel hands out for ``bind(0)`` and outgoing connections."""
    try:
        lo, hi = (int(x) for x in EPHEMERAL_RANGE.read_text().split())
        return lo, hi
    except (OSError, ValueError):
        return 32768, 60999  # Linux's default


RESERVATIONS = Path(tempfile.gettempdir()) / "auv-sitl-ports.lock"
_reserve_lock = threading.Lock()
_reserved_here: set[int] = set()  # ports this process holds
_reservations_fd: int | None = None


def reserve(port: int) -> bool:
    """Hold ``port`` for the rest of this process's life against every other process's
    :class:`PortAllocator` on this machine; False if one of them (or this process) has it.

    The hold is a one-byte POSIX lock at offset ``port`` of one shared file
    (:data:`RESERVATIONS`): the kernel drops it when the process exits, however it ends, so
    nothing is left to clean up. Two runs started at once (test workers, parallel sweeps,
    mission.py by hand) would otherwise both find a port free in the second between drawing
    it and their children binding it. POSIX locks never conflict within one process, hence
    the set of this process's own. Without the shared file (not writable) the bind check is
    all there is.
    """
    global _reservations_fd
    with _reserve_lock:
        if port in _reserved_here:
            return False
        if _reservations_fd is None:
            try:
                _reservations_fd = os.open(RESERVATIONS, os.O_RDWR | os.O_CREAT, 0o666)
            except OSError:
                _reservations_fd = -1
        if _reservations_fd >= 0:
            try:
                fcntl.lockf(_reservations_fd, fcntl.LOCK_EX | fcntl.LOCK_NB, 1, port)
            except OSError:
                return False
        _reserved_here.add(port)
        return True


class PortAllocator:
    """Hands out free loopback ports, never the same one twice.

    A port is drawn at random below the kernel's ephemeral range (``ephemeral_range``) and
    kept if it binds and :func:`reserve` holds it for this process. The socket is closed
    again before the child process binds it, so something else could take the port in
    between: another run's allocator cannot (the reservation), and drawing outside the
    ephemeral range rules out the usual other culprit, the ephemeral ports the run's own
    processes (and every other program) get for their client sockets and Zenoh connections:
    with ports from ``bind(0)`` a 30-vehicle run lost one of its 90 ports in 1 of 7 starts.
    Nor is a port handed out twice within one process (the reservation again).
    Where the ephemeral range leaves no room below it, ports come from ``bind(0)``.
    """

    def __init__(self, host: str = LOOPBACK, attempts: int = 50,
                 rng: random.Random | None = None) -> None:
        self.host = host
        self.attempts = attempts
        self.rng = rng or random.Random()
        self.lo, self.hi = LOWEST_PORT, ephemeral_range()[0] - 1

    def _candidate(self, kind: int) -> int:
        if self.hi - self.lo >= 1000:
            return self.rng.randint(self.lo, self.hi)
        with socket.socket(socket.AF_INET, kind) as sock:
            sock.bind((self.host, 0))
            return sock.getsockname()[1]

    def free(self, *kinds: int) -> int:
        """A port free for every socket kind given (socket.SOCK_DGRAM, SOCK_STREAM)."""
        for _ in range(self.attempts):
            port = self._candidate(kinds[0])
            if all(self._bindable(kind, port) for kind in kinds) and reserve(port):
                return port
        raise OSError(f"no free port on {self.host} after {self.attempts} attempts")

    def _bindable(self, kind: int, port: int) -> bool:
        with socket.socket(socket.AF_INET, kind) as sock:
            try:
                sock.bind((self.host, port))
            except OSError:
                return False
        return True

    def udp(self) -> int:
        """A free UDP port."""
        return self.free(socket.SOCK_DGRAM)

    def tcp(self) -> int:
        """A free TCP port."""
        return self.free(socket.SOCK_STREAM)


@dataclass(frozen=True)
class VehiclePorts:
    """The three ports of one vehicle."""

    sysid: int
    plant: int  # UDP, bound by the plant
    gcs: int  # UDP, bound by the autopilot
    zenoh: int  # TCP, the autopilot's Zenoh listen endpoint


def plan_ports(
    ids: Iterable[int], mode: PortMode = "contract", allocator: PortAllocator | None = None
) -> dict[int, VehiclePorts]:
    """Ports for every vehicle id: the contract defaults, or free ones (``auto``)."""
    if mode == "contract":
        return {j: VehiclePorts(j, plant_port(j), gcs_port(j), zenoh_port(j)) for j in ids}
    if mode != "auto":
        raise ValueError(f"unknown port mode {mode!r} (expected 'contract' or 'auto')")
    alloc = allocator if allocator is not None else PortAllocator()
    return {j: VehiclePorts(j, alloc.udp(), alloc.udp(), alloc.tcp()) for j in ids}

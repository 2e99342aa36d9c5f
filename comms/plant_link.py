"""The sockets of the plant <-> autopilot link: UDP (the contract's ports) or, for processes on
one host, Unix datagram sockets carrying the same MAVLink frames.

The plant always binds its UDP port per vehicle (``4560+j-1``: attach mode, outside autopilots)
and, beside it, a Unix datagram socket in Linux's abstract namespace named after that port
(:func:`local_name`): no file to clean up, gone with the process. An autopilot started with
``--plant-link unix`` (gcs_tools launches them so) speaks to that one instead: the same
datagrams, without the IP stack on every send (bench/README.md, "The local plant link").

Datagram boundaries, order and loss behave as on loopback UDP; the plant learns the
autopilot's address from its first datagram on either socket, as before.
"""

from __future__ import annotations

import socket
import sys

KINDS = ("udp", "unix")
UNIX_AVAILABLE = sys.platform.startswith("linux")  # the abstract namespace is Linux's


def local_name(port: int) -> str:
    """The abstract Unix socket name of the plant's link for UDP ``port``."""
    return f"\0auv-sitl/plant/{port}"


def plant_local_socket(port: int) -> socket.socket | None:
    """The plant's Unix datagram socket beside UDP ``port`` (None where there is none: not
    Linux, or the name is taken by another plant on this host)."""
    if not UNIX_AVAILABLE:
        return None
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    try:
        sock.bind(local_name(port))
    except OSError:
        sock.close()
        return None
    sock.setblocking(False)
    return sock


def describe(addr: object) -> str:
    """An address as a log line shows it (``host:port``, or ``unix`` for a local peer)."""
    if isinstance(addr, tuple) and len(addr) >= 2:
        return f"{addr[0]}:{addr[1]}"
    return "unix (local link)"


class AutopilotEndpoint:
    """The autopilot's end: a non-blocking datagram socket to the plant. ``connect()`` is
    called until it succeeds (a Unix peer must exist before one can connect to it; the plant
    may start after the autopilot); sends before that fail like sends to an absent UDP peer."""

    def __init__(self, kind: str, host: str, port: int) -> None:
        if kind not in KINDS:
            raise ValueError(f"plant link must be one of {', '.join(KINDS)}, got {kind!r}")
        if kind == "unix" and not UNIX_AVAILABLE:
            raise ValueError("--plant-link unix needs Linux (abstract Unix sockets)")
        self.kind = kind
        self.host = host
        self.port = port
        if kind == "udp":
            self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            self.sock.bind(("127.0.0.1" if host.startswith("127.") else "0.0.0.0", 0))
        else:
            self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
            self.sock.bind("")  # Linux autobind: an abstract name of the kernel's choosing
        self.sock.setblocking(False)
        self.connected = False
        self.connect()

    def connect(self) -> bool:
        """Point the socket at the plant; True once it is (always at once for UDP)."""
        if not self.connected:
            try:
                self.sock.connect((self.host, self.port) if self.kind == "udp"
                                  else local_name(self.port))
                self.connected = True
            except OSError:  # no plant bound yet (unix)
                pass
        return self.connected

    def describe(self) -> str:
        return (f"{self.host}:{self.port}" if self.kind == "udp"
                else f"unix link of port {self.port}")

    def close(self) -> None:
        self.sock.close()

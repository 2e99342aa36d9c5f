"""``--gcs-out udpout:HOST:PORT``: relay a run's MAVLink traffic to another ground station.

Every message the runner's vehicle links receive (what goes into the tlog) is sent, as the
same frame, to HOST:PORT from one UDP socket; QGroundControl listening on its default UDP
port 14550 sees the vehicles appear (their own system ids, HEARTBEAT, GLOBAL_POSITION_INT on
the scenario's origin, ...). Whatever that station sends back to the socket goes to the
vehicle its ``target_system`` names (to every vehicle for 0 or no target, e.g. its
HEARTBEAT), through the runner's own link, so its parameter and mission requests work and
the autopilots see no extra peer (and send no extra telemetry).

Why a relay and not a second GCS peer per vehicle: QGroundControl learns a vehicle's address
from the first datagram it receives, so something must send first; relaying what the runner
already receives costs the autopilots nothing, and nothing at all when no station listens.
"""

from __future__ import annotations

import contextlib
import logging
import socket
import threading
from collections.abc import Mapping

from pymavlink.dialects.v20 import common as mavlink

from gcs_tools.link.client import VehicleLink
from gcs_tools.link.transport import receive_datagrams

log = logging.getLogger("mission")


def parse_udpout(text: str) -> tuple[str, int]:
    """``udpout:HOST:PORT`` (or ``HOST:PORT``) -> (host, port); ValueError if malformed."""
    body = text.removeprefix("udpout:")
    host, sep, port = body.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise ValueError(f"expected udpout:HOST:PORT (e.g. udpout:127.0.0.1:14550), got {text!r}")
    return host, int(port)


class GcsForwarder:
    """Relays between the run's vehicle links and one other ground station over UDP."""

    def __init__(self, address: tuple[str, int], links: Mapping[int, VehicleLink]) -> None:
        self.address = address
        self.links = links
        self.sent = 0
        self.relayed = 0
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.settimeout(0.1)
        self._mav = mavlink.MAVLink(None)
        self._mav.robust_parsing = True
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def start(self) -> GcsForwarder:
        for link in self.links.values():
            link.add_tap(self.forward)
        self._thread = threading.Thread(target=self._receive_loop, name="gcs-out", daemon=True)
        self._thread.start()
        return self

    def forward(self, msg: mavlink.MAVLink_message) -> None:
        """Send one received message on (called in the links' receive threads)."""
        with self._lock, contextlib.suppress(OSError):  # nobody listening: ICMP refused
            self._sock.sendto(bytes(msg.get_msgbuf()), self.address)
            self.sent += 1

    def _receive_loop(self) -> None:
        for data in receive_datagrams(self._sock, self._stop):
            for msg in self._mav.parse_buffer(data) or ():
                if msg.get_type() == "BAD_DATA":
                    continue
                target = getattr(msg, "target_system", 0)
                targets = self.links.values() if target == 0 else [self.links.get(target)]
                for link in targets:
                    if link is not None:
                        link.send_raw(msg.get_msgbuf())
                        self.relayed += 1

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(2.0)
        self._sock.close()
        log.info("gcs-out %s:%d: %d messages sent, %d relayed to the vehicles",
                 *self.address, self.sent, self.relayed)

"""``python -m bench.echo_autopilot --sysid J --plant-port P``: the lockstep's transport alone.

A stand-in autopilot for the benchmark's ``transport`` case: it says hello to the plant with a
HEARTBEAT, then answers every state at once with a fixed HIL_ACTUATOR_CONTROLS (armed, AUTO),
through the same sockets, codec and wait (comms.hil) as the real autopilot, but without the
laws, the Zenoh link or the telemetry. A plant driven by these runs as fast as the lockstep's
MAVLink transport allows on the machine: the ceiling of the SITL's real-time factor. It exits
once the plant has been silent for ``--idle`` s (the plant exits after its duration), if the
plant never speaks within ``STARTUP_TIMEOUT`` s, or on SIGINT/SIGTERM.
"""

from __future__ import annotations

import argparse
import signal
import sys
import time

from pymavlink.dialects.v20 import common as mavlink2

from comms import busy_wait, hil
from comms.plant_link import KINDS, UNIX_AVAILABLE, AutopilotEndpoint

THRUST = 0.5  # the fixed command: half thrust, fins centred
STARTUP_TIMEOUT = 120.0  # wall s to wait for the plant's first state (it compiles at start-up)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.echo_autopilot",
                                 description=__doc__.split("\n")[0])
    ap.add_argument("--sysid", type=int, required=True, help="vehicle system id J")
    ap.add_argument("--plant-port", type=int, required=True, help="the plant's port of vehicle J")
    ap.add_argument("--plant-link", choices=KINDS, default="unix" if UNIX_AVAILABLE else "udp",
                    help="as the autopilot's (default unix, as gcs_tools launches them)")
    ap.add_argument("--idle", type=float, default=3.0,
                    help="exit after the plant was silent this many wall s (default 3)")
    args = ap.parse_args(argv)

    stop = []
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.append(True))
    endpoint = AutopilotEndpoint(args.plant_link, "127.0.0.1", args.plant_port)
    sock = endpoint.sock
    framer = hil.Framer(args.sysid, hil.AUTOPILOT_COMPID)
    mav = hil.new_mavlink(args.sysid, hil.AUTOPILOT_COMPID)
    hello = mav.heartbeat_encode(mavlink2.MAV_TYPE_SUBMARINE, mavlink2.MAV_AUTOPILOT_GENERIC,
                                 hil.ARMED_AUTO, 0, mavlink2.MAV_STATE_ACTIVE)
    started = time.monotonic()
    heard: float | None = None  # the idle timer runs once the plant has spoken
    while not stop:
        if not busy_wait.wait_readable([sock], 0.1):
            now = time.monotonic()
            if (now - started > STARTUP_TIMEOUT) if heard is None else (now - heard > args.idle):
                break
            endpoint.connect()
            try:
                sock.send(framer.pack(hello))  # until the plant knows our address
            except OSError:
                pass
            continue
        while True:
            try:
                data = sock.recv(4096)
            except (BlockingIOError, InterruptedError, ConnectionRefusedError):
                break  # ConnectionRefused: the ICMP answer to a hello sent before the plant was up
            heard = time.monotonic()
            sample = hil.decode_sensors(hil.split_count(data, hil.RX_COUNT)[1])  # the medium's
            if sample is not None:
                sock.send(framer.actuators(sample.time_usec, 0.0, 0.0, THRUST, hil.ARMED_AUTO))
    sock.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())

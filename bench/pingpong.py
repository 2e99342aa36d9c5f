"""``python -m bench.pingpong [--rounds N]``: what one datagram round trip between two processes
costs on this machine, over loopback UDP and over a Unix datagram socket pair (the plant link's
two transports, comms.plant_link), with the processes on two CPUs and on one.

A probe, not a case of ``python -m bench``: it prints one JSON object, microseconds of wall time
and of the parent's CPU time per round trip (the child echoes each datagram at once).
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import sys
import time

MESSAGE = b"x" * 120  # about a sensor datagram


def _pair(kind: str) -> tuple[socket.socket, socket.socket]:
    if kind == "unix":
        return socket.socketpair(socket.AF_UNIX, socket.SOCK_DGRAM)
    a = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    b = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    a.bind(("127.0.0.1", 0))
    b.bind(("127.0.0.1", 0))
    a.connect(b.getsockname())
    b.connect(a.getsockname())
    return a, b


def round_trip(kind: str, cpus: tuple[int, int], rounds: int) -> dict[str, float]:
    """(wall us, parent CPU us) per round trip of ``rounds``, parent on cpus[0], echo on
    cpus[1]."""
    a, b = _pair(kind)
    pid = os.fork()
    if pid == 0:  # the echo
        try:
            os.sched_setaffinity(0, {cpus[1]})
            a.close()
            b.settimeout(10.0)
            for _ in range(rounds):
                b.send(b.recv(2048))
        finally:
            os._exit(0)
    try:
        os.sched_setaffinity(0, {cpus[0]})
        b.close()
        a.settimeout(10.0)
        t0, c0 = time.perf_counter(), time.process_time()
        for _ in range(rounds):
            a.send(MESSAGE)
            a.recv(2048)
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    finally:
        os.waitpid(pid, 0)
        a.close()
    return {"wall_us": round(wall / rounds * 1e6, 1), "parent_cpu_us": round(cpu / rounds * 1e6, 1)}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.pingpong",
                                 description=__doc__.split("\n")[0])
    ap.add_argument("--rounds", type=int, default=20000, help="round trips per figure")
    args = ap.parse_args(argv)
    if not hasattr(os, "sched_setaffinity") or not hasattr(os, "fork"):
        print("bench.pingpong: needs Linux (fork, sched_setaffinity)", file=sys.stderr)
        return 2
    cpus = sorted(os.sched_getaffinity(0))
    layouts = {"two_cpus": (cpus[0], cpus[-1]), "one_cpu": (cpus[0], cpus[0])}
    out = {f"{kind}_{name}": round_trip(kind, layout, args.rounds)
           for kind in ("udp", "unix") for name, layout in layouts.items()}
    out["cpus"] = len(cpus)
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())

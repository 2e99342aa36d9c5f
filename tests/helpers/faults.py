"""Helpers for the fault, fuzz and security tests: real processes on free loopback
ports, a raw MAVLink ground station, log and socket inspection.

Every process is started in its own session and stopped by :meth:`Procs.stop_all` (a context
manager), whatever the test does.
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import yaml
from pymavlink.dialects.v20 import common as mavlink2

from comms.mavudp import new_mavlink, parse_datagram
from gcs_tools.run.ports import PortAllocator
from tests.helpers import ROOT

M = mavlink2


_PORTS = PortAllocator()


def free_port() -> int:
    """A loopback port free for UDP and TCP, never the same twice in this test process."""
    return _PORTS.free(socket.SOCK_DGRAM, socket.SOCK_STREAM)


def wait_for(predicate: Callable[[], Any], timeout: float, period: float = 0.02) -> Any:
    """The first truthy value of ``predicate()`` within ``timeout`` wall s, else its last."""
    deadline = time.monotonic() + timeout
    while True:
        value = predicate()
        if value or time.monotonic() > deadline:
            return value
        time.sleep(period)


def write_yaml(path: Path, data: dict) -> Path:
    path.write_text(yaml.safe_dump(data))
    return path


class Procs:
    """Child processes of one test, each logging to ``<dir>/<name>.log``."""

    def __init__(self, log_dir: Path) -> None:
        self.log_dir = Path(log_dir)
        self.procs: dict[str, subprocess.Popen] = {}

    def start(self, name: str, argv: list[str]) -> subprocess.Popen:
        log = open(self.log_dir / f"{name}.log", "wb")  # noqa: SIM115 - the child holds it
        env = {**os.environ, "PYTHONUNBUFFERED": "1",
               "PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")}
        proc = subprocess.Popen(argv, cwd=ROOT, stdout=log, stderr=subprocess.STDOUT,
                                stdin=subprocess.DEVNULL, env=env, start_new_session=True)
        log.close()
        self.procs[name] = proc
        return proc

    def log(self, name: str) -> str:
        path = self.log_dir / f"{name}.log"
        return path.read_text(errors="replace") if path.exists() else ""

    def wait_log(self, name: str, text: str, timeout: float) -> bool:
        return bool(wait_for(lambda: text in self.log(name), timeout, 0.05))

    def stop(self, name: str, timeout: float = 5.0) -> int | None:
        """SIGTERM (SIGKILL after ``timeout``); the exit status, None if it had to be killed."""
        proc = self.procs[name]
        if proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
            try:
                return proc.wait(timeout)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait()
                return None
        return proc.returncode

    def stop_all(self) -> None:
        for name, proc in self.procs.items():
            if proc.poll() is None:
                self.stop(name)

    def __enter__(self) -> Procs:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop_all()


def plant_argv(scenario: Path, ports: dict[int, int], *extra: str) -> list[str]:
    argv = [sys.executable, "-m", "plant_sim", "--scenario", str(scenario)]
    for j, port in ports.items():
        argv += ["--port", f"{j}={port}"]
    return argv + list(extra)


def autopilot_argv(sysid: int, plant_port: int, gcs_port: int, *extra: str) -> list[str]:
    return [sys.executable, "-m", "autopilot", "--sysid", str(sysid), "--plant-port",
            str(plant_port), "--gcs-port", str(gcs_port), *extra]


class RawGcs:
    """A ground station on a loopback UDP socket that sends exactly what a test crafts (signed
    with ``key`` if given) and collects what the vehicle answers."""

    def __init__(self, port: int, key: bytes | None = None, sysid: int = 255,
                 compid: int = 190, link_id: int = 0) -> None:
        self.addr = ("127.0.0.1", port)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.02)
        self.mav = new_mavlink(sysid, compid, key, link_id=link_id)
        self.rx = new_mavlink(sysid, compid, key, link_id=link_id)
        self.inbox: list[Any] = []

    def close(self) -> None:
        self.sock.close()

    def __enter__(self) -> RawGcs:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def frame(self, msg: Any) -> bytes:
        return msg.pack(self.mav)

    def send(self, msg_or_frame: Any) -> bytes:
        data = msg_or_frame if isinstance(msg_or_frame, bytes | bytearray) \
            else self.frame(msg_or_frame)
        self.sock.sendto(bytes(data), self.addr)
        return bytes(data)

    def pump(self, duration: float = 0.0) -> list[Any]:
        """Read what arrived (for ``duration`` wall s at least) into ``inbox``; the new ones."""
        new: list[Any] = []
        deadline = time.monotonic() + duration
        while True:
            try:
                data = self.sock.recv(65535)
            except (TimeoutError, BlockingIOError):
                if time.monotonic() >= deadline:
                    self.inbox += new
                    return new
                continue
            except ConnectionRefusedError:
                continue
            new += [m for m in parse_datagram(self.rx, data) if m.get_msgId() >= 0]
            if len(new) >= 256 and time.monotonic() >= deadline:
                self.inbox += new
                return new

    def expect(self, mtype: str, timeout: float = 2.0,
               where: Callable[[Any], bool] = lambda m: True) -> Any | None:
        """The first message of type ``mtype`` (taken out of the inbox) matching ``where``."""
        deadline = time.monotonic() + timeout
        fresh = self.inbox
        offset = 0
        while True:
            for k, m in enumerate(fresh):
                if m.get_type() == mtype and where(m):
                    return self.inbox.pop(offset + k)
            if time.monotonic() > deadline:
                return None
            offset = len(self.inbox)
            fresh = self.pump()

    def texts(self) -> list[str]:
        """Every STATUSTEXT text in the inbox (chunks joined), taken out."""
        out, parts = [], {}
        rest = []
        for m in self.inbox:
            if m.get_type() != "STATUSTEXT":
                rest.append(m)
                continue
            if not m.id:
                out.append(m.text)
                continue
            parts.setdefault(m.id, []).append(m.text)
            if len(m.text) < 50:
                out.append("".join(parts.pop(m.id)))
        self.inbox = rest
        return out

    def wait_text(self, needle: str, timeout: float = 2.0) -> str | None:
        """A STATUSTEXT containing ``needle`` within ``timeout``."""
        seen: list[str] = []
        deadline = time.monotonic() + timeout
        while True:
            self.pump()
            seen += self.texts()
            hit = [t for t in seen if needle in t]
            if hit:
                return hit[0]
            if time.monotonic() > deadline:
                return None

    # -- protocol steps ------------------------------------------------------------------
    def hello(self) -> Any:
        """Heartbeat until the vehicle's HEARTBEAT comes back (it answers whoever speaks)."""
        def beat() -> Any:
            self.send(self.mav.heartbeat_encode(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0))
            return self.expect("HEARTBEAT", 0.2)
        return wait_for(beat, 15.0, 0.0)

    def param(self, target: int, name: str, timeout: float = 1.0) -> float | None:
        self.send(self.mav.param_request_read_encode(target, 1, name.encode(), -1))
        m = self.expect("PARAM_VALUE", timeout, lambda m: m.param_id == name)
        return None if m is None else m.param_value

    def set_param(self, target: int, name: str, value: float) -> float | None:
        """PARAM_SET; the value the echo carries (the old one if refused), None if no echo."""
        self.send(self.mav.param_set_encode(target, 1, name.encode(), value,
                                            M.MAV_PARAM_TYPE_REAL32))
        m = self.expect("PARAM_VALUE", 1.0, lambda m: m.param_id == name)
        return None if m is None else m.param_value

    def command(self, target: int, cmd: int, *params: float, timeout: float = 1.0) -> int | None:
        """COMMAND_LONG; the COMMAND_ACK result, None if none came."""
        p = [float(x) for x in params] + [0.0] * (7 - len(params))
        self.send(self.mav.command_long_encode(target, 1, cmd, 0, *p))
        ack = self.expect("COMMAND_ACK", timeout, lambda m: m.command == cmd)
        return None if ack is None else ack.result

    def download(self, target: int) -> list[tuple[float, float, float]] | None:
        """The vehicle's mission as local (x, y, z), None if it does not answer."""
        self.send(self.mav.mission_request_list_encode(target, 1, 0))
        count = self.expect("MISSION_COUNT", 1.0)
        if count is None:
            return None
        out = []
        for seq in range(count.count):
            self.send(self.mav.mission_request_int_encode(target, 1, seq, 0))
            item = self.expect("MISSION_ITEM_INT", 1.0, lambda m, s=seq: m.seq == s)
            if item is None:
                return None
            out.append((item.x / 1e4, item.y / 1e4, item.z))
        self.send(self.mav.mission_ack_encode(target, 1, M.MAV_MISSION_ACCEPTED, 0))
        return out


def item_int(mav: Any, target: int, seq: int, x: float, y: float, z: float,
             frame: int = M.MAV_FRAME_LOCAL_NED, command: int = M.MAV_CMD_NAV_WAYPOINT,
             scale: float = 1e4) -> Any:
    return mav.mission_item_int_encode(target, 1, seq, frame, command, 0, 1, 0, 0, 0, 0,
                                       int(round(x * scale)), int(round(y * scale)), z, 0)


def upload(gcs: RawGcs, target: int, items: list[Any], *, stop_after: int | None = None,
           timeout: float = 2.0) -> Any | None:
    """Drive a mission upload with the given item messages (sent in the order the vehicle
    requests them, whatever their seq field); the MISSION_ACK, or None. ``stop_after``: go
    silent after sending that many items (an abandoned upload)."""
    gcs.send(gcs.mav.mission_count_encode(target, 1, len(items), 0))
    sent = 0
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        gcs.pump()
        for k, m in enumerate(gcs.inbox):
            if m.get_type() == "MISSION_ACK":
                return gcs.inbox.pop(k)
            if m.get_type() in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
                gcs.inbox.pop(k)
                if stop_after is not None and sent >= stop_after:
                    return None
                if m.seq < len(items):
                    gcs.send(items[m.seq])
                    sent += 1
                break
    return None


def socket_addresses(pid: int) -> list[tuple[str, str, int]]:
    """(protocol, local address, local port) of every inet socket process ``pid`` holds."""
    inodes = set()
    fd_dir = Path(f"/proc/{pid}/fd")
    for fd in fd_dir.iterdir():
        try:
            target = os.readlink(fd)
        except OSError:
            continue
        if target.startswith("socket:["):
            inodes.add(target[8:-1])
    out = []
    for proto in ("tcp", "udp", "tcp6", "udp6"):
        table = Path(f"/proc/{pid}/net/{proto}")
        if not table.exists():
            continue
        for line in table.read_text().splitlines()[1:]:
            fields = line.split()
            if len(fields) < 10 or fields[9] not in inodes:
                continue
            if proto in ("tcp", "tcp6") and fields[3] != "0A":  # LISTEN only: bound endpoints
                continue
            host_hex, port_hex = fields[1].split(":")
            out.append((proto, _inet(host_hex), int(port_hex, 16)))
    return out


def _inet(host_hex: str) -> str:
    raw = bytes.fromhex(host_hex)
    if len(raw) == 4:
        return socket.inet_ntop(socket.AF_INET, raw[::-1])
    words = b"".join(raw[k:k + 4][::-1] for k in range(0, 16, 4))
    return socket.inet_ntop(socket.AF_INET6, words)


def mission_log_ports(log_text: str, sysid: int) -> tuple[int, int, int]:
    """(plant, gcs, zenoh) ports of vehicle ``sysid`` from mission.log."""
    for line in log_text.splitlines():
        marker = f"vehicle {sysid} ports: plant "
        if marker in line:
            rest = line.split(marker, 1)[1].replace("gcs ", "").replace("zenoh ", "")
            plant, gcs, zenoh = (int(x) for x in rest.split(", "))
            return plant, gcs, zenoh
    raise AssertionError(f"no ports of vehicle {sysid} in mission.log")


def tlog_messages(path: Path, types: set[str]) -> Iterator[Any]:
    """The messages of these types (names) in a tlog, in file order (a growing one too: a
    truncated last record ends it). gcs_tools.link.tlog.read_tlog decodes only those, some ten
    times faster than mavutil, which matters to the tests that poll a run's tlog."""
    from gcs_tools.link.tlog import read_tlog

    ids = {getattr(mavlink2, f"MAVLINK_MSG_ID_{name}") for name in types}
    for _, msg in read_tlog(path, ids):
        yield msg


def arm_when_ready(link: Any) -> bool:
    """Arm through a gcs_tools.link.client.VehicleLink: True once armed, False while the vehicle
    still refuses with TEMPORARILY_REJECTED (no navigation data yet); any other refusal fails."""
    from gcs_tools.link.client import CommandError

    try:
        link.arm()
        return True
    except CommandError as e:
        assert e.result == mavlink2.MAV_RESULT_TEMPORARILY_REJECTED, e
        return False

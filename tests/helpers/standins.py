"""A fake vehicle and the stand-in processes of the mission runner's tests.

``FakeVehicle`` is the autopilot's side of the GCS protocols (heartbeat, mission, parameters,
commands) on a UDP port, nothing else; the client's tests use it in-process. Run as a script,
this file is the stand-in processes that ``tests/tools/test_mission_runner.py`` launches:
``python tests/helpers/standins.py fake-autopilot FLAGS SYSID GCS_PORT DIE_AFTER REFUSE END``
and ``python tests/helpers/standins.py fake-plant FLAGS IDS EXIT_CODE``. It imports only
installed packages, so it runs from any folder."""

from __future__ import annotations

import json
import math
import os
import signal
import socket
import sys
import threading
import time
from pathlib import Path
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from comms.flight_modes import AUTOPILOT, VEHICLE_TYPE, FlightMode
from gcs_tools.link.transport import GCS_COMPID, GCS_SYSID

STANDINS = Path(__file__).resolve()
"""This file, as the script the stand-in processes run."""
M = mavlink


class FakeVehicle:
    """A pymavlink responder on a free UDP port: heartbeat, mission, parameters, commands.

    Knobs make it misbehave the ways a real vehicle may: legacy MISSION_REQUEST, a refused
    mission, a lost first MISSION_COUNT, parameter ranges, denied commands.
    """

    def __init__(
        self,
        sysid: int,
        port: int = 0,
        *,
        legacy: bool = False,
        mission_result: int = M.MAV_MISSION_ACCEPTED,
        drop_first_count: bool = False,
        param_limits: dict[str, tuple[float, float]] | None = None,
        deny: tuple[int, ...] = (),
    ) -> None:
        self.sysid = sysid
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", port))
        self.sock.settimeout(0.05)
        self.port = self.sock.getsockname()[1]
        self.mav = M.MAVLink(self, srcSystem=sysid, srcComponent=1)
        self.mav.robust_parsing = True
        self.legacy = legacy
        self.mission_result = mission_result
        self.drop_first_count = drop_first_count
        self.param_limits = param_limits or {}
        self.deny = deny
        self.gcs: tuple[str, int] | None = None
        self.received: list[Any] = []
        self.magic: set[int] = set()
        self.mission: list[Any] = []
        self._upload: list[Any] = []
        self.params: dict[str, float] = {}
        self.armed = False
        self.started = False
        self.on_start: Any = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def write(self, buf: bytes) -> None:  # the MAVLink object's file
        if self.gcs is not None:
            self.sock.sendto(bytes(buf), self.gcs)

    def send(self, msg: Any) -> None:
        self.mav.send(msg)

    def serve(self) -> None:
        last_hb = 0.0
        while not self._stop.is_set():
            if self.gcs is not None and time.monotonic() - last_hb > 0.2:
                last_hb = time.monotonic()
                base = M.MAV_MODE_FLAG_SAFETY_ARMED if self.armed else 0
                mode = (FlightMode.MISSION if self.started else FlightMode.MANUAL).custom_mode
                self.send(
                    self.mav.heartbeat_encode(
                        VEHICLE_TYPE, AUTOPILOT, base, mode,
                        M.MAV_STATE_ACTIVE if self.armed else M.MAV_STATE_STANDBY,
                    )
                )  # fmt: skip
            try:
                data, addr = self.sock.recvfrom(65535)
            except (TimeoutError, OSError):
                continue
            self.gcs = addr  # answer whoever sends, as the contract says
            self.magic.add(data[0])
            for msg in self.mav.parse_buffer(data) or ():
                if msg.get_type() != "BAD_DATA":
                    self.received.append(msg)
                    self.handle(msg)

    def start(self) -> FakeVehicle:
        self._thread = threading.Thread(target=self.serve, daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(2.0)
        self.sock.close()

    def _request(self, seq: int) -> None:
        encode = (
            self.mav.mission_request_encode if self.legacy else self.mav.mission_request_int_encode
        )
        self.send(encode(GCS_SYSID, GCS_COMPID, seq))

    def _status(self, text: str) -> None:
        self.send(self.mav.statustext_encode(M.MAV_SEVERITY_WARNING, text.encode()))

    def handle(self, msg: Any) -> None:
        t = msg.get_type()
        if t == "MISSION_COUNT":
            if self.drop_first_count:
                self.drop_first_count = False
                return
            self._upload = [None] * msg.count
            if msg.count == 0:
                self.mission = []
                self.send(
                    self.mav.mission_ack_encode(GCS_SYSID, GCS_COMPID, M.MAV_MISSION_ACCEPTED)
                )
            else:
                self._request(0)
        elif t in ("MISSION_ITEM_INT", "MISSION_ITEM"):
            self._upload[msg.seq] = msg
            if msg.seq + 1 < len(self._upload):
                self._request(msg.seq + 1)
                return
            if self.mission_result != M.MAV_MISSION_ACCEPTED:
                self._status("Mission refused: frame unsupported")
            else:
                self.mission = list(self._upload)
            self.send(self.mav.mission_ack_encode(GCS_SYSID, GCS_COMPID, self.mission_result))
        elif t == "MISSION_REQUEST_LIST":
            self.send(self.mav.mission_count_encode(GCS_SYSID, GCS_COMPID, len(self.mission)))
        elif t == "MISSION_REQUEST_INT":
            item = self.mission[msg.seq]
            x, y = item.x, item.y
            if item.get_type() == "MISSION_ITEM":
                x, y = round(x * 1e4), round(y * 1e4)
            self.send(
                self.mav.mission_item_int_encode(
                    GCS_SYSID, GCS_COMPID, msg.seq, item.frame, item.command, 0, 1,
                    0, 0, 0, 0, x, y, item.z,
                )
            )  # fmt: skip
        elif t == "PARAM_SET":
            lo, hi = self.param_limits.get(msg.param_id, (-math.inf, math.inf))
            if lo <= msg.param_value <= hi:
                self.params[msg.param_id] = msg.param_value
            else:
                self._status(f"{msg.param_id}: {msg.param_value:g} outside [{lo:g}, {hi:g}]")
            self._param_value(msg.param_id)
        elif t == "PARAM_REQUEST_READ":
            self._param_value(msg.param_id)
        elif t == "COMMAND_LONG":
            self._command(msg)

    def _param_value(self, name: str) -> None:
        self.send(
            self.mav.param_value_encode(
                name.encode(), self.params.get(name, 0.0), M.MAV_PARAM_TYPE_REAL32, 0, 0
            )
        )

    def _command(self, msg: Any) -> None:
        if msg.command in self.deny:
            self._status("Arming denied: no mission")
            result = M.MAV_RESULT_DENIED
        elif msg.command == M.MAV_CMD_COMPONENT_ARM_DISARM:
            self.armed = msg.param1 == 1.0
            result = M.MAV_RESULT_ACCEPTED
        elif msg.command == M.MAV_CMD_MISSION_START:
            self.started = True
            result = M.MAV_RESULT_ACCEPTED
            if self.on_start is not None:
                self.on_start(self)
        else:
            result = M.MAV_RESULT_UNSUPPORTED
        self.send(self.mav.command_ack_encode(msg.command, result, 0, 0, GCS_SYSID, GCS_COMPID))


def _fake_autopilot(flags: Path, sysid: int, port: int, die_after: float, refuse: str,
                    end: float) -> int:
    v = FakeVehicle(
        sysid, port,
        mission_result=M.MAV_MISSION_UNSUPPORTED_FRAME if refuse == "mission"
        else M.MAV_MISSION_ACCEPTED,
        param_limits={"FORM_UD": (0.0, 1.0)} if refuse == "param" else None,
    )  # fmt: skip
    stop = threading.Event()

    def on_start(vehicle: FakeVehicle) -> None:
        state = {
            "mission": [[m.x / 1e4, m.y / 1e4, m.z] for m in vehicle.mission],
            "params": vehicle.params,
            "armed": vehicle.armed,
            "cpus": sorted(os.sched_getaffinity(0)),
        }
        (flags / f"state-{sysid}.json").write_text(json.dumps(state))
        if die_after < 0:
            (flags / f"started-{sysid}").touch()

    def telemetry() -> None:
        t0 = None
        while not stop.wait(0.02):
            if v.started:
                t0 = t0 or time.monotonic()
                # Simulated time runs 10x the wall: the vehicle closes in on its line
                # (D_y = +-10 m) from 5 m off at u_d = 2 m/s.
                ms = int((time.monotonic() - t0) * 1e4)
                if ms > end * 1e3:  # the "plant" has stopped: no more sensor data
                    continue
                d_y = float(v.params.get("FORM_DY", 0.0))
                e_y = 5.0 * math.exp(-ms * 1e-3 / 2.0)
                x = 2.0 * ms * 1e-3
                v.send(v.mav.attitude_encode(ms, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0))
                v.send(v.mav.local_position_ned_encode(ms, x, d_y + e_y, 50.0, 2.0, 0.0, 0.0))
                for name, value in (("e_y", e_y), ("e_z", 0.0), ("xi", x), ("u_c", 2.0)):
                    v.send(v.mav.named_value_float_encode(ms, name.encode(), value))
                if die_after >= 0 and time.monotonic() - t0 > die_after:
                    print(f"fake autopilot {sysid} crashing", flush=True)
                    os._exit(3)

    v.on_start = on_start
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    threading.Thread(target=telemetry, daemon=True).start()
    v.start()
    try:
        while not stop.wait(0.1):
            pass
    except KeyboardInterrupt:
        pass
    stop.set()
    v.stop()
    return 0


def _fake_plant(flags: Path, ids: list[int], code: int) -> int:
    deadline = time.monotonic() + 30
    while not all((flags / f"started-{j}").exists() for j in ids):
        if time.monotonic() > deadline:
            print("fake plant: vehicles never started", flush=True)
            return 5
        time.sleep(0.05)
    time.sleep(0.3)  # "simulate" a little
    return code


if __name__ == "__main__":
    role, flag_dir, *rest = sys.argv[1:]
    if role == "fake-autopilot":
        sys.exit(_fake_autopilot(Path(flag_dir), int(rest[0]), int(rest[1]), float(rest[2]),
                                 rest[3], float(rest[4])))
    sys.exit(_fake_plant(Path(flag_dir), [int(j) for j in rest[0].split(",")], int(rest[1])))

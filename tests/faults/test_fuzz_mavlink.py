"""MAVLink fuzz at the GCS port and the plant port, against the real processes.

1. During a real lockstep run (the plant, an autopilot, a GCS that set it up and records the
   tlog), 100,000 datagrams (tests/helpers/mavfuzz.py: garbage, truncated frames, bad CRCs, unknown
   ids, MAVLink 1, absurd values, other systems, spoofed actuator commands, floods) go to
   vehicle 1's GCS port and plant port, half each, while a second ground station keeps reading
   parameters and the telemetry. Nothing may crash, act, stall the lockstep or stop the
   answers; checked in the tlog, the logs and the exit statuses. (The test stops the run after
   the fuzz: no race between a fixed duration and the machine's speed.)
2. A fake autopilot answers the real plant with valid but absurd actuator commands.
3. A fake plant feeds the real autopilot absurd sensor samples.
"""

from __future__ import annotations

import math
import socket
import threading
import time

import numpy as np
import pytest

from comms.flight_modes import FlightMode
from comms.mavudp import new_mavlink, parse_datagram
from gcs_tools.link.client import VehicleLink
from gcs_tools.link.tlog import TlogWriter
from gcs_tools.results.analysis import load_tracks
from scenario.loader import load_scenario
from tests.helpers import first_heartbeat
from tests.helpers.faults import (
    M,
    Procs,
    RawGcs,
    arm_when_ready,
    autopilot_argv,
    free_port,
    item_int,
    plant_argv,
    tlog_messages,
    upload,
    wait_for,
    write_yaml,
)
from tests.helpers.mavfuzz import blast, gcs_corpus, plant_corpus

FUZZ_PACKETS = 100_000
ARMED_AUTO = M.MAV_MODE_FLAG_SAFETY_ARMED | M.MAV_MODE_FLAG_AUTO_ENABLED
PATH = [[0.0, 0.0, 40.0], [0.0, 3000.0, 40.0]]
SCENARIO = {  # long enough for any machine: the test stops the plant after the fuzz
    "name": "fuzz", "duration": 3000.0, "path": PATH, "speed": 2.0,
    "vehicles": [{"id": 1, "start": {"u": 2.0}}],
}
READ_RETRIES = 5  # attempts of one parameter read (1 s each), as QGroundControl and MAVProxy do
EXPECTED = {"FORM_UD": 2.0, "CTL_KU": 10.0, "LOS_DELTA": 20.0, "FORM_DY": 0.0, "VEH_UMAX": 3.0}


@pytest.mark.e2e
def test_fuzz_at_the_gcs_and_plant_ports_during_a_run(tmp_path):
    scenario = write_yaml(tmp_path / "fuzz.yaml", SCENARIO)
    plant_port, gcs_port = free_port(), free_port()
    tlog_path = tmp_path / "telemetry.tlog"
    with Procs(tmp_path) as procs:
        plant = procs.start("plant", plant_argv(scenario, {1: plant_port}))
        procs.start("autopilot", autopilot_argv(1, plant_port, gcs_port, "--no-zenoh"))
        with TlogWriter(tlog_path) as tlog, VehicleLink(1, "127.0.0.1", gcs_port, tlog) as link:
            first_heartbeat(link, 15.0)
            link.upload_mission(PATH)
            assert wait_for(lambda: arm_when_ready(link), 10.0, 0.1), procs.log("autopilot")
            link.start_mission()
            targets = [(gcs_corpus(11), ("127.0.0.1", gcs_port)),
                       (plant_corpus(12), ("127.0.0.1", plant_port))]
            result: dict[str, dict[str, int]] = {}
            fuzzer = threading.Thread(
                target=lambda: result.update(sent=blast(targets, FUZZ_PACKETS, rate=20000.0)))
            with RawGcs(gcs_port, compid=191) as gcs:
                assert gcs.hello() is not None
                t0 = time.monotonic()
                fuzzer.start()
                reads, times = [], []
                while fuzzer.is_alive() or not reads:
                    gcs.inbox.clear()
                    gcs.send(gcs.mav.heartbeat_encode(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID,
                                                      0, 0, 0))
                    name = list(EXPECTED)[len(reads) % len(EXPECTED)]
                    for _attempt in range(READ_RETRIES):  # UDP under a flood: retry, as a GCS
                        value = gcs.param(1, name)
                        if value is not None:
                            break
                    reads.append((name, value))
                    att = gcs.expect("ATTITUDE", 1.0)
                    times.append(att.time_boot_ms if att is not None else None)
                fuzzer.join()
                fuzz_wall = time.monotonic() - t0
                # The track check below wants 20 s of simulated time past the start, however
                # far the run got during the fuzz (the machine's speed).
                deadline = time.monotonic() + 120.0
                while time.monotonic() < deadline:
                    gcs.send(gcs.mav.heartbeat_encode(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID,
                                                      0, 0, 0))
                    if gcs.expect("ATTITUDE", 1.0, where=lambda m: m.time_boot_ms > 21_000):
                        break
                    gcs.inbox.clear()
                time.sleep(0.5)
            # The second GCS got an answer to most reads (retrying as a GCS does), each the
            # right value, and telemetry whose simulated clock kept moving (a datagram may be
            # lost under the flood: what must hold is that the vehicle keeps serving).
            answered = [(name, value) for name, value in reads if value is not None]
            assert all(value == EXPECTED[name] for name, value in answered), reads
            assert len(answered) >= len(reads) / 2, reads  # most, retried, got through
            seen = [t for t in times if t is not None]
            assert len(seen) >= len(times) / 2 and seen == sorted(seen), times
            assert seen[-1] > seen[0], times  # it ran on (how fast is the machine's business)
            assert [link.get_param(name) for name in EXPECTED] == list(EXPECTED.values())
        assert procs.stop("plant") == 0
        assert procs.stop("autopilot") == 0
        assert plant.returncode == 0
    assert sum(result["sent"].values()) == FUZZ_PACKETS
    # The vehicle never left AUTO, no parameter ever changed, it kept its line.
    started = False
    for msg in tlog_messages(tlog_path, {"HEARTBEAT", "PARAM_VALUE"}):
        if msg.get_srcSystem() != 1:
            continue
        if msg.get_type() == "HEARTBEAT":
            started |= (msg.base_mode & ARMED_AUTO) == ARMED_AUTO
            if started:
                assert (msg.base_mode & ARMED_AUTO) == ARMED_AUTO
                assert msg.custom_mode == FlightMode.MISSION.custom_mode
        elif msg.param_id in EXPECTED:
            assert msg.param_value == EXPECTED[msg.param_id], msg
    assert started
    tr = load_tracks(str(tlog_path), load_scenario(scenario))[1]
    assert tr.t[-1] > 20.0 and np.max(tr.e_norm[tr.t >= 5.0]) < 0.2
    ap_log, plant_log = procs.log("autopilot"), procs.log("plant")
    for text in (ap_log, plant_log):
        assert "Traceback" not in text
    assert "silent" not in plant_log  # the vehicle never left the lockstep
    bad = [line for line in ap_log.splitlines() if "GCS link:" in line][-1]
    assert int(bad.split("GCS link: ")[1].split()[0]) > 10_000, bad
    stats = [line for line in plant_log.splitlines() if " stats {" in line][-1]
    assert '"foreign": 0' not in stats and '"bad_packets": 0' not in stats, stats
    print(f"fuzz: {FUZZ_PACKETS} datagrams in {fuzz_wall:.1f} s wall, "
          f"{(seen[-1] - seen[0]) / 1000:.0f} s simulated meanwhile, {len(reads)} parameter "
          f"reads answered; GCS link: {bad.split(': ', 1)[1]}; plant {stats.split('stats ', 1)[1]}")




def _odometry(mav, t_us: int, pos, quat, vel, rates, force) -> bytes:
    odo = mav.odometry_encode(t_us, M.MAV_FRAME_LOCAL_NED, M.MAV_FRAME_BODY_FRD, *pos, list(quat),
                              *vel, *rates, [math.nan] + [0.0] * 20, [math.nan] + [0.0] * 20)
    imu = mav.highres_imu_encode(t_us, *force, *rates, 0, 0, 0, 0, 0, 0, 0, 0b111111)
    return odo.pack(mav) + imu.pack(mav)


def test_absurd_sensor_samples_are_not_steered_on(tmp_path):
    """A fake plant sends the real autopilot NaN, inf, huge, zero-quaternion and time-warped
    samples between good ones: each absurd one is answered with zero commands, every answer is
    finite and in [-1, 1], the vehicle stays armed and keeps answering its GCS."""
    plant = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    plant.bind(("127.0.0.1", 0))
    plant.settimeout(2.0)
    gcs_port = free_port()
    mav = new_mavlink(200, 1)
    rx = new_mavlink(200, 1)
    q_east = (math.cos(math.pi / 4), 0.0, 0.0, math.sin(math.pi / 4))
    good = dict(pos=(0.0, 0.0, 40.0), quat=q_east, vel=(1.5, 0.0, 0.0), rates=(0.0, 0.0, 0.0),
                force=(0.0, 0.0, -9.81))

    def answer(t_us: int, **state) -> tuple[float, float, float, int]:
        plant.sendto(_odometry(mav, t_us, **{**good, **state}), ap_addr)
        while True:
            data, _ = plant.recvfrom(65535)
            for m in parse_datagram(rx, data):
                if m.get_type() == "HIL_ACTUATOR_CONTROLS" and m.time_usec == t_us:
                    return m.controls[1], m.controls[2], m.controls[3], m.mode

    with Procs(tmp_path) as procs:
        procs.start("autopilot", autopilot_argv(1, plant.getsockname()[1], gcs_port,
                                                "--no-zenoh"))
        _, ap_addr = plant.recvfrom(65535)  # its hello HEARTBEAT
        plant.sendto(mav.gps_global_origin_encode(634400000, 104000000, 0).pack(mav), ap_addr)
        with RawGcs(gcs_port) as gcs:
            assert gcs.hello() is not None
            answer(0)
            ack = upload(gcs, 1, [item_int(gcs.mav, 1, k, *p) for k, p in enumerate(PATH)])
            assert ack is not None and ack.type == M.MAV_MISSION_ACCEPTED
            assert gcs.command(1, M.MAV_CMD_COMPONENT_ARM_DISARM, 1.0) == M.MAV_RESULT_ACCEPTED
            assert gcs.command(1, M.MAV_CMD_MISSION_START) == M.MAV_RESULT_ACCEPTED
            t_us = 0
            *_cmd, mode = answer(t_us)
            assert (mode & ARMED_AUTO) == ARMED_AUTO
            absurd = [
                dict(pos=(math.nan, 0.0, 40.0)), dict(vel=(math.inf, 0.0, 0.0)),
                dict(pos=(1e30, 0.0, 40.0)), dict(quat=(0.0, 0.0, 0.0, 0.0)),
                dict(rates=(0.0, 0.0, 1e6)), dict(force=(-math.inf, 0.0, 0.0)),
                dict(vel=(3e38, -3e38, 0.0)), dict(quat=(math.nan, 0.0, 0.0, 1.0)),
            ]
            for k in range(300):
                t_us += 10_000
                pitch, yaw, thrust, mode = answer(t_us)
                assert all(math.isfinite(c) and abs(c) <= 1.0 for c in (pitch, yaw, thrust))
                assert thrust > 0.0 and (mode & ARMED_AUTO) == ARMED_AUTO
                if k % 30 == 29:  # an absurd sample: zero commands, and no time step taken
                    assert answer(t_us + 10_000, **absurd[(k // 30) % len(absurd)])[:3] == \
                        (0.0, 0.0, 0.0)
                    assert answer(t_us + 10**12)[:3] == (0.0, 0.0, 0.0)  # a time jump
                    assert answer(t_us - 20_000)[:3] == (0.0, 0.0, 0.0)  # time going back
                    assert answer(2**63)[:3] == (0.0, 0.0, 0.0)
            assert gcs.wait_text("Sensor sample rejected") is not None
            assert gcs.param(1, "FORM_UD") == 2.0
            hb = gcs.expect("HEARTBEAT", 2.0)
            assert hb is not None and (hb.base_mode & ARMED_AUTO) == ARMED_AUTO
        assert procs.stop("autopilot") == 0
    plant.close()
    assert "Traceback" not in procs.log("autopilot")


def test_absurd_actuator_commands_are_clipped_by_the_plant(tmp_path):
    """A fake autopilot answers the real plant's states with NaN, inf and +-1e38 commands: the
    lockstep goes on, every state stays finite and physical (propeller and fins saturate)."""
    scenario = write_yaml(tmp_path / "one.yaml", {
        "name": "clip", "duration": 30.0, "path": PATH, "speed": 2.0,
        "vehicles": [{"id": 1, "start": {"u": 1.5}}]})
    port = free_port()
    ap = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    ap.bind(("127.0.0.1", 0))
    ap.settimeout(3.0)
    mav, rx = new_mavlink(1, 1), new_mavlink(1, 1)
    values = (math.nan, math.inf, -math.inf, 1e38, -1e38, 5.0)
    with Procs(tmp_path) as procs:
        procs.start("plant", plant_argv(scenario, {1: port}))
        states = []
        k = 0

        def recv_state() -> object | None:
            data, _ = ap.recvfrom(65535)
            odo = [m for m in parse_datagram(rx, data) if m.get_type() == "ODOMETRY"]
            return odo[0] if odo else None

        ap.settimeout(0.1)
        for _ in range(100):  # hello until the plant (starting) sends the first state
            ap.sendto(mav.heartbeat_encode(12, 0, 0, 0, 0).pack(mav), ("127.0.0.1", port))
            try:
                ap.recvfrom(65535)
                break
            except (TimeoutError, ConnectionRefusedError):
                continue
        ap.settimeout(3.0)
        while len(states) < 2000:
            try:
                odo = recv_state()
            except TimeoutError:
                break
            if odo is None:
                continue
            states.append(odo)
            controls = [0.0] * 16
            controls[1:4] = (values[k % 6], values[(k + 2) % 6], values[(k + 4) % 6])
            k += 1
            ap.sendto(mav.hil_actuator_controls_encode(odo.time_usec, controls, ARMED_AUTO,
                                                        1).pack(mav), ("127.0.0.1", port))
        assert procs.stop("plant") == 0
    ap.close()
    t = [s.time_usec for s in states]
    assert len(states) == 2000 and t[-1] >= 1_900 * 10_000  # the clock ran: ~20 s simulated
    for s in states:
        fields = (s.x, s.y, s.z, s.vx, s.vy, s.vz, s.rollspeed, s.pitchspeed, s.yawspeed, *s.q)
        assert all(math.isfinite(v) for v in fields)
        assert math.hypot(s.vx, s.vy, s.vz) < 5.0 and abs(s.yawspeed) < 2.0
    assert "Traceback" not in procs.log("plant")

"""Link faults with the real plant and two real autopilots in lockstep:

- GCS link lost: every ground station goes silent mid-mission. Failsafe (autopilot.failsafe):
  after GCS_TIMEOUT simulated s, and at least GCS_MIN_WALL wall s, each vehicle reports it and
  continues its mission; a GCS that comes back hears how long the outage was and finds the
  vehicle armed, in AUTO, further along its line.
- The plant dies (SIGKILL): each autopilot notices the missing sensor data within PLANT_TIMEOUT
  wall s (the simulated clock stopped with the plant), reports it, disarms, keeps answering its
  GCS, refuses to arm without navigation data, and exits promptly when asked.
"""

from __future__ import annotations

import signal
import time

from autopilot.failsafe import GCS_MIN_WALL, GCS_TIMEOUT, PLANT_TIMEOUT
from comms.flight_modes import FlightMode
from gcs_tools.link.client import CommandError, VehicleLink
from tests.helpers import first_heartbeat
from tests.helpers.faults import (
    M,
    Procs,
    arm_when_ready,
    autopilot_argv,
    free_port,
    plant_argv,
    wait_for,
    write_yaml,
)

PATH = [[0.0, 0.0, 40.0], [0.0, 5000.0, 40.0]]
IDS = (1, 2)


def _links(ports: dict[int, int]) -> dict[int, VehicleLink]:
    links = {j: VehicleLink(j, "127.0.0.1", port).start() for j, port in ports.items()}
    for link in links.values():
        first_heartbeat(link, 15.0)
    return links


def _text(link: VehicleLink, needle: str, since: float, timeout: float) -> tuple[float, str]:
    """(wall time, text) of the first STATUSTEXT with ``needle`` received after ``since``."""
    def find():
        hits = [(t, s) for t, _sev, s in list(link.statustexts) if t >= since and needle in s]
        return hits[0] if hits else None
    hit = wait_for(find, timeout, 0.05)
    assert hit, f"vehicle {link.sysid}: no '{needle}' in {[s for *_, s in link.statustexts]}"
    return hit


def _position(link: VehicleLink) -> tuple[float, float]:
    """(simulated s, east m) of the next LOCAL_POSITION_NED."""
    with link.subscribe(("LOCAL_POSITION_NED",)) as sub:
        msg = sub.get(5.0)
    assert msg is not None, f"vehicle {link.sysid}: no position"
    return msg.time_boot_ms / 1000.0, msg.y


def test_gcs_loss_continues_the_mission_and_plant_loss_disarms(tmp_path):
    scenario = write_yaml(tmp_path / "two.yaml", {
        "name": "links", "duration": 5000.0, "path": PATH, "speed": 2.0,
        "vehicles": [{"id": 1, "offset": [0, -10, 0]}, {"id": 2, "offset": [0, 10, 0]}]})
    plant_ports = {j: free_port() for j in IDS}
    gcs_ports = {j: free_port() for j in IDS}
    with Procs(tmp_path) as procs:
        plant = procs.start("plant", plant_argv(scenario, plant_ports))
        for j in IDS:
            procs.start(f"autopilot-{j}", autopilot_argv(j, plant_ports[j], gcs_ports[j],
                                                         "--no-zenoh"))
        links = _links(gcs_ports)
        try:
            for j, link in links.items():
                link.upload_mission(PATH)
                link.set_param("FORM_DY", -10.0 if j == 1 else 10.0)
                assert wait_for(lambda link=link: arm_when_ready(link), 10.0, 0.1)
            for link in links.values():
                link.start_mission()
            before = {j: _position(link) for j, link in links.items()}
        finally:
            for link in links.values():
                link.close()
        lost_at = time.monotonic()

        # Every GCS silent: each vehicle reports the loss and goes on.
        for j in IDS:
            assert procs.wait_log(f"autopilot-{j}", "GCS link lost", 15.0), \
                procs.log(f"autopilot-{j}")
        assert time.monotonic() - lost_at >= GCS_MIN_WALL - 1.0  # the last heartbeat: 1 Hz
        links = _links(gcs_ports)
        try:
            for j, link in links.items():
                _, text = _text(link, "GCS link regained after", 0.0, 5.0)
                outage_sim = float(text.split("after ")[1].split(" s sim")[0])
                outage_wall = float(text.split("sim, ")[1].split(" s wall")[0])
                assert outage_sim >= GCS_TIMEOUT and outage_wall >= GCS_MIN_WALL, text
                hb = link.last_heartbeat
                assert hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
                assert hb.custom_mode == FlightMode.MISSION.custom_mode
                t, east = _position(link)
                assert t > before[j][0] + GCS_TIMEOUT and east > before[j][1] + 2.0 * 10.0
            for j in IDS:
                assert "continuing mission" in procs.log(f"autopilot-{j}")

            # The plant dies: every autopilot notices within PLANT_TIMEOUT wall s and disarms.
            killed = time.time()
            plant.send_signal(signal.SIGKILL)
            for link in links.values():
                t, text = _text(link, "Plant lost", killed, PLANT_TIMEOUT + 3.0)
                assert PLANT_TIMEOUT - 0.5 <= t - killed <= PLANT_TIMEOUT + 1.5, (t - killed)
                assert text.endswith(": disarmed"), text
            for link in links.values():
                hb_seen = wait_for(lambda link=link: not (link.last_heartbeat.base_mode
                                                          & M.MAV_MODE_FLAG_SAFETY_ARMED), 3.0)
                assert hb_seen, f"vehicle {link.sysid} still reports armed"
                assert link.get_param("FORM_UD") == 2.0  # still answering its GCS
                try:
                    link.arm()
                    raise AssertionError("armed without a plant")
                except CommandError as e:
                    assert e.result == M.MAV_RESULT_TEMPORARILY_REJECTED
                    assert "no navigation data" in str(e)
        finally:
            for link in links.values():
                link.close()
        for j in IDS:
            t0 = time.monotonic()
            assert procs.stop(f"autopilot-{j}") == 0  # nothing hangs
            assert time.monotonic() - t0 < 3.0
            assert "Traceback" not in procs.log(f"autopilot-{j}")

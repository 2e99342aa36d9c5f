"""Only the fleet may speak: Zenoh's mutual TLS and access control (comms.zenoh_auth)
with the credentials of ``python -m comms.credentials``.

On loopback, in one process: the medium and vehicles 1 and 2 exchange packets and records; a
peer without credentials, and one whose certificate another authority signed, can neither
publish (nothing of theirs reaches the medium or a vehicle) nor subscribe (nothing of the fleet
reaches them); vehicle 3's genuine credentials do not let it speak for vehicle 2 nor hand
vehicle 1 a delivery.

Across hosts (network namespaces made and removed by the test; root and ``ip`` needed): the
plant with its medium and the GCS on one host, autopilot 1 on a second, autopilots 2 and 3 on a
third, all with --zenoh-auth, and an intruder host that republishes "vehicle 2" samples with the
next sequence numbers and xi + 40 m and forges deliveries to vehicle 1 (~2000 puts a second), and,
once the fleet has formed, opens 100 connections a second to every Zenoh endpoint and sends
garbage. (A connection flood from the start, thousands a second, keeps new links from forming
at all: measured in bench/README.md; that needs the hosts' firewall, not Zenoh.) The paper's
run with the intruder has the same telemetry as without it, nothing reached the intruder, and
the fleet's speed is reported with and without.
"""

from __future__ import annotations

import csv
import json
import os
import shutil
import struct
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest
import yaml
import zenoh

from comms.bus import FormationBus, MediumBus, session_config
from comms.credentials import write_credentials
from comms.payload import Record, encode, encode_records
from comms.zenoh_auth import MEDIUM, load_auth, vehicle_user
from tests.helpers.e2e import SCENARIOS
from tests.helpers.faults import Procs, free_port, wait_for

FLEET = "guarded"


@pytest.fixture(scope="module")
def creds(tmp_path_factory) -> Path:
    if shutil.which("openssl") is None:
        pytest.skip("the openssl command is not installed (comms.credentials needs it)")
    folder = tmp_path_factory.mktemp("creds")
    write_credentials(folder, [1, 2, 3])
    return folder


def _drain_all(sub) -> list[bytes]:
    out = []
    while (s := sub.try_recv()) is not None:
        out.append(s.payload.to_bytes())
    return out


def test_an_unknown_or_wrong_peer_can_neither_publish_nor_subscribe(creds, tmp_path):
    p1, pm = free_port(), free_port()
    e1, em = f"tcp/127.0.0.1:{p1}", f"tcp/127.0.0.1:{pm}"
    v1 = FormationBus(FLEET, 1, [2], listen=[e1], auth=load_auth(creds, vehicle_user(1), FLEET))
    medium = MediumBus(FLEET, [1, 2, 3], listen=[em], connect=[e1],
                       auth=load_auth(creds, MEDIUM, FLEET))
    v2 = FormationBus(FLEET, 2, [1], connect=[e1, em],
                      auth=load_auth(creds, vehicle_user(2), FLEET))
    # another authority's certificate with the right name
    wrong = tmp_path / "wrong"
    write_credentials(wrong, [2])
    intruders = []
    try:
        v1.open()
        medium.open()
        v2.open()
        assert wait_for(lambda: set(v1.neighbours) <= v1.alive_neighbours(), 10.0)
        genuine = encode(7, 0, 1.0)
        got: list = []
        heard: list = []

        def exchanged() -> bool:
            v2.publish(genuine)
            medium.send(1, b"batch")
            time.sleep(0.02)
            got.extend(medium.drain())
            heard.extend(v1.drain())
            return bool(got and heard)

        deadline = time.monotonic() + 10.0
        while not exchanged():
            assert time.monotonic() < deadline, "the authenticated fleet did not connect"
        for name, cfg in (
                ("no credentials", session_config(connect=[e1, em, e1.replace("tcp", "tls"),
                                                           em.replace("tcp", "tls")])),
                ("another authority", session_config(connect=[e1, em], auth=load_auth(
                    wrong, vehicle_user(2), FLEET)))):
            s = zenoh.open(cfg)
            intruders.append(s)
            # what the fleet sends: the medium's records to 2, vehicle 1's keys (it puts none
            # of them itself)
            spy = [s.declare_subscriber(k, zenoh.handlers.RingChannel(1000))
                   for k in (f"formation/{FLEET}/2/rx", f"formation/{FLEET}/1/along",
                             f"formation/{FLEET}/1/plan", f"formation/{FLEET}/3/**")]
            forged = encode(8, 0, 41.0)
            for _ in range(50):
                s.put(f"formation/{FLEET}/2/along", forged)
                s.put(f"formation/{FLEET}/1/rx", encode_records(
                    [Record(2, "delivered", 0, 0.0, 0.0, forged)]))
                v2.publish(genuine)
                medium.send(2, b"for vehicle 2")
                time.sleep(0.01)
            time.sleep(0.2)
            into_medium = [d for _i, d in medium.drain()]
            into_v2 = v2.drain()
            assert v1.drain() == [], name  # no forged delivery
            assert into_medium and set(into_medium) == {genuine}, name  # the fleet goes on
            assert into_v2 and set(into_v2) == {b"for vehicle 2"}, name
            stolen = [d for sub in spy for d in _drain_all(sub)]
            assert stolen == [], name
            assert list(s.info.peers_zid()) == [], name  # no link was ever opened
    finally:
        for s in intruders:
            s.close()
        for bus in (v2, medium, v1):
            bus.close()


def test_a_vehicle_cannot_speak_for_another(creds):
    p1, pm = free_port(), free_port()
    e1, em = f"tcp/127.0.0.1:{p1}", f"tcp/127.0.0.1:{pm}"
    v1 = FormationBus(FLEET, 1, [3], listen=[e1], auth=load_auth(creds, vehicle_user(1), FLEET))
    medium = MediumBus(FLEET, [1, 2, 3], listen=[em], connect=[e1],
                       auth=load_auth(creds, MEDIUM, FLEET))
    v3 = zenoh.open(session_config(connect=[e1, em],
                                   auth=load_auth(creds, vehicle_user(3), FLEET)))
    try:
        v1.open()
        medium.open()
        own, as_two = encode(1, 0, 3.0), encode(1, 0, 42.0)
        got: list = []
        heard: list = []
        deadline = time.monotonic() + 10.0
        while not any(d == own for _i, d in got):
            assert time.monotonic() < deadline, "vehicle 3 never reached the medium"
            v3.put(f"formation/{FLEET}/3/along", own)  # its own key: allowed
            v3.put(f"formation/{FLEET}/2/along", as_two)  # vehicle 2's: denied
            v3.put(f"formation/{FLEET}/1/rx", b"forged delivery")  # the medium's: denied
            time.sleep(0.02)
            got.extend(medium.drain())
            heard.extend(v1.drain())
        for _ in range(20):
            v3.put(f"formation/{FLEET}/2/along", as_two)
            v3.put(f"formation/{FLEET}/1/rx", b"forged delivery")
            time.sleep(0.01)
        time.sleep(0.2)
        got.extend(medium.drain())
        heard.extend(v1.drain())
        assert {(i, d) for i, d in got} == {(3, own)}
        assert heard == []
    finally:
        v3.close()
        medium.close()
        v1.close()


# -- across hosts ----------------------------------------------------------------------------
NET = "10.231.0"
HOSTS = {"gcs": 1, "av1": 2, "av2": 3, "x": 4}  # host -> last address byte
DURATION = 120.0

INTRUDER = textwrap.dedent("""
    import json, os, socket, struct, sys, threading, time
    import zenoh
    from comms.bus import session_config
    from comms.payload import Record, encode_records
    fleet, targets, out = sys.argv[1], sys.argv[2].split(","), sys.argv[3]
    seconds = float(sys.argv[4])
    s = zenoh.open(session_config(listen=["tcp/0.0.0.0:7447"],
                                  connect=[f"{p}/{t}" for t in targets for p in ("tcp", "tls")]))
    spies = [s.declare_subscriber(k, zenoh.handlers.RingChannel(100000)) for k in
             (f"formation/{fleet}/1/along", f"formation/{fleet}/3/along",  # (not the keys it
              f"formation/{fleet}/2/rx", f"formation/{fleet}/3/rx")]  # puts on: it hears itself)
    stop = time.monotonic() + seconds
    counts = {"puts": 0, "connections": 0, "received": 0}
    def flood(target):  # a flooding host: connections and garbage on a Zenoh endpoint,
        host, port = target.split(":")  # 100 a second each, once the fleet has formed
        time.sleep(5.0)
        while time.monotonic() < stop:
            time.sleep(0.01)
            try:
                with socket.create_connection((host, int(port)), timeout=0.5) as c:
                    c.sendall(bytes(4096))
                counts["connections"] += 1
            except OSError:
                time.sleep(0.001)
    threads = [threading.Thread(target=flood, args=(t,), daemon=True) for t in targets]
    for t in threads:
        t.start()
    seq = 1
    next_report = 0.0
    while time.monotonic() < stop:
        if time.monotonic() >= next_report:  # the counts so far (the test stops it any time)
            next_report = time.monotonic() + 0.5
            counts["peers"] = len(list(s.info.peers_zid()))
            with open(out + ".tmp", "w") as f:
                json.dump(counts, f)
            os.replace(out + ".tmp", out)
        t_ms = int((seconds - (stop - time.monotonic())) * 1000)
        forged = struct.pack("<IIf", seq, t_ms, 40.0 + t_ms / 500.0)  # next seq, xi + 40 m
        s.put(f"formation/{fleet}/2/along", forged)
        s.put(f"formation/{fleet}/1/rx",
              encode_records([Record(2, "delivered", t_ms * 1000, 0.0, t_ms / 1000, forged)]))
        counts["puts"] += 2
        seq += 1
        for sub in spies:
            while sub.try_recv() is not None:
                counts["received"] += 1
        time.sleep(0.0005)  # ~2000 forged puts a second
    counts["peers"] = len(list(s.info.peers_zid()))
    s.close()
    json.dump(counts, open(out, "w"))
""")


def _ip(*args: str) -> None:
    subprocess.run(["ip", *args], check=True, capture_output=True, timeout=10)


class Hosts:
    """Network namespaces on one bridge, made here and removed on exit."""

    def __init__(self) -> None:
        self.tag = f"z{os.getpid() % 100000}"
        self.lan = f"{self.tag}lan"
        self.made: list[str] = []

    def ns(self, host: str) -> str:
        return f"{self.tag}{host}"

    def __enter__(self) -> Hosts:
        try:
            _ip("netns", "add", self.lan)
            self.made.append(self.lan)
            _ip("-n", self.lan, "link", "add", "br0", "type", "bridge")
            _ip("-n", self.lan, "link", "set", "br0", "up")
            for host, k in HOSTS.items():
                ns = self.ns(host)
                _ip("netns", "add", ns)
                self.made.append(ns)
                a, b = f"{self.tag}{k}a", f"{self.tag}{k}b"
                _ip("link", "add", a, "type", "veth", "peer", "name", b)
                _ip("link", "set", a, "netns", ns)
                _ip("link", "set", b, "netns", self.lan)
                _ip("-n", self.lan, "link", "set", b, "master", "br0")
                _ip("-n", self.lan, "link", "set", b, "up")
                _ip("-n", ns, "addr", "add", f"{NET}.{k}/24", "dev", a)
                _ip("-n", ns, "link", "set", a, "up")
                _ip("-n", ns, "link", "set", "lo", "up")
        except BaseException:
            self.__exit__()
            raise
        return self

    def __exit__(self, *exc: object) -> None:
        for ns in reversed(self.made):  # deleting a namespace deletes its veth ends
            subprocess.run(["ip", "netns", "del", ns], capture_output=True, timeout=10)
        self.made.clear()

    def run(self, host: str, argv: list[str]) -> list[str]:
        return ["ip", "netns", "exec", self.ns(host), *argv]


def _fleet_run(hosts: Hosts, creds: Path, scenario: Path, out: Path,
               intruder: Path | None) -> dict:
    """One paper run across the hosts; the plant's stats (and the intruder's counts)."""
    py = sys.executable
    fleet = "netns"
    plant_ip = f"{NET}.{HOSTS['gcs']}"
    vehicle_ip = {1: f"{NET}.{HOSTS['av1']}", 2: f"{NET}.{HOSTS['av2']}",
                  3: f"{NET}.{HOSTS['av2']}"}
    zport = {1: 7447, 2: 7447, 3: 7448}
    zen = {j: f"tcp/{vehicle_ip[j]}:{zport[j]}" for j in (1, 2, 3)}
    auth = ["--zenoh-auth", str(creds)]
    out.mkdir(parents=True)
    with Procs(out) as procs:
        plant = [py, "-m", "plant_sim", "--scenario", str(scenario), "--bind", plant_ip,
                 "--fleet", fleet, "--zenoh-listen", f"tcp/{plant_ip}:7450", *auth]
        for j in (1, 2, 3):
            plant += ["--zenoh-connect", zen[j]]
        procs.start("plant", hosts.run("gcs", plant))
        for j in (1, 2, 3):
            host = "av1" if j == 1 else "av2"
            argv = [py, "-m", "autopilot", "--sysid", str(j), "--plant-host", plant_ip,
                    "--gcs-bind", vehicle_ip[j], "--comms", str(scenario), "--fleet", fleet,
                    "--zenoh-listen", zen[j], "--nice", "0", *auth]
            argv += [a for i in (1, 2, 3) if i != j for a in ("--zenoh-connect", zen[i])]
            procs.start(f"autopilot-{j}", hosts.run(host, argv))
        if intruder is not None:
            targets = [f"{vehicle_ip[j]}:{zport[j]}" for j in (1, 2, 3)] + [f"{plant_ip}:7450"]
            # nice 19: the namespaces share this machine's CPUs, an intruder host would not
            procs.start("intruder", hosts.run("x", [
                "nice", "-n", "19", py, "-c", INTRUDER, fleet, ",".join(targets),
                str(intruder), "600"]))
        gcs = [py, "gcs_tools/mission.py", str(scenario), "--no-spawn", "--no-pin", "--no-plots",
               "--out", str(out / "run"), "--quiet"]
        for j in (1, 2, 3):
            gcs += ["--vehicle", f"{j}={vehicle_ip[j]}:{14540 + j - 1}"]
        res = subprocess.run(hosts.run("gcs", gcs), capture_output=True, text=True, timeout=300,
                             cwd=Path(__file__).resolve().parents[2])
        assert res.returncode == 0, res.stderr[-3000:] + procs.log("plant")[-3000:]
        assert procs.wait_log("plant", "stats ", 30.0), procs.log("plant")[-2000:]
        line = [x for x in procs.log("plant").splitlines() if " stats " in x][-1]
        stats = json.loads(line.split(" stats ", 1)[1])
        if intruder is not None:
            time.sleep(0.6)  # its last counts
            stats["intruder"] = json.loads(intruder.read_text())
    return stats


def _telemetry(path: Path) -> list[dict[str, str]]:
    with open(path) as f:
        rows = [{k: v for k, v in r.items() if "wall" not in k} for r in csv.DictReader(f)]
    return [r for r in rows if float(r["t_s"]) <= DURATION - 0.5]


@pytest.mark.skipif(os.geteuid() != 0 or shutil.which("ip") is None,
                    reason="network namespaces need root and the ip command (iproute2)")
def test_the_fleet_across_hosts_with_an_intruder_host(creds, tmp_path, capsys):
    data = yaml.safe_load((SCENARIOS / "paper-fig3.4.yaml").read_text())
    data["duration"] = DURATION
    scenario = tmp_path / "paper.yaml"
    scenario.write_text(yaml.safe_dump(data))
    with Hosts() as hosts:
        quiet = _fleet_run(hosts, creds, scenario, tmp_path / "quiet", None)
        attacked = _fleet_run(hosts, creds, scenario, tmp_path / "attacked",
                              tmp_path / "intruder.json")
    made = subprocess.run(["ip", "netns", "list"], capture_output=True, text=True).stdout
    assert hosts.tag not in made  # removed
    x = attacked["intruder"]
    with capsys.disabled():
        print(f"\nfleet across namespaces: x{quiet['realtime_factor']:.1f} real time alone, "
              f"x{attacked['realtime_factor']:.1f} with the intruder ({x['puts']} forged puts, "
              f"{x['connections']} flood connections, {x['received']} samples received, "
              f"{x['peers']} Zenoh peers)")
    assert x["puts"] > 5_000 and x["connections"] > 100  # it really tried
    assert x["received"] == 0 and x["peers"] == 0  # it got nothing and reached nobody
    rows = _telemetry(tmp_path / "attacked" / "run" / "telemetry.csv")
    assert len(rows) > 3 * 10 * 30
    assert rows == _telemetry(tmp_path / "quiet" / "run" / "telemetry.csv")  # nothing changed
    last = {r["sysid"]: r for r in rows}
    assert all(float(r["lnk_rx"]) > 0 for r in last.values())
    summary = json.loads((tmp_path / "attacked" / "run" / "summary.json").read_text())
    assert summary["link"]["lost"] == 0
    # The flood does not slow the fleet much (the machine is shared: a loose bound).
    assert attacked["realtime_factor"] > 0.5 * quiet["realtime_factor"], (quiet, attacked)
    assert struct.calcsize("<IIf") == 12

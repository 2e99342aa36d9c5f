"""``python -m autopilot --sysid J``: the autopilot process of vehicle J.

It talks MAVLink to the plant simulator (sensors in, actuator commands out), MAVLink to
ground stations on its GCS port, and Zenoh to the other vehicles. See ``--help``.
"""

from __future__ import annotations

import gc

# Start-up builds ~100k long-lived objects (pymavlink's dialect, numpy, Zenoh) and almost no
# garbage, yet the cyclic collector passed over them again and again while importing, in every
# autopilot process (bench/README.md has the figures). So the imports below run without it;
# run as ``python -m autopilot`` their objects are then frozen (never scanned again; the
# control loop's own allocations leave no cycles).
_GC_WAS_ENABLED = gc.isenabled()
gc.disable()

import argparse
import dataclasses
import logging
import math
import os
import signal
import socket
import sys
import time
from typing import TYPE_CHECKING

from autopilot.failsafe import GCS_MIN_WALL, GCS_TIMEOUT, PLANT_TIMEOUT
from autopilot.formation import LINK_WAIT, Formation, load_link_config
from autopilot.gcs_link import GcsLink
from autopilot.mission_store import MissionServer
from autopilot.params import ParamStore
from autopilot.vehicle import Vehicle
from comms import busy_wait, hil, plant_link, safety_text
from comms.bus import MESH_HELP
from comms.config import ConfigError
from comms.mavudp import load_signing_key
from comms.plant_link import AutopilotEndpoint
from comms.ports import gcs_port, plant_port
from laws.nominal_model import NominalModel
from scenario.defaults import MAX_VEHICLES
from scenario.loader import navigation_of

if TYPE_CHECKING:
    from autopilot.ins import Ins

if __name__ == "__main__":
    gc.freeze()
if _GC_WAS_ENABLED:
    gc.enable()

DEFAULT_NICE = 5  # see _lower_priority
GCS_POLL_PERIOD = 0.02  # wall s: GCS housekeeping (retries, param stream) when nothing arrives
_MAX_DATAGRAM = 65535


def nominal_model(overrides: list[str]) -> NominalModel:
    """The default nominal model with FIELD=VALUE overrides applied."""
    fields = {f.name for f in dataclasses.fields(NominalModel) if f.init}
    changes = {}
    for item in overrides:
        name, sep, value = item.partition("=")
        if not sep or name not in fields:
            raise ValueError(f"{item!r}: expected FIELD=VALUE with FIELD one of the model's "
                             f"coefficients ({', '.join(sorted(fields))})")
        changes[name] = float(value)
    return dataclasses.replace(NominalModel(), **changes)


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(
        prog="python -m autopilot",
        description="Cross-track formation autopilot of one AUV (MAVLink SITL). "
        "Vehicle J is MAVLink system J; it reaches the plant on UDP 4560+J-1 and binds its "
        "GCS port 14540+J-1, answering whoever sends to it.",
        epilog="Failsafes (autopilot.failsafe): no sensor data for --plant-timeout wall s: the "
        f"plant is lost, the vehicle disarms and says so; no GCS message for {GCS_TIMEOUT:g} s "
        f"of simulated time (and {GCS_MIN_WALL:g} s wall at least): the GCS link is lost, the "
        "vehicle continues its mission and says so. Every socket binds to loopback unless "
        "--gcs-bind, --plant-host or --zenoh-listen say otherwise.",
    )
    ap.add_argument("--sysid", type=int, required=True, help=f"vehicle id J, 1..{MAX_VEHICLES}")
    ap.add_argument("--plant-host", default="127.0.0.1", help="plant simulator host")
    ap.add_argument("--plant-port", type=int, help="plant UDP port (default 4560+J-1)")
    ap.add_argument("--plant-link", choices=plant_link.KINDS, default="udp",
                    help="udp (default, the contract's port) or unix: the plant's Unix datagram "
                    "socket beside that port, for a plant on this host (Linux; what "
                    "gcs_tools/mission.py launches, cheaper per datagram)")
    ap.add_argument("--gcs-bind", default="127.0.0.1",
                    help="address to bind the GCS port on (default loopback only)")
    ap.add_argument("--gcs-port", type=int, help="GCS UDP port to bind (default 14540+J-1)")
    ap.add_argument("--gcs-out", metavar="HOST:PORT",
                    help="also send the telemetry to this ground station from the start, as PX4's "
                    "SITL does to QGroundControl's UDP 14550 (it answers to the GCS port)")
    ap.add_argument("--param", action="append", default=[], metavar="NAME=VALUE",
                    help="start with parameter NAME at VALUE instead of its default, checked as a "
                    "PARAM_SET is (repeatable; gcs_tools.fleet presets the scenario's this way)")
    ap.add_argument("--comms", metavar="FILE",
                    help="scenario YAML whose 'comms' section configures the simulated "
                    "inter-vehicle link (default: a perfect link, 0.1 s period)")
    ap.add_argument("--fleet", default="default",
                    help="fleet name: Zenoh key prefix formation/<fleet>/, keeps runs apart")
    ap.add_argument("--zenoh-listen", action="append", default=[], metavar="ENDPOINT",
                    help="Zenoh endpoint to listen on, e.g. tcp/127.0.0.1:7447 (repeatable)")
    ap.add_argument("--zenoh-connect", action="append", default=[], metavar="ENDPOINT",
                    help="Zenoh endpoint of another vehicle to connect to (repeatable)")
    ap.add_argument("--zenoh-router", metavar="ENDPOINT",
                    help="connect to a Zenoh router instead (client mode, for several hosts)")
    ap.add_argument("--zenoh-mesh", action="store_true", help=MESH_HELP)
    ap.add_argument("--zenoh-auth", metavar="DIR",
                    help="the fleet's credentials (python -m comms.credentials DIR): "
                    "authenticate as vehicle J under the fleet's access control")
    ap.add_argument("--no-zenoh", action="store_true",
                    help="run without the inter-vehicle link (u_c = u_d)")
    ap.add_argument("--link-wait", type=float, default=LINK_WAIT, metavar="S",
                    help="lockstep: wall seconds a control step waits for a neighbour's sample "
                    "that is due at that step (deterministic delivery, see README), before it "
                    f"goes on without it and logs that the run may differ (default {LINK_WAIT:g}); "
                    "0 = never wait (real-time runs: mission.py --realtime passes it)")
    ap.add_argument("--nominal", action="append", default=[], metavar="FIELD=VALUE",
                    help="override a coefficient of the autopilot's nominal design model, e.g. "
                    "X_uu=-2.0 (repeatable; the plant is not affected, so this configures a "
                    "model mismatch)")
    ap.add_argument("--signing-key", metavar="FILE",
                    help="MAVLink 2 signing on the GCS link: FILE holds the 32-byte secret (raw "
                    "or 64 hex digits); unsigned or badly signed messages other than HEARTBEAT "
                    "are then refused, and replays (old timestamps) too")
    ap.add_argument("--plant-timeout", type=float, default=PLANT_TIMEOUT, metavar="S",
                    help="wall seconds without sensor data before the plant counts as lost "
                    f"and the vehicle disarms (default {PLANT_TIMEOUT:g}; see autopilot.failsafe)")
    ap.add_argument("--nice", type=int, default=DEFAULT_NICE, metavar="N",
                    help="add N to the process's scheduling niceness at start (default "
                    f"{DEFAULT_NICE}): on a shared machine the plant, which keeps the clock, goes "
                    "first; 0 keeps the caller's priority")
    ap.add_argument("--spin-us", type=float, metavar="US",
                    help="busy-wait up to US microseconds for the next sensor sample before "
                    "blocking, while samples come that fast (lockstep at speed; "
                    f"comms/busy_wait.py); default ${busy_wait.SPIN_ENV} or "
                    f"{busy_wait.AUTOPILOT_SPIN * 1e6:g}, 0 = never (what "
                    "mission.py passes to an autopilot that shares the plant's CPU)")
    ap.add_argument("--no-yield", dest="yield_cpu", action="store_false",
                    help="do not yield the CPU between the answer to a state and the rest of "
                    "the step (telemetry, broadcast): what mission.py passes to an autopilot "
                    "alone beside the plant on its CPU, whose telemetry then runs while the "
                    "plant waits for the other answers rather than in the plant's next step")
    ap.add_argument("--log-level", default="INFO", choices=["DEBUG", "INFO", "WARNING"])
    args = ap.parse_args(argv)
    if args.zenoh_router is not None and (args.zenoh_listen or args.zenoh_connect
                                          or args.zenoh_mesh):
        ap.error("--zenoh-router (client of that router) excludes --zenoh-listen, "
                 "--zenoh-connect and --zenoh-mesh")
    if args.spin_us is not None and not (math.isfinite(args.spin_us) and args.spin_us >= 0):
        ap.error(f"--spin-us must be a finite number >= 0, got {args.spin_us:g}")
    try:
        args.model = nominal_model(args.nominal)
    except ValueError as e:
        ap.error(f"--nominal: {e}")
    args.key = None
    if args.signing_key is not None:
        try:
            args.key = load_signing_key(args.signing_key)
        except (OSError, ValueError) as e:
            ap.error(f"--signing-key: {e}")
    if not (math.isfinite(args.link_wait) and args.link_wait >= 0):
        ap.error(f"--link-wait must be a finite number >= 0, got {args.link_wait:g}")
    if not args.plant_timeout > 0:
        ap.error(f"--plant-timeout must be > 0, got {args.plant_timeout}")
    try:  # a bad file is one clear message before anything is started
        load_link_config(args.comms, args.sysid)
        args.ins = _navigation(args.comms)  # navigation: ins (None: the plant's ideal solution)
    except ConfigError as e:
        ap.error(f"--comms {e.in_file(args.comms)}")
    if not 1 <= args.sysid <= MAX_VEHICLES:
        ap.error(f"--sysid must be in 1..{MAX_VEHICLES}, got {args.sysid}")
    try:
        args.params = preset_params(args.param)
        args.gcs_out = parse_address(args.gcs_out) if args.gcs_out else None
    except ValueError as e:
        ap.error(str(e))
    args.plant_port = args.plant_port or plant_port(args.sysid)
    args.gcs_port = args.gcs_port or gcs_port(args.sysid)
    return args


def preset_params(items: list[str]) -> ParamStore:
    """The parameter table with NAME=VALUE items applied in order; ValueError naming the item."""
    store = ParamStore()
    for item in items:
        name, sep, value = item.partition("=")
        try:
            number = float(value)
        except ValueError:
            number = math.nan
        reason = (store.set(name.strip(), number) if sep and math.isfinite(number)
                  else "expected NAME=VALUE with a finite number")
        if reason is not None:
            raise ValueError(f"--param {item}: {reason}")
    return store


def parse_address(text: str) -> tuple[str, int]:
    """``HOST:PORT`` (or ``udpout:HOST:PORT``) -> (host, port); ValueError if malformed."""
    host, sep, port = text.removeprefix("udpout:").rpartition(":")
    if not (sep and host and port.isdigit() and 0 < int(port) < 65536):
        raise ValueError(f"--gcs-out: expected HOST:PORT, e.g. 127.0.0.1:14550, got {text!r}")
    return host, int(port)


class _Stop:
    def __init__(self) -> None:
        self.requested = False

    def __call__(self, signum: int, _frame: object) -> None:
        self.requested = True


def run(args: argparse.Namespace) -> int:
    log = logging.getLogger(f"autopilot.{args.sysid}")
    _lower_priority(args.nice, log)
    stop = _Stop()
    signal.signal(signal.SIGINT, stop)
    signal.signal(signal.SIGTERM, stop)

    endpoint = AutopilotEndpoint(args.plant_link, args.plant_host, args.plant_port)
    plant = endpoint.sock
    gcs_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        gcs_sock.bind((args.gcs_bind, args.gcs_port))
    except OSError as e:
        log.error("cannot bind GCS port %s:%d: %s", args.gcs_bind, args.gcs_port, e)
        return 2
    gcs_sock.setblocking(False)

    with Formation.open(args, log) as formation:
        params = args.params
        vehicle = Vehicle(args.sysid, params, args.model, formation, log, args.plant_timeout)
        vehicle.param_changed("--param")  # preset linkage weights: the row is published now

        def mission_factory(link: GcsLink) -> MissionServer:
            return MissionServer(link.mav, link.send_to, link.statustext,
                                 vehicle.validate_mission, vehicle.mission_accepted,
                                 vehicle.may_clear)

        gcs = GcsLink(args.sysid, gcs_sock, params, mission_factory, log, key=args.key)
        gcs.commands = vehicle
        vehicle.gcs = gcs
        if args.gcs_out is not None:
            gcs.add_static_peer(args.gcs_out)
        mav = hil.new_mavlink(args.sysid, hil.AUTOPILOT_COMPID)  # slow-path parser
        framer = hil.Framer(args.sysid, hil.AUTOPILOT_COMPID)
        assembler = hil.SensorAssembler()
        ins = args.ins
        log.info("vehicle %d up: plant %s, GCS port %s:%d, fleet %s%s", args.sysid,
                 endpoint.describe(), args.gcs_bind, args.gcs_port, args.fleet,
                 ", MAVLink signing on" if args.key is not None else "")

        next_beat = next_hello = next_gcs_poll = 0.0
        plant_seen = False
        last_sample: float | None = None  # wall time of the newest sensor sample
        socks = [plant, gcs_sock]
        # Busy-wait (comms.busy_wait) only while samples come faster than the budget:
        # in lockstep at speed, never in real time.
        spin = busy_wait.budget(busy_wait.AUTOPILOT_SPIN,
                                None if args.spin_us is None else args.spin_us * 1e-6)
        sample_gap = math.inf
        if formation.bus is not None and hasattr(formation.bus, "spin"):
            formation.bus.spin = spin  # the medium's records are awaited like the samples
        while not stop.requested:
            ready = busy_wait.wait_readable(socks, 0.05, spin if sample_gap < spin else 0.0)
            wall = time.monotonic()
            if plant in ready and _serve_plant(plant, mav, framer, assembler, vehicle, ins,
                                               args.yield_cpu):
                plant_seen = True
                sample_gap = wall - last_sample if last_sample is not None else math.inf
                last_sample = wall
            gcs.flush_telemetry(wall)  # held telemetry leaves within TELEMETRY_HOLD
            # At 50x real time the plant socket is ready 5000 times a wall second: the GCS
            # link is polled when it has data, and otherwise only for its timers.
            if gcs_sock in ready or wall >= next_gcs_poll:
                next_gcs_poll = wall + GCS_POLL_PERIOD
                gcs.poll(wall)
                vehicle.supervise(wall, last_sample)  # plant and GCS link loss
            if wall >= next_beat:
                next_beat = wall + 1.0
                gcs.broadcast(vehicle.telemetry.heartbeat())
                gcs.broadcast(vehicle.telemetry.sys_status())
                gcs.broadcast(vehicle.telemetry.extended_sys_state())
                if not vehicle.running:
                    vehicle.telemetry.send_position_snapshot()
            if wall >= next_hello:
                # Tells the plant where we are (and that we are alive); often until it answers.
                next_hello = wall + (1.0 if plant_seen else 0.1)
                endpoint.connect()  # a Unix peer must be up first: tried until it is
                try:
                    plant.send(framer.pack(vehicle.telemetry.heartbeat()))
                except OSError:
                    pass
        gcs.flush_telemetry()
        log.info("vehicle %d shutting down (signal) at t=%.2f", args.sysid, vehicle.t)
        formation.log_stats(vehicle.t)
        if ins is not None:
            log.info("navigation (ins): %s", ins.stats)
        gcs.log_stats()
    endpoint.close()
    gcs_sock.close()
    return 0


def _navigation(scenario_file: str | None) -> Ins | None:
    """``navigation: ins``: the vehicle's own filter (autopilot.ins, imported only then: it
    and its MAVLink dialect are a tenth of the autopilot's start-up); None: the plant's ideal
    solution."""
    if scenario_file is None or navigation_of(scenario_file)[0] != "ins":
        return None
    from autopilot.ins import ins_for

    return ins_for(scenario_file)


def _lower_priority(nice: int, log: logging.Logger) -> None:
    """Let the plant go first. The SITL's processes share a machine: a woken autopilot at the
    plant's priority preempts the plant while it sends the states, so with many vehicles in real
    time the plant starts cycles late and answers miss their period (measured: bench/README.md,
    "Priorities"). In lockstep it is neutral to slightly faster (the plant is on every cycle's
    critical path)."""
    if nice <= 0 or not hasattr(os, "nice"):
        return
    try:
        os.nice(nice)
    except OSError as e:
        log.warning("cannot lower the scheduling priority by %d: %s", nice, e)


def _serve_plant(plant: socket.socket, mav: hil.mavlink2.MAVLink, framer: hil.Framer,
                 assembler: hil.SensorAssembler, vehicle: Vehicle, ins: Ins | None = None,
                 yield_cpu: bool = True) -> bool:
    """Answer every sensor sample waiting on the plant socket; True if any arrived.

    The actuator command goes out before the neighbour broadcast and the telemetry: the plant
    (and every other vehicle in the lockstep) waits for the former only. After it the process
    yields its CPU once (``yield_cpu``): a vehicle pinned to the same CPU whose state is waiting
    (or the plant, woken by the answer) runs before this one's telemetry, which nothing waits
    for (measured: bench/README.md, "the medium's hops"). An autopilot alone beside the plant
    (``--no-yield``) goes on instead: yielded, its telemetry waited until the plant's next
    serial phase and took the plant's CPU there (bench/README.md, "sixth session").
    """
    got = False
    while True:
        try:
            data = plant.recv(_MAX_DATAGRAM)
        except (BlockingIOError, InterruptedError):
            return got
        except OSError:  # e.g. ECONNREFUSED while the plant is not up yet
            return got
        formation = vehicle.formation
        due, data = hil.split_count(data, hil.RX_COUNT)
        if due is not None:
            formation.rx_due = due  # the medium's records by this step (comms.modem)
        fast = hil.decode_sensors(data)
        if fast is None and ins is not None:  # navigation: ins: the filter's (autopilot.ins)
            modem = formation.modem  # USBL fixes reach its modem (comms.medium)
            fast = ins.sample(data, vehicle.origin,
                              modem.take_stations() if modem is not None else ())
        samples = [fast] if fast is not None else _parse_slow(mav, data, assembler, vehicle)
        for sample in samples:
            got = True
            pitch, yaw, thrust, mode = vehicle.on_sensors(sample)
            # The packets it handed over so far (the medium waits for them), then the command.
            answer = (hil.count_frame(framer, hil.TX_COUNT, sample.time_usec,
                                      formation.tx_count)
                      if formation.modem is not None and formation.tx_count_moved() else b""
                      ) + framer.actuators(sample.time_usec, pitch, yaw, thrust, mode)
            # This step's packet first (a slot step only): the plant's medium waits for it
            # before it steps on, so it should be on its way before the answer.
            formation.publish()
            try:
                plant.send(answer)
            except OSError:
                pass
            if yield_cpu:
                os.sched_yield()  # the others first (docstring)
            vehicle.after_command()
            status = ins.due_status(sample.time_usec) if ins is not None else None
            if status is not None and vehicle.gcs is not None:
                vehicle.gcs.broadcast(status)
        if fast is not None:
            # In lockstep the next state comes only after this answer: another recv would
            # just raise BlockingIOError (the select loop returns at once if more is waiting).
            return True


def _parse_slow(mav: hil.mavlink2.MAVLink, data: bytes, assembler: hil.SensorAssembler,
                vehicle: Vehicle) -> list[hil.SensorSample]:
    """pymavlink's parser for what the fast codec does not take (GPS_GLOBAL_ORIGIN...)."""
    samples = []
    for msg in mav.parse_buffer(data) or []:
        if msg.get_msgId() == hil.mavlink2.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN:
            vehicle.on_origin(msg.latitude * 1e-7, msg.longitude * 1e-7, msg.altitude * 1e-3)
            continue
        if msg.get_msgId() == hil.mavlink2.MAVLINK_MSG_ID_STATUSTEXT:
            held = hil.parse_held(msg.text)
            if held is not None:
                vehicle.on_clock_held(held)
            elif msg.text.startswith(safety_text.PREFIXES):  # the plant's separation report
                vehicle.status(msg.text, msg.severity)  # relayed unchanged to the GCS
            continue
        sample = assembler.feed(msg)
        if sample is not None:
            samples.append(sample)
    return samples


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    logging.basicConfig(level=args.log_level, stream=sys.stderr,
                        format="%(asctime)s %(name)s %(levelname)s %(message)s")
    return run(args)


if __name__ == "__main__":
    sys.exit(main())

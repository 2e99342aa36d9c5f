"""``python -m plant_sim --scenario FILE``: the plant simulator of every vehicle of a scenario."""

from __future__ import annotations

import gc

# The imports below (numba, numpy, pymavlink's dialect) and numba's own start-up build ~110k
# long-lived objects and almost no garbage, yet the cyclic collector passed over them ~180
# times in every plant start (bench/README.md has the figures).
# So they run without it; run as ``python -m plant_sim`` their objects are then frozen (never
# scanned again). As in autopilot/__main__.py; imported as a module, only the imports run
# without the collector.
_GC_WAS_ENABLED = gc.isenabled()
gc.disable()

import argparse
import logging
import math
import signal
import sys

from comms.bus import MESH_HELP
from comms.config import ConfigError
from comms.ports import PLANT_PORT_BASE
from plant_sim.jit_startup import skip_blas_probe
from plant_sim.separation import SeparationWatch
from plant_sim.server import HOLD_TIMEOUT, HoldTimeout, PlantServer
from plant_sim.truth import TruthLog
from plant_sim.world import World
from scenario.loader import load_scenario

if __name__ == "__main__":
    skip_blas_probe()  # numba's registries, still without the collector (main() repeats it)
    gc.freeze()
if _GC_WAS_ENABLED:
    gc.enable()



def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(
        prog="python -m plant_sim",
        description="6-DOF REMUS-100-class plant simulator for every vehicle of a scenario. "
        "Vehicle J's autopilot reaches it over MAVLink on UDP 4560+J-1. Lockstep by default: "
        "the clock is held at 0 until every vehicle is armed and in AUTO, then advances one "
        "control period per answered step, and the process exits 0 at the scenario's duration.",
    )
    ap.add_argument("--scenario", required=True, metavar="FILE", help="scenario YAML")
    ap.add_argument("--bind", default="127.0.0.1",
                    help="address to bind the vehicle ports on (default loopback only)")
    ap.add_argument("--base-port", type=int, default=PLANT_PORT_BASE,
                    help="vehicle J's port is BASE+J-1 (default 4560)")
    ap.add_argument("--port", action="append", default=[], metavar="J=PORT",
                    help="port of vehicle J, overriding --base-port (repeatable)")
    ap.add_argument("--realtime", action="store_true",
                    help="pace the clock to the wall instead of lockstep")
    ap.add_argument("--speed", type=float, default=1.0,
                    help="with --realtime: simulated seconds per wall second (default 1)")
    ap.add_argument("--max-speed", type=float, metavar="K",
                    help="lockstep, but never faster than K simulated s per wall s (default: "
                    "as fast as the machine allows)")
    ap.add_argument("--duration", type=float, help="override the scenario's duration, s")
    ap.add_argument("--hold-timeout", type=float, default=HOLD_TIMEOUT, metavar="S",
                    help="give up (exit 3, saying who never armed) when the clock has been held "
                    "at t=0 for S wall seconds without a vehicle arming, starting or appearing "
                    f"(default {HOLD_TIMEOUT:g}; 0 = wait for ever, e.g. for a slow manual set-up)")
    ap.add_argument("--truth", metavar="FILE",
                    help="write every vehicle's true state to FILE (a tlog, plant_sim.truth)")
    zen = ap.add_argument_group(
        "the acoustic medium", "The medium between the vehicles' modems runs here, beside the "
        "world (plant_sim.medium_link): it takes each vehicle's packets on Zenoh and delivers "
        "each receiver's, deciding every fate from the true positions (docs/architecture.md).")
    zen.add_argument("--fleet", default="default",
                     help="fleet name: the Zenoh keys formation/<fleet>/ of the vehicles")
    zen.add_argument("--zenoh-listen", action="append", default=[], metavar="ENDPOINT",
                     help="Zenoh endpoint to listen on (repeatable; default an ephemeral "
                     "loopback port)")
    zen.add_argument("--zenoh-connect", action="append", default=[], metavar="ENDPOINT",
                     help="Zenoh endpoint of a vehicle to connect to (repeatable)")
    zen.add_argument("--zenoh-router", metavar="ENDPOINT",
                     help="connect to a Zenoh router instead (client mode, for several hosts)")
    zen.add_argument("--zenoh-mesh", action="store_true", help=MESH_HELP)
    zen.add_argument("--zenoh-auth", metavar="DIR",
                     help="the fleet's credentials (python -m comms.credentials DIR): "
                     "authenticate as the medium and apply the fleet's access control")
    zen.add_argument("--no-medium", action="store_true",
                     help="no medium: the vehicles hear nothing of each other (u_c = u_d)")
    zen.add_argument("--medium-delivers", choices=("all", "linked"), default="all",
                     help="whose packets' records the medium sends each vehicle: every "
                     "vehicle's (default), or only those its formation.links name (its modem's "
                     "address filter; what mission.py runs, as it uploads those links; a ground "
                     "station that sets other FORM_G_<i> needs all). Every fate is drawn either "
                     "way: only the records a vehicle would ignore are not sent")
    ap.add_argument("--log-level", default="INFO", choices=["DEBUG", "INFO", "WARNING"])
    args = ap.parse_args(argv)
    if args.zenoh_router is not None and (args.zenoh_listen or args.zenoh_connect
                                          or args.zenoh_mesh):
        ap.error("--zenoh-router (client of that router) excludes --zenoh-listen, "
                 "--zenoh-connect and --zenoh-mesh")
    overrides = {}
    for item in args.port:
        try:
            j, p = item.split("=", 1)
            overrides[int(j)] = int(p)
        except ValueError:
            ap.error(f"--port expects J=PORT, got {item!r}")
    args.port_overrides = overrides
    if args.speed <= 0:
        ap.error("--speed must be > 0")
    if args.max_speed is not None and not (args.max_speed > 0 and math.isfinite(args.max_speed)):
        ap.error("--max-speed must be a finite number > 0")
    if args.max_speed is not None and args.realtime:
        ap.error("--max-speed paces the lockstep; with --realtime use --speed")
    if args.duration is not None and args.duration <= 0:
        ap.error("--duration must be > 0")
    if not (math.isfinite(args.hold_timeout) and args.hold_timeout >= 0):
        ap.error("--hold-timeout must be a finite number >= 0")
    return args


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    skip_blas_probe()  # before the first kernel call: ~0.3 s CPU less (plant_sim.jit_startup)
    logging.basicConfig(level=args.log_level, stream=sys.stderr,
                        format="%(asctime)s %(name)s %(levelname)s %(message)s")
    log = logging.getLogger("plant")
    try:
        sc = load_scenario(args.scenario)
    except ConfigError as e:
        print(f"plant_sim: {e.in_file(args.scenario)}", file=sys.stderr)
        return 2
    except OSError as e:
        print(f"plant_sim: {args.scenario}: {e}", file=sys.stderr)
        return 2
    ports = {v.id: args.port_overrides.get(v.id, args.base_port + v.id - 1) for v in sc.vehicles}
    world = World(sc)
    try:
        server = PlantServer(world, ports, args.bind, args.duration or sc.duration,
                             args.realtime, args.speed, log, args.max_speed,
                             hold_timeout=args.hold_timeout,
                             separation=SeparationWatch.for_scenario(sc),
                             truth=TruthLog(args.truth, world.ids) if args.truth else None)
    except OSError as e:
        print(f"plant_sim: cannot bind vehicle ports {ports}: {e}", file=sys.stderr)
        return 2

    def _stop(signum: int, _frame: object) -> None:
        server.stop_requested = True

    bus = None
    usbl = sc.navigation == "ins" and sc.sensors.usbl is not None  # a station transmits
    if not args.no_medium and (len(sc.ids) > 1 or usbl):
        try:
            bus = open_medium(server, sc, args, log)
        except (OSError, ValueError, ConfigError) as e:
            print(f"plant_sim: the medium: {e}", file=sys.stderr)
            server.close()
            return 2
    if server.medium is not None and world.nav_sensors is not None:
        world.nav_sensors.medium = server.medium.medium  # USBL fixes through it

    signal.signal(signal.SIGINT, _stop)
    signal.signal(signal.SIGTERM, _stop)
    log.info("plant up: %d vehicle(s) %s on %s, %s", len(ports), ports, args.bind,
             f"real time x{args.speed:g}" if args.realtime else "lockstep"
             + (f" at most x{args.max_speed:g} real time" if args.max_speed else ""))
    try:
        return server.run()
    except HoldTimeout as e:
        log.error("%s", e)
        print(f"plant_sim: {e}", file=sys.stderr)
        return 3
    finally:
        server.close()
        if bus is not None:
            bus.close()


def open_medium(server: PlantServer, sc, args: argparse.Namespace, log: logging.Logger):
    """The medium's Zenoh bus, open, and its link hooked into the server."""
    from comms.bus import MediumBus
    from comms.zenoh_auth import MEDIUM, load_auth
    from plant_sim.medium_link import MediumLink

    auth = load_auth(args.zenoh_auth, MEDIUM, args.fleet) if args.zenoh_auth else None
    bus = MediumBus(args.fleet, sc.ids, listen=args.zenoh_listen, connect=args.zenoh_connect,
                    router=args.zenoh_router, auth=auth, mesh=args.zenoh_mesh).open()
    bus.spin = server.spin  # the announced packets are awaited like the answers
    listeners = ({j: sc.formation.neighbours(j) for j in sc.ids}
                 if args.medium_delivers == "linked" else None)
    server.medium = MediumLink(server.world, sc.comms, bus, log, listeners=listeners)
    log.info("medium up: fleet %s, %d vehicles%s", args.fleet, len(sc.ids),
             ", access control on" if auth is not None else "")
    return bus


if __name__ == "__main__":
    sys.exit(main())

"""The SITL's closed loop in one process, without sockets: the floor of its overhead.

The same :class:`~plant_sim.world.World` (plant) and the same
:class:`~autopilot.vehicle.Vehicle` objects (navigation, path tracking, LOS cross-track laws,
allocation, coordination (3.51) over the vehicle's :class:`~comms.modem.Modem`) as the SITL run,
wired directly: each step the world's sensor samples go to every vehicle's ``on_sensors`` and
their commands back to the world. The inter-vehicle link is a
:class:`~comms.memory_network.MemoryNetwork` instead of Zenoh, beside the same medium
(:class:`~comms.medium.Medium` behind :class:`~comms.medium.Relay`, as the plant runs it) fed
with the world's true positions: the same fates, instant transport. Set-up follows
``gcs_tools/mission.py``: the scenario's path as a local-NED mission, the
same parameters (:func:`scenario.parameters.vehicle_parameters`), origin, arm, mission start.

The MAVLink link carries the sensor values and commands as float32; ``quantize=True``
(default) rounds them the same way, so the vehicles see exactly the numbers they see in SITL.
No telemetry is encoded (no GCS is attached: ``Vehicle.gcs`` is None).

``python -m bench.inprocess SCENARIO [--duration S]`` runs one and prints its timing. It lives
in bench/ because it needs both sides, the plant and the autopilot, in one process.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import math
import struct
import sys
import time
from dataclasses import dataclass
from typing import Any

from pymavlink.dialects.v20 import common as mavlink2

from autopilot.formation import Formation
from autopilot.params import ParamStore
from autopilot.vehicle import Vehicle
from comms.hil import SensorSample
from comms.medium import Medium
from comms.memory_network import MemoryNetwork
from comms.mission_item import waypoint
from laws.nominal_model import NominalModel
from plant_sim.medium_link import true_positions
from plant_sim.world import World
from scenario.loader import load_scenario
from scenario.model import Scenario
from scenario.parameters import vehicle_parameters

_F32_SENSORS = struct.Struct("<16f")
_F32_COMMAND = struct.Struct("<3f")


def quantize_sample(s: SensorSample) -> SensorSample:
    """The sample as the autopilot decodes it: every float field rounded to float32."""
    f = _F32_SENSORS.unpack(_F32_SENSORS.pack(*s.pos, *s.quat, *s.vel_body, *s.rates,
                                              *s.specific_force))
    return SensorSample(s.time_usec, f[0:3], f[3:7], f[7:10], f[10:13], f[13:16])


def make_vehicle(sc: Scenario, sysid: int, network: MemoryNetwork,
                 log: logging.Logger) -> Vehicle:
    """Vehicle ``sysid`` configured as mission.py configures it (mission, parameters, origin).

    Parameters are set in mission.py's order, each as a PARAM_SET would (the vehicle derives
    its configuration and publishes its linkage row); a refusal raises ValueError naming it.
    """
    formation = Formation(sysid, sc.comms, list(sc.ids), network.bus(sysid, ()),
                          1.0 / sc.control_rate, log, fleet_known=True)
    model = dataclasses.replace(NominalModel(), **dict(sc.nominal))
    vehicle = Vehicle(sysid, ParamStore(), model, formation, log)
    for name, value in vehicle_parameters(sc, sysid):
        reason = vehicle.params.set(name, value)
        if reason is not None:
            raise ValueError(f"vehicle {sysid}: {reason}")
        vehicle.param_changed(name)
    vehicle.on_origin(sc.origin.lat, sc.origin.lon, sc.origin.alt)
    items = [waypoint(k, p) for k, p in enumerate(sc.path)]
    problem = vehicle.validate_mission(items)
    if problem is not None:
        raise ValueError(f"vehicle {sysid}: mission refused: {problem}")
    vehicle.mission_accepted(items)
    return vehicle


@dataclass(frozen=True)
class InProcessResult:
    """Timing of one in-process run and the final plant states (N, 15)."""

    n_vehicles: int
    steps: int
    sim_s: float
    wall_s: float
    setup_s: float
    cycle_median_us: float
    cycle_p99_us: float
    final_states: list[list[float]]

    @property
    def realtime_factor(self) -> float:
        return self.sim_s / self.wall_s if self.wall_s > 0 else math.inf

    def as_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d.pop("final_states")
        d["realtime_factor"] = self.realtime_factor
        d["vehicle_steps_per_wall_s"] = self.n_vehicles * self.steps / self.wall_s
        return d


class InProcessLoop:
    """World + vehicles of one scenario, stepped in lockstep by plain function calls."""

    def __init__(self, sc: Scenario, quantize: bool = True,
                 log: logging.Logger | None = None) -> None:
        self.scenario = sc
        self.quantize = quantize
        self.log = log or logging.getLogger("inprocess")
        self.world = World(sc)
        self.network = MemoryNetwork(Medium(sc.comms, sc.ids, 1.0 / sc.control_rate))
        self.vehicles = [make_vehicle(sc, j, self.network, self.log) for j in sc.ids]
        self.dt_us = int(round(1e6 / sc.control_rate))
        self.step = 0

    def _step(self) -> None:
        """One control period: sensors at t -> every vehicle's command -> integrate dt."""
        world, quantize, network = self.world, self.quantize, self.network
        t = self.step * self.dt_us * 1e-6
        positions = true_positions(world)
        network.deliver(t, positions)  # as the plant does before it sends the state of t
        for vehicle in self.vehicles:
            vehicle.formation.rx_due = network.rx_due(vehicle.sysid)
        for index, (vehicle, sample) in enumerate(
                zip(self.vehicles, world.sensor_samples(self.step * self.dt_us), strict=True)):
            pitch, yaw, thrust, _mode = vehicle.on_sensors(
                quantize_sample(sample) if quantize else sample)
            if quantize:
                pitch, yaw, thrust = _F32_COMMAND.unpack(_F32_COMMAND.pack(pitch, yaw, thrust))
            world.set_command(index, pitch, yaw, thrust)
            vehicle.after_command()
        network.settle(t, positions)  # every packet of step t, before the world moves on
        world.advance(self.dt_us * 1e-6)
        self.step += 1

    def start(self) -> None:
        """Navigation data at t = 0, then arm and start every vehicle (as mission.py does)."""
        for vehicle, sample in zip(self.vehicles, self.world.sensor_samples(0), strict=True):
            vehicle.on_sensors(quantize_sample(sample) if self.quantize else sample)
            for cmd, prm in ((mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, (1.0,)),
                             (mavlink2.MAV_CMD_MISSION_START, (0.0, 0.0))):
                result, text = vehicle.command(cmd, prm)
                if result != mavlink2.MAV_RESULT_ACCEPTED:
                    raise RuntimeError(f"vehicle {vehicle.sysid}: {text}")

    def run(self, duration: float | None = None) -> InProcessResult:
        t_setup = time.perf_counter()
        self.start()
        duration = self.scenario.duration if duration is None else duration
        n_steps = int(math.ceil(duration * 1e6 / self.dt_us - 1e-9))
        cycles = []
        perf = time.perf_counter
        t0 = perf()
        for _ in range(n_steps):
            c0 = perf()
            self._step()
            cycles.append(perf() - c0)
        wall = perf() - t0
        cycles.sort()
        return InProcessResult(
            n_vehicles=len(self.vehicles), steps=n_steps, sim_s=n_steps * self.dt_us * 1e-6,
            wall_s=wall, setup_s=t0 - t_setup,
            cycle_median_us=cycles[len(cycles) // 2] * 1e6 if cycles else 0.0,
            cycle_p99_us=cycles[min(len(cycles) - 1, int(0.99 * len(cycles)))] * 1e6
            if cycles else 0.0,
            final_states=self.world.states.tolist(),
        )


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.inprocess",
                                 description="Run a scenario's closed loop in one process "
                                 "(no sockets, no telemetry) and print its timing as JSON.")
    ap.add_argument("scenario", help="scenario YAML")
    ap.add_argument("--duration", type=float, help="override the scenario's duration, s")
    ap.add_argument("--no-quantize", action="store_true",
                    help="pass float64 values instead of rounding them to float32 like MAVLink")
    args = ap.parse_args(argv)
    sc = load_scenario(args.scenario)
    result = InProcessLoop(sc, quantize=not args.no_quantize).run(args.duration)
    print(json.dumps(result.as_dict(), indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""One vehicle's autopilot: modes, arming, mission activation and the control step.

This module holds the vehicle's modes and wires its parts, each with one job, to the MAVLink
links: the arming checks (autopilot.arming), the mission (autopilot.mission), the control step
(autopilot.control_step: the laws, the trackers, allocation, coordination) and the link
supervision (autopilot.link_supervision). It holds no mathematics of its own. The
autopilot sees only what a real vehicle would: its sensors (from the plant over MAVLink),
its nominal model, its parameters and mission (from the GCS) and its neighbours' samples.

Modes (``HEARTBEAT.custom_mode``, PX4's main/sub modes under ``MAV_AUTOPILOT_PX4``, see
comms.flight_modes): MANUAL = idle, propeller stopped and fins centred; MISSION ("AUTO" in this
project's texts) = following the mission. ``MAV_CMD_MISSION_START`` (or a mode request for
MISSION) switches an armed vehicle to it; disarming stops the propeller. What else clients ask
(identification, speed changes, the current item...) is autopilot.client_requests; what the
vehicle sends its ground stations, and their stream and message requests, is
autopilot.telemetry_sender: two more parts, each holding a reference to this vehicle.

Bad input: a command whose parameters are not finite or out of their domain is
refused (``MAV_RESULT_DENIED``) without acting; a sensor sample that is not plausible
(autopilot.plausibility: not finite, outside a physical envelope or, while running, not
continuous in time) is not steered on (the step outputs zeros) and is counted and reported; a
non-finite control output is replaced by zeros. Arming checks every condition that can be checked
(autopilot.arming); link losses (plant, GCS) are handled by :meth:`Vehicle.supervise`
(autopilot.link_supervision, autopilot.failsafe).
"""

from __future__ import annotations

import logging
import math
from dataclasses import replace

from pymavlink.dialects.v20 import common as mavlink2

from autopilot.arming import arm_problem
from autopilot.client_requests import ClientRequests
from autopilot.client_requests import command_param as _param
from autopilot.control_step import Command, ControlStep, decade
from autopilot.failsafe import PLANT_TIMEOUT
from autopilot.formation import Formation
from autopilot.gcs_link import GcsLink
from autopilot.link_supervision import LinkSupervisor
from autopilot.mission import Mission, mission_problem
from autopilot.mission_store import Refusal
from autopilot.navigation import NavState, nav_from_sensors
from autopilot.params import ParamStore, cross_track_gains
from autopilot.path import PathState
from autopilot.plausibility import sample_problem
from autopilot.telemetry_sender import TelemetrySender
from autopilot.turn_tracker import make_tracker
from comms.hil import ARMED_AUTO, SensorSample
from comms.mission_item import MissionItem
from geometry.geodesy import Origin
from laws.linkage import Problem
from laws.nominal_model import NominalModel

M = mavlink2
_BASE = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED


class Vehicle:
    """Modes of vehicle ``sysid`` and the wiring of its parts (module docstring)."""

    def __init__(self, sysid: int, params: ParamStore, model: NominalModel,
                 formation: Formation, log: logging.Logger,
                 plant_timeout: float = PLANT_TIMEOUT) -> None:
        self.sysid = sysid
        self.params = params
        self.formation = formation
        formation.notify = self.status
        self.log = log
        self.gcs: GcsLink | None = None
        self.origin: Origin | None = None
        self.armed = False
        self.auto = False
        self.nav: NavState | None = None
        self.t = 0.0
        self.mission = Mission()
        self.control = ControlStep(model, cross_track_gains(params.values), formation,
                                   self.mission, self._path_event, self.status)
        self.links = LinkSupervisor(self.status, plant_timeout)
        self.telemetry = TelemetrySender(self)
        self.requests = ClientRequests(self)
        self.rejected_sensor = 0  # samples not steered on (see the module docstring)
        self._derived_version = -1

    @property
    def model(self) -> NominalModel:
        """The nominal model the laws use (its speed envelope from VEH_UMIN, VEH_UMAX)."""
        return self.control.model

    @property
    def pstate(self) -> PathState | None:
        """The path tracker's state at the last control step (None before the first)."""
        return self.control.pstate

    # ------------------------------------------------------------------ derived config
    def refresh(self) -> None:
        """Re-derive gains, offset, model envelope and formation speed after parameter changes
        (at once if they changed since the last call, else nothing)."""
        if self._derived_version == self.params.version:
            return
        p = self.params
        control = self.control
        control.configure(cross_track_gains(p.values),
                          replace(control.model, U_MIN=p["VEH_UMIN"], U_MAX=p["VEH_UMAX"]),
                          p["LOS_GUIDE"] == 1.0, p["LOS_SIGMA_Y"], p["LOS_SIGMA_Z"], self.offset)
        u_d = self.mission.speed if self.mission.speed is not None else p["FORM_UD"]
        self.formation.configure(p.gamma_row(), u_d, p["FORM_A"])
        self._derived_version = p.version
        self._share_plan()

    def _share_plan(self) -> None:
        """The preflight handshake (autopilot.fleet_plans): this mission's speed schedule."""
        self.formation.plans.share(self.mission.schedule(self.params["FORM_UD"]))

    @property
    def offset(self) -> tuple[float, float, float]:
        p = self.params
        return (p["FORM_DX"], p["FORM_DY"], p["FORM_DZ"])

    # ------------------------------------------------------------------ GCS commands
    def status(self, text: str, severity: int = M.MAV_SEVERITY_INFO) -> None:
        if self.gcs is not None:
            self.gcs.statustext(severity, text)
        else:
            self.log.info("%s", text)

    def arm_problem(self) -> Problem | None:
        """(why the vehicle may not arm, whether that may pass by itself), or None
        (autopilot.arming, with the parameters derived now)."""
        self.refresh()
        return arm_problem(self.sysid, self.params, self.model, self.mission.path,
                           self.mission.plan, self.formation, self.nav is not None)

    def command(self, cmd: int, prm: tuple[float, ...]) -> tuple[int, str | None]:
        """Act on a COMMAND_LONG / COMMAND_INT; (MAV_RESULT, reason for a STATUSTEXT or None).

        Only the parameters a command reads are checked, and one that is not finite or outside
        its domain refuses the whole command: NaN must never arm, disarm or crash anything.
        """
        handled = self.requests.client_command(cmd, prm)
        if handled is None:
            handled = self.telemetry.stream_command(cmd, prm)
        if handled is not None:
            return handled
        if cmd == M.MAV_CMD_COMPONENT_ARM_DISARM:
            if _param(prm, 0) not in (0.0, 1.0):
                return M.MAV_RESULT_DENIED, f"Arm/disarm refused: param1 {_param(prm, 0)} not 0/1"
            return self.arm(_param(prm, 0) == 1.0)
        if cmd == M.MAV_CMD_MISSION_START:
            first, last = _param(prm, 0), _param(prm, 1)  # the whole mission is flown anyway
            if not (math.isfinite(first) and math.isfinite(last)):
                return M.MAV_RESULT_DENIED, f"Mission start refused: items {first}, {last}"
            return self.start()
        return M.MAV_RESULT_UNSUPPORTED, None

    def param_changed(self, name: str) -> None:
        """A GCS set a parameter: derive at once (the formation publishes its linkage row)."""
        self.refresh()

    def client_message(self, msg: mavlink2.MAVLink_message) -> tuple[int, str | None] | None:
        """SET_MODE, MISSION_SET_CURRENT (autopilot.client_requests)."""
        return self.requests.client_message(msg)

    def greeting(self) -> list[mavlink2.MAVLink_message]:
        """What a newly heard ground station gets at once (autopilot.telemetry_sender)."""
        return self.telemetry.greeting()

    def arm(self, arm: bool) -> tuple[int, str | None]:
        """Arm (if :meth:`arm_problem` finds nothing) or disarm."""
        if not arm:
            self.armed = self.auto = False
            return M.MAV_RESULT_ACCEPTED, "Disarmed"
        problem = self.arm_problem()
        if problem:
            reason, transient = problem
            # A transient refusal (the plant or a neighbour is starting): the GCS may retry.
            result = M.MAV_RESULT_TEMPORARILY_REJECTED if transient else M.MAV_RESULT_DENIED
            return result, f"Arm refused: {reason}"
        self.armed = True
        return M.MAV_RESULT_ACCEPTED, "Armed"

    def start(self) -> tuple[int, str | None]:
        """Start the mission (MISSION mode) on an armed vehicle, from its current segment."""
        if not self.armed:
            return M.MAV_RESULT_DENIED, "Mission start refused: not armed"
        if self.mission.path is None:
            return M.MAV_RESULT_DENIED, "Mission start refused: no mission"
        plans = self.formation.plans.check()
        if plans is not None:
            return M.MAV_RESULT_DENIED, f"Mission start refused: {plans}"
        self.auto = True
        self._new_tracker()
        self.control.current_compensation.start()
        return M.MAV_RESULT_ACCEPTED, "Mission started (AUTO)"

    def _new_tracker(self) -> None:
        """Fly the path from its current segment (0 unless a GCS set another) with the
        mission's speeds from there on."""
        mission = self.mission
        assert mission.path is not None
        tracker = make_tracker(mission.path, self.params["LOS_TURN_R"], self.offset)
        tracker.reset(min(mission.start_segment, len(mission.path.segments) - 1))
        self.control.tracker = tracker
        mission.restart_speeds()
        self.update_mission_speed(-math.inf)
        if mission.speed is None:
            self._derived_version = -1  # back to FORM_UD
            self.refresh()

    def update_mission_speed(self, xi: float) -> None:
        """Apply the mission's u_d at reference position ``xi`` (m) to the formation."""
        if self.mission.update_speed(xi):
            speed = self.mission.speed
            p = self.params
            self.formation.configure(p.gamma_row(), speed, p["FORM_A"])
            self.status(f"u_d = {speed:g} m/s (mission)")

    def set_origin(self, lat: float, lon: float, alt: float) -> str | None:
        if self.armed:
            return "cannot move the origin while armed"
        if not (math.isfinite(lat) and math.isfinite(lon) and abs(lat) <= 90 and abs(lon) <= 180):
            return f"invalid origin {lat}, {lon}"
        self.origin = Origin(lat, lon, alt)
        self._rebuild_path()
        self.telemetry.send_origin()
        return None

    # ------------------------------------------------------------------ mission
    def validate_mission(self, items: list[MissionItem]) -> str | Refusal | None:
        """autopilot.mission_store: why an upload is refused (autopilot.mission), or None."""
        return mission_problem(items, self.origin, self.params, self.model, self.armed,
                               self.formation.plans)

    def mission_accepted(self, items: list[MissionItem]) -> None:
        mission = self.mission
        mission.accept(items, self.origin)
        self._share_plan()
        if self.auto and mission.path is not None:
            self._new_tracker()
        elif mission.path is None:
            self.auto = False
            mission.speed = None
            self._derived_version = -1

    def may_clear(self) -> str | None:
        return "cannot clear the mission while it runs" if self.auto else None

    def _rebuild_path(self) -> None:
        self.mission.rebuild(self.origin)
        self._share_plan()

    # ------------------------------------------------------------------ plant side
    def on_origin(self, lat: float, lon: float, alt: float) -> None:
        if self.origin is None:
            self.origin = Origin(lat, lon, alt)
            self.log.info("origin from plant: %.7f %.7f %.1f", lat, lon, alt)
            self._rebuild_path()
            self.telemetry.send_origin()

    def on_clock_held(self, waiting_for: list[int]) -> None:
        """The plant holds the clock at t=0 for these vehicles (its ``held:`` STATUSTEXT)."""
        if self.running and waiting_for:
            self.status("Clock held at t=0: waiting for vehicle(s) "
                        f"{', '.join(map(str, waiting_for))} to arm and start",
                        M.MAV_SEVERITY_NOTICE)

    def on_sensors(self, s: SensorSample) -> Command:
        """One control step: sensors at time t -> (pitch, yaw, thrust) normalized, mode."""
        problem = sample_problem(s, self.t, self.armed and self.auto)
        if problem is not None:
            self._reject_sensor(problem)
            return 0.0, 0.0, 0.0, self.mode_flags
        self.t = s.time_usec * 1e-6
        try:
            nav = nav_from_sensors(self.t, s.pos, s.quat, s.vel_body, s.rates, s.specific_force)
        except ValueError as e:
            self._reject_sensor(str(e))
            return 0.0, 0.0, 0.0, self.mode_flags
        self.nav = nav
        control = self.control
        if not (self.armed and self.auto and control.tracker is not None):
            return 0.0, 0.0, 0.0, self.mode_flags
        self.refresh()
        return control.step(self.t, nav, self.mode_flags)

    def _path_event(self, ps: PathState) -> None:
        """The control step passed waypoints, or the reference position of a speed change."""
        for wp in ps.reached:
            self._on_waypoint_reached(wp)
        if ps.xi >= self.mission.next_speed_xi:
            self.update_mission_speed(ps.xi)

    def _reject_sensor(self, reason: str) -> None:
        self.rejected_sensor += 1
        if decade(self.rejected_sensor):  # 1st, 10th, 100th...: bounded reporting
            self.status(f"Sensor sample rejected ({self.rejected_sensor}x): {reason}",
                        M.MAV_SEVERITY_WARNING)

    # ------------------------------------------------------------------ link supervision
    def supervise(self, wall: float, last_sample_wall: float | None) -> None:
        """Plant and GCS link watch (autopilot.link_supervision), once per loop:
        ``last_sample_wall`` is the wall time of the newest sensor sample (None before the
        first); and the preflight plans that change while the clock is held."""
        if self.links.plant_lost(self.t, wall, last_sample_wall, self.armed):
            self.armed = self.auto = False
            self.nav = None  # stale: arming needs fresh navigation data
        plans = self.formation.plans.news()
        if plans is not None and self.running and self.t == 0.0:  # armed, the clock held
            self.armed = self.auto = False
            self.status(f"Disarmed before the start: {plans}", M.MAV_SEVERITY_CRITICAL)
        contact = self.gcs.last_contact if self.gcs is not None else None
        self.links.watch_gcs(self.t, wall, contact, self.running)

    def _on_waypoint_reached(self, wp: int) -> None:
        seq = self.mission.reached_seq(wp)
        self.log.info("t=%.2f reached waypoint %d (item %d)", self.t, wp, seq)
        if self.gcs is None:
            return
        self.gcs.broadcast(self.gcs.mav.mission_item_reached_encode(seq))
        self.gcs.broadcast(self.telemetry.mission_current())

    # ------------------------------------------------------------------ modes
    @property
    def mode_flags(self) -> int:
        f = _BASE
        if self.armed:
            f |= M.MAV_MODE_FLAG_SAFETY_ARMED
        if self.auto:
            f |= M.MAV_MODE_FLAG_AUTO_ENABLED
        return f

    @property
    def running(self) -> bool:
        return (self.mode_flags & ARMED_AUTO) == ARMED_AUTO

    def after_command(self) -> None:
        """What a control step sends besides the actuator command, once that has left: the own
        along-path position to the neighbours, the telemetry due to the ground stations."""
        self.formation.publish()
        self.telemetry.send_due()

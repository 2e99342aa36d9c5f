"""One vehicle's autopilot process (``python -m autopilot --sysid J``): the wiring around the
laws, and the state only a vehicle has.

- :mod:`autopilot.vehicle`: modes, and the wiring of the vehicle's parts:
  :mod:`autopilot.arming` (the arming checks), :mod:`autopilot.mission` (the mission it holds,
  the upload check, its speed schedule), :mod:`autopilot.control_step` (navigation state ->
  path tracker -> laws -> allocation -> actuator command), :mod:`autopilot.link_supervision`
  (plant and GCS link loss), :mod:`autopilot.client_requests` (what MAVLink clients ask beyond
  arming and starting) and :mod:`autopilot.telemetry_sender` (what it sends its ground
  stations, and when);
- :mod:`autopilot.plausibility`: whether a sensor sample can be the vehicle's state;
- :mod:`autopilot.navigation`: the navigation solution from the plant's sensor messages;
- :mod:`autopilot.ins` (``navigation: ins``): the vehicle's own navigation on its sensors,
  with the position filter :mod:`autopilot.nav_filter` (pure);
- :mod:`autopilot.path`: the path tracker (active segment, formation offset);
  :mod:`autopilot.turn_tracker` the same on a path with turn arcs;
- :mod:`autopilot.current_observer` (the vehicle's estimate of the current) and
  :mod:`autopilot.current_compensation` (integral LOS and that estimate in the control step);
- :mod:`autopilot.mission_plan`: a mission as planners write it, read as the formation flies it;
- :mod:`autopilot.identity`: AUTOPILOT_VERSION and EXTENDED_SYS_STATE, what a GCS asks on connect;
- :mod:`autopilot.neighbours`: the estimate of the neighbours' along-path positions;
- :mod:`autopilot.formation`: the formation link (Zenoh bus, the modem, linkage check);
- :mod:`autopilot.plan_check` (pure), :mod:`autopilot.fleet_plans`: the preflight plan
  handshake, every vehicle flying the same speed schedule;
- :mod:`autopilot.allocation`: control accelerations -> normalized actuator commands;
- :mod:`autopilot.params`, :mod:`autopilot.mission_store`, :mod:`autopilot.gcs_link`,
  :mod:`autopilot.telemetry`: the MAVLink parameter and mission protocols, the ground-station
  link and the telemetry it carries; :mod:`autopilot.failsafe`: link-loss supervision.

The autopilot sees only what a real vehicle has (its sensors, its nominal model, its
parameters, its mission, its neighbours' samples), never the simulator's state. May import:
:mod:`geometry`, :mod:`laws`, :mod:`comms`, :mod:`scenario` (its defaults and the fleet's
link configuration); nothing of plant_sim, gcs_tools or bench.
"""

# The lawnmower survey of scenarios/lawnmower-survey.yaml with low-cost sensors (MEMS AHRS, Water
# Linked DVL A50-class) and the same USBL.
# The report judges it against the plant's truth (truth.tlog, the true_* columns).
name: survey-ins-low-cost
duration: 1550                # s: the whole survey at 1.5 m/s
path:                         # north, east, down (m)
  - [0.0, 0.0, 30.0]
  - [500.0, 0.0, 30.0]
  - [500.0, 150.0, 30.0]
  - [0.0, 150.0, 30.0]
  - [0.0, 300.0, 30.0]
  - [500.0, 300.0, 30.0]
  - [500.0, 450.0, 30.0]
  - [0.0, 450.0, 30.0]
speed: 1.5                    # u_d, m/s
turn_radius: 45.0             # reference arc radius, m: the inner vehicle flies 33 m, the outer 57 m
formation:
  a: 0.5                      # g in (-a, a): on the arcs the vehicles fly (45 +- 12)/45 u_d = 1.1 .. 1.9 m/s
  links: [[1, 2, 4.0], [2, 3, 4.0], [1, 3, 4.0]]
controller:
  guidance: ilos              # integral LOS in both planes (autopilot.ilos)
  sigma_y: 0.5                # m/s; needs current (0.35 at most) + sigma < speed - a = 1.0
  sigma_z: 0.5
vehicles:
  - id: 1
    offset: [0.0, -12.0, 0.0]  # to port
    start: {along: 0.0, cross_track: [5.0, 3.0], u: 1.0}
  - id: 2
    offset: [0.0, 0.0, 0.0]
    start: {along: 0.0, cross_track: [-4.0, -2.0], u: 1.0}
  - id: 3
    offset: [0.0, 12.0, 0.0]   # to starboard
    start: {along: 0.0, cross_track: [3.0, 2.0], u: 1.0}
comms:
  period: 0.5                 # s between broadcasts of each vehicle's along-path position
  loss: {model: bernoulli, p: 0.1}
  seed: 7
ocean:
  gauss_markov:               # plant_sim.ocean: speed, direction (and vertical) as Gauss-Markov processes
    speed: 0.25               # mean horizontal speed, m/s
    speed_sigma: 0.03
    speed_max: 0.35
    direction: 90.0           # towards the east, across the survey legs
    direction_sigma: 10.0
    time_constant: 300.0      # s
    seed: 3
navigation: ins              # the autopilots navigate on their sensors (docs/navigation.md)
seabed: {depth: 70.0}        # m: flat seabed 40 m under the vehicles (inside every preset DVL's bottom lock)
sensors:
  preset: low-cost
  seed: 11
  usbl:
    station: [250.0, 225.0, 2.0]   # the ship's transducer, NED m
    period: 10.0                   # s between fixes

# A check that USBL bounds the navigation error: one vehicle, low-cost sensors, a 3 km line,
# a USBL fix every 10 s, 0.5 % of slant range + 0.5 m (compare scenarios/nav-line-low-cost-dr.yaml).
name: nav-line-low-cost-usbl
duration: 1500                # s: 3 km at 2 m/s
path:
  - [0.0, 0.0, 20.0]
  - [3200.0, 0.0, 20.0]
speed: 2.0
vehicles:
  - id: 1
    start: {along: 0.0, cross_track: [0.0, 0.0], u: 2.0}
navigation: ins
seabed: {depth: 60.0}
sensors:
  preset: low-cost
  seed: 5
  usbl:
    station: [1500.0, 200.0, 2.0]  # a buoy beside the line's middle, NED m
    period: 10.0
    noise_frac: 0.005
    noise_m: 0.5

# A check that USBL bounds the navigation error: one vehicle, low-cost sensors, a 3 km line,
# dead reckoning alone (compare scenarios/nav-line-low-cost-usbl.yaml).
name: nav-line-low-cost-dr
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

# A dead-reckoning check: one vehicle, a 2 km line, a perfect DVL and depth sensor, an AHRS
# whose only error is a 0.3 deg heading bias: the navigation error across the line at 2 km is
# 2000 sin(0.3 deg) = 10.5 m, and the true track is off the line by as much.
name: nav-line-heading-bias
duration: 1000                # s: 2 km at 2 m/s
path:
  - [0.0, 0.0, 20.0]
  - [4000.0, 0.0, 20.0]
speed: 2.0
vehicles:
  - id: 1
    start: {along: 0.0, cross_track: [0.0, 0.0], u: 2.0}
navigation: ins
seabed: {depth: 60}
sensors:
  ahrs: {heading_bias_deg: 0.3}
  dvl: {}
  depth: {}

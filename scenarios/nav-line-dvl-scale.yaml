# A dead-reckoning check: one vehicle, a 2 km line, a DVL whose only error is a 0.5 %
# scale factor: the navigation error along the line at 2 km is 0.005 x 2000 = 10 m.
name: nav-line-dvl-scale
duration: 1005                # s: 2 km at 2 m/s / 1.005 (it believes it goes 2 m/s)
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
  ahrs: {}
  dvl: {scale_error: 0.005}
  depth: {}

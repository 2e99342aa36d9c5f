"""Harnesses: the benchmark (``python -m bench``, ``make bench``), its profile
(``python -m bench.phases``), the in-process closed loop (``python -m bench.inprocess``: the
plant and the autopilots' vehicles in one process, the floor of the SITL's overhead) and the
stand-in autopilot that answers the plant at once (``bench.echo_autopilot``); its parts:
:mod:`bench.procmon` (peak memory and CPU of a process tree), :mod:`bench.scenarios` (the
generated formations of the scale and real-time cases), :mod:`bench.codec` (the plant link
codec's timing), :mod:`bench.pingpong` (``python -m bench.pingpong``: a datagram round trip
between two processes over UDP and over Unix sockets, the plant link's two transports).

The one place that may wire both sides together: it may import every package of the project
(plant_sim, autopilot, gcs_tools, scenario, comms, laws, geometry); nothing imports bench.
"""

"""For MAVProxy: :mod:`~gcs_tools.mavproxy.auv` (loaded as ``gcs_tools.mavproxy_auv``: ``mode
AUTO``), imported by MAVProxy only. Imports no other part of gcs_tools: only
:mod:`comms.flight_modes`.
"""

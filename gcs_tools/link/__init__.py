"""The ground station's MAVLink client: the lowest floor of gcs_tools (imports no other part).

- :mod:`~gcs_tools.link.client` (``VehicleLink``): one vehicle's link, joining the transport
  (:mod:`~gcs_tools.link.transport`: UDP, heartbeats, the receive thread) and the mission,
  parameter and command clients (:mod:`~gcs_tools.link.protocols`);
- :mod:`~gcs_tools.link.tlog`: telemetry logs (MAVProxy / QGroundControl format), written and
  read;
- :mod:`~gcs_tools.link.forward`: the relay to another ground station (``--gcs-out``);
- :mod:`~gcs_tools.link.argtypes`: the command lines' types (vehicle and relay addresses,
  ports, positive numbers).
"""

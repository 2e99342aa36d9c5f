"""MAVProxy's module (``--load-module gcs_tools.mavproxy_auv``): the code is
gcs_tools/mavproxy/auv.py."""

from gcs_tools.mavproxy.auv import init

__all__ = ["init"]  # MAVProxy imports this module and calls its init(mpstate)

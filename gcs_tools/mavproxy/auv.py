"""A MAVProxy module for these vehicles: ``mode AUTO``, ``mode MISSION``, ``mode MANUAL``, and
``auto`` / ``mission`` / ``manual`` typed alone.

Load it in MAVProxy (1.8.75; this project's package must be importable by MAVProxy's Python,
as it is in the project's ``.venv``)::

    mavproxy.py --master udpout:127.0.0.1:14540 --load-module gcs_tools.mavproxy_auv
    # or, at MAVProxy's prompt:
    module load gcs_tools.mavproxy_auv

(MAVProxy's ``module load NAME`` imports ``MAVProxy.modules.mavproxy_NAME``, else ``NAME``
itself: a dotted import path works.)

Why a module: the vehicles declare ``MAV_AUTOPILOT_PX4`` (comms.flight_modes: the identity that
MAVSDK, pymavlink and QGroundControl all set modes for). For PX4, MAVProxy's ``mode`` command
looks names up in pymavlink's ``px4_map``, which has no ``AUTO``, and passes the (base, main,
sub) tuple it finds to ``set_mode``, which cannot pack it: ``mode MISSION`` fails inside MAVProxy
even for a real PX4. An ArduSub identity would give MAVProxy its ``AUTO`` but break MAVSDK, which
has no ArduPilot mode table for a submarine. This module answers those names with the
``MAV_CMD_DO_SET_MODE`` the vehicle takes (PX4 main / sub mode, comms.flight_modes) and hands
every other ``mode`` argument (``mode 4``, other names, no argument) to MAVProxy's own command.

MAVProxy loads ``--load-module`` modules before its standard ones (``mode`` among them), so the
``mode`` command is taken over again on MAVProxy's idle tick whenever another module has
registered it since; unloading the module gives the command back.

Only MAVProxy imports this module (it imports MAVProxy): the project does not need MAVProxy.
"""

from __future__ import annotations

from collections.abc import Callable

from MAVProxy.modules.lib import mp_module
from pymavlink.dialects.v20 import common as mavlink2

from comms.flight_modes import MODE_NAMES, set_mode_params

Command = tuple[Callable[[list[str]], None], str]
MODE_HELP = "mode change (AUTO = MISSION, MANUAL; numbers and other names: MAVProxy's own)"


class AuvModes(mp_module.MPModule):
    """``mode NAME`` for the names of comms.flight_modes.MODE_NAMES; the rest is MAVProxy's."""

    def __init__(self, mpstate: object) -> None:
        super().__init__(mpstate, "auv", "PX4 mission modes of the AUV formation SITL")
        self._fallback: Command | None = None  # the ``mode`` command this module took over
        self._fallback_completion: object = None
        self._take_mode_command()
        for name in MODE_NAMES:
            self.add_command(name.lower(), self._alone(name), f"mode {name}")

    def _take_mode_command(self) -> None:
        current = self.mpstate.command_map.get("mode")
        if current is not None and current[0] == self.cmd_mode:
            return
        self._fallback = current
        self._fallback_completion = self.mpstate.completions.get("mode")
        self.add_command("mode", self.cmd_mode, MODE_HELP, ["(MODE)"])

    def _alone(self, name: str) -> Callable[[list[str]], None]:
        return lambda _args: self.set_mode(name)

    def idle_task(self) -> None:
        self._take_mode_command()  # the standard ``mode`` module may have loaded after us

    def cmd_mode(self, args: list[str]) -> None:
        if len(args) == 1 and args[0].upper() in MODE_NAMES:
            self.set_mode(args[0].upper())
        elif self._fallback is not None:
            self._fallback[0](args)
        else:
            print(f"usage: mode {'|'.join(MODE_NAMES)} (load MAVProxy's mode module for more)")

    def set_mode(self, name: str) -> None:
        """Send the ``MAV_CMD_DO_SET_MODE`` for mode ``name`` to the current target."""
        master = self.master
        if master is None:
            print("mode: no vehicle link")
            return
        base, main, sub = set_mode_params(MODE_NAMES[name])
        master.mav.command_long_send(master.target_system, master.target_component,
                                     mavlink2.MAV_CMD_DO_SET_MODE, 0, base, main, sub,
                                     0, 0, 0, 0)

    def unload(self) -> None:
        for name in MODE_NAMES:
            self.remove_command(name.lower())
        current = self.mpstate.command_map.get("mode")
        if current is not None and current[0] == self.cmd_mode:
            self.remove_command("mode")
            if self._fallback is not None:  # MAVProxy's own ``mode`` again
                self.mpstate.command_map["mode"] = self._fallback
            if self._fallback_completion is not None:
                self.mpstate.completions["mode"] = self._fallback_completion
        super().unload()


def init(mpstate: object) -> AuvModes:
    """MAVProxy's entry point for ``module load gcs_tools.mavproxy_auv``."""
    return AuvModes(mpstate)

"""Line-of-sight guidance (paper Section 3.4.1): the LOS angles (3.16), one function per axis.

``delta`` is the lookahead Delta > 0 (m; the scenario's ``controller.lookahead``, the
parameter ``LOS_DELTA``). The angles are relative to the path frame, each in (-pi/2, pi/2).
"""

from __future__ import annotations

import math


def _check_delta(delta: float) -> None:
    if not delta > 0.0:
        raise ValueError(f"LOS lookahead delta must be positive, got {delta!r}")


def los_pitch(e_z: float, delta: float) -> float:
    """theta_los = atan(e_z / Delta) (3.16): a vehicle below its line (e_z > 0, the
    vertical cross-track error of (3.14)) is told to pitch up."""
    _check_delta(delta)
    return math.atan(e_z / delta)


def los_yaw(e_y: float, delta: float) -> float:
    """psi_los = atan(-e_y / Delta) (3.16): a vehicle to starboard of its line (e_y > 0,
    the horizontal cross-track error of (3.14)) is told to turn to port."""
    _check_delta(delta)
    return math.atan(-e_y / delta)

"""The per-vehicle path tracker: the active segment and the path-relative state of one vehicle.

Path frames, segments and cross-track errors are :mod:`geometry.path` (shared with the plant
and the tools); this module keeps the state only a vehicle has: which segment is active
(it only moves forward) and the vehicle's formation offset (D_x, D_y, D_z). The value a
vehicle publishes to its neighbours is xi = x - D_x (design notes, "Vehicle <-> vehicle";
used by (3.51)).

Limitation: the laws assume zero roll relative to the path frame. For a horizontal segment and a
vehicle with zero roll this holds exactly; on a sloped segment a heading offset from the line
shows up as a small relative roll that the 5-DOF laws ignore.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from autopilot.navigation import NavState
from geometry.path import Path, select_segment
from geometry.rotations import Rot, Vec3, rotation_to_euler
from laws.cross_track import PathRelative


@dataclass(slots=True)
class PathState:
    """Output of :meth:`PathTracker.update` (all in path frame k of the active segment).

    ``reached`` lists the waypoint indices (into ``Path.waypoints``) passed in this update.
    ``theta``, ``psi`` (and ``phi``) are the ZYX Euler angles
    of ``R_pb`` = R_p^T R_nb (body -> path frame k), psi in (-pi, pi].
    """

    k: int
    reached: tuple[int, ...]
    x_p: float
    y_p: float
    z_p: float
    e_y: float
    e_z: float
    x: float
    xi: float
    phi: float
    theta: float
    psi: float
    R_pb: Rot

    def path_rates(self, u: float, v: float, w: float) -> tuple[float, float]:
        """(rate of the reference's path parameter xi, m/s; turn rate of the path frame omega_p,
        rad/s) for body velocity (u, v, w) m/s. On a straight line the reference moves with the
        vehicle's own along-path speed x_dot (3.3a), the first component of R_pb (u, v, w), and
        the frame does not turn."""
        a = self.R_pb[0]
        return a[0] * u + a[1] * v + a[2] * w, 0.0

    def own_speed(self, u_c: float, u_c_dot: float) -> tuple[float, float]:
        """The reference's commanded speed (m/s) and its rate (m/s^2) as this vehicle's: on a
        straight line every vehicle's path is the reference's, so they are the same."""
        return u_c, u_c_dot


class PathTracker:
    """Tracks the active segment of one vehicle and computes its path-relative state.

    ``offset`` = (D_x, D_y, D_z): the vehicle's place in the formation, in the path frame
    (along-track, starboard, down; metres). It may be reassigned (e.g. after PARAM_SET).
    The segment index only moves forward: segment k+1 becomes active when x_p >= L_k; the
    last segment extends beyond its end (and every segment before its start).
    """

    def __init__(self, path: Path, offset: Sequence[float] = (0.0, 0.0, 0.0)) -> None:
        self.path = path
        self.offset = offset  # validated by the setter
        self._k = 0

    @property
    def offset(self) -> Vec3:
        return self._offset

    @offset.setter
    def offset(self, value: Sequence[float]) -> None:
        if len(value) != 3:
            raise ValueError(f"offset must be (D_x, D_y, D_z), got {value!r}")
        dx, dy, dz = (float(c) for c in value)
        if not (math.isfinite(dx) and math.isfinite(dy) and math.isfinite(dz)):
            raise ValueError(f"offset must be finite, got {value!r}")
        self._offset: Vec3 = (dx, dy, dz)

    @property
    def k(self) -> int:
        """Index of the active segment."""
        return self._k

    def reset(self, k: int = 0) -> None:
        """Make segment ``k`` active (mission restart or MISSION_SET_CURRENT)."""
        if not 0 <= k < len(self.path.segments):
            raise ValueError(f"segment index {k} out of range 0..{len(self.path.segments) - 1}")
        self._k = k

    def update(self, pos_ned: Sequence[float], R_nb: Sequence[Sequence[float]]) -> PathState:
        """Path-relative state for NED position ``pos_ned`` and attitude ``R_nb`` (body->NED)."""
        k_old = self._k
        seg, (x_p, y_p, z_p) = select_segment(self.path.segments, k_old, pos_ned)
        k = seg.k
        self._k = k
        reached = () if k == k_old else tuple(range(k_old + 1, k + 1))
        dx, dy, dz = self._offset
        x = seg.s_start + x_p
        r_pb = attitude_in_frame(seg.x_axis, seg.y_axis, seg.z_axis, R_nb)
        phi, theta, psi = rotation_to_euler(r_pb)
        # Positional, in field order (k, reached, x_p, y_p, z_p, e_y, e_z, x, xi, phi, theta,
        # psi, R_pb): keyword arguments cost a dataclass this size more per call.
        return PathState(k, reached, x_p, y_p, z_p, y_p - dy, z_p - dz, x, x - dx,
                         phi, theta, psi, r_pb)


def attitude_in_frame(x_axis: Vec3, y_axis: Vec3, z_axis: Vec3,
                      R_nb: Sequence[Sequence[float]]) -> Rot:
    """R_pb = R_p^T R_nb (body -> path frame) for the path frame with these axes (in NED): row i
    is axis i times R_nb. Written out: a loop over the axes costs more than the arithmetic."""
    r0, r1, r2 = R_nb
    a0, a1, a2 = x_axis
    b0, b1, b2 = y_axis
    c0, c1, c2 = z_axis
    return (
        (a0 * r0[0] + a1 * r1[0] + a2 * r2[0],
         a0 * r0[1] + a1 * r1[1] + a2 * r2[1],
         a0 * r0[2] + a1 * r1[2] + a2 * r2[2]),
        (b0 * r0[0] + b1 * r1[0] + b2 * r2[0],
         b0 * r0[1] + b1 * r1[1] + b2 * r2[1],
         b0 * r0[2] + b1 * r1[2] + b2 * r2[2]),
        (c0 * r0[0] + c1 * r1[0] + c2 * r2[0],
         c0 * r0[1] + c1 * r1[1] + c2 * r2[1],
         c0 * r0[2] + c1 * r1[2] + c2 * r2[2]),
    )


def path_relative(nav: NavState, ps: PathState) -> PathRelative:
    """The state the laws see (laws.cross_track.PathRelative), from the navigation solution
    and the tracker's output for the same sample."""
    # Positional, in field order (e_y, e_z, theta, psi, u, v, w, q, r, u_dot, v_dot, w_dot,
    # theta_ned): keyword arguments cost a dataclass this size more per call.
    return PathRelative(ps.e_y, ps.e_z, ps.theta, ps.psi, nav.u, nav.v, nav.w, nav.q, nav.r,
                        nav.u_dot, nav.v_dot, nav.w_dot, nav.theta)

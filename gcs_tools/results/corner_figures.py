"""Figures of a formation on a path with corners, from the tlog's tracks (.analysis).

The reference point's along-path position at time t is the mean of xi_j = x_j - D_xj over the
vehicles reporting at t. A sample is on a *straight part* when t >= STRAIGHT_AFTER and that
position is more than CORNER_CLEARANCE from every corner (a turn arc, geometry.turn_path, or a
sharp corner's waypoint); it is *in a turn* when within CORNER_CLEARANCE of one. Figures:

- straight: the largest cross-track error norm of any vehicle and the largest along-track
  formation error (spread of xi_j) on the straight parts;
- turns: the largest deviation |d_ij - d_ij*| of a distance between two vehicles from its designed
  value d_ij* = |r_pi - r_pj| (the offsets (D_x, D_y, D_z)), and the smallest ratio d_ij / d_ij*
  (a collision check: below 0.5 two vehicles are closer than half their designed distance), over
  the samples in a turn.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from gcs_tools.results.analysis import Track
from geometry.path import Path
from geometry.turn_path import TurnPath
from scenario.model import Scenario

STRAIGHT_AFTER = 250.0  # s: the first part of a run is the formation's convergence
CORNER_CLEARANCE = 100.0  # m of along-path distance from a corner


def corners(sc: Scenario) -> list[tuple[float, float]]:
    """(start, end) along-path positions of every corner of the scenario's reference path."""
    path = Path(sc.path)
    if sc.turn_radius > 0.0:
        tp = TurnPath(path, sc.turn_radius)
        arcs = tp.corners()
        if arcs:
            return arcs
    return [(s.s_start, s.s_start) for s in path.segments[1:]]


def _common(tracks: Mapping[int, Track]) -> tuple[np.ndarray, list[Track], list[np.ndarray]]:
    """Instants (ms) every vehicle reported, the tracks and each one's sample index there."""
    live = [tr for tr in tracks.values() if len(tr.t)]
    if len(live) < 2:
        return np.zeros(0, dtype=np.int64), live, []
    keys = [np.round(tr.t * 1e3).astype(np.int64) for tr in live]
    common = keys[0]
    for k in keys[1:]:
        common = np.intersect1d(common, k)
    return common, live, [np.searchsorted(k, common) for k in keys]


def corner_figures(tracks: Mapping[int, Track], sc: Scenario) -> dict[str, Any]:
    """The ``straight`` and ``turns`` figures of summary.json (module docstring); {} without a
    corner or with fewer than two vehicles."""
    cs = corners(sc)
    ms, live, idx = _common(tracks)
    if not cs or not len(ms):
        return {}
    t = ms * 1e-3
    xi = np.array([tr.xi[i] for tr, i in zip(live, idx, strict=True)])
    ref = xi.mean(axis=0)
    dist = np.full(len(ms), math.inf)
    for a, b in cs:
        dist = np.minimum(dist, np.maximum(0.0, np.maximum(a - ref, ref - b)))
    straight = (t >= STRAIGHT_AFTER) & (dist > CORNER_CLEARANCE)
    turn = dist <= CORNER_CLEARANCE
    e = np.array([tr.e_norm[i] for tr, i in zip(live, idx, strict=True)])
    spread = xi.max(axis=0) - xi.min(axis=0)
    offsets = {v.id: np.array(v.offset) for v in sc.vehicles}
    dev, ratio = [], []
    for (a, ia), (b, ib) in itertools.combinations(zip(live, idx, strict=True), 2):
        design = float(np.linalg.norm(offsets[a.sysid] - offsets[b.sysid]))
        if design <= 0.0:
            continue
        d = np.linalg.norm(a.pos[ia] - b.pos[ib], axis=1)[turn]
        if len(d):
            dev.append(float(np.max(np.abs(d - design))))
            ratio.append(float(np.min(d / design)))
    return {
        "straight": {
            "after_s": STRAIGHT_AFTER,
            "corner_clearance_m": CORNER_CLEARANCE,
            "samples": int(straight.sum()),
            "max_cross_track_m": float(e[:, straight].max()) if straight.any() else None,
            "max_formation_error_m": float(spread[straight].max()) if straight.any() else None,
        },
        "turns": {
            "corners": len(cs),
            "samples": int(turn.sum()),
            "max_distance_deviation_m": max(dev) if dev else None,
            "min_separation_ratio": min(ratio) if ratio else None,
        },
    }

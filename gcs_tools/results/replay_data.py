"""What the replay page draws, as plain JSON-ready data: the pure core of
:mod:`.replay` (the file) and :mod:`.live` (the live view), which share it.

Everything comes from the analysis of the tlog (:mod:`gcs_tools.results.analysis`: what the GCS
received), decimated to what the eye needs:

- each vehicle's series (:func:`vehicle_series`), taken from its *table*: the columns of
  ``telemetry.csv`` by their names (``t_s``, ``north_m``, ``east_m``, ``down_m``, ``e_y_m``,
  ``e_z_m``, ``xi_m`` and, with realistic navigation, ``true_north_m``, ``true_east_m``,
  ``true_down_m``: then the page draws the true track beside the believed one);
  :func:`track_table` makes that table of an :class:`~gcs_tools.results.analysis.Track` (its truth
  from a ``true_pos`` attribute, (n, 3) NED m, when the analysis has one);
- the formation's along-track error (spread of x_j - D_xj, the paper's (3.8));
- the links per second from the cumulative 1 Hz counters (``lnk_rx``, ``lnk_lost`` and the
  losses by cause, summary.json's ``lost_by_cause``): per vehicle, what it received and lost
  of its neighbours' samples in each second;
- the reference path as flown, with the turn arcs of geometry.turn_path (TURN-1) sampled, and
  each vehicle's own line (the path shifted by its D_y to starboard).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from gcs_tools.results.analysis import LINK_CAUSES, RunLog, Track, formation_spread
from gcs_tools.results.truth import true_positions
from geometry.path import Path, Segment
from geometry.turn_path import Arc, TurnPath
from scenario.model import Scenario

#: Most samples a series keeps (the eye cannot tell more on a page-wide plot).
MAX_SAMPLES = 1500
#: Shortest time step kept, s: 5 Hz draws a vehicle at 2 m/s every 0.4 m (the page
#: interpolates between samples while it plays).
MIN_STEP = 0.2
ARC_STEP = math.radians(3.0)  # angular step of a sampled turn arc
TRUTH = ("true_north_m", "true_east_m", "true_down_m")
_SERIES = {"t": "t_s", "n": "north_m", "e": "east_m", "d": "down_m", "e_y": "e_y_m",
           "e_z": "e_z_m", "xi": "xi_m"}
_DECIMALS = {"t": 2, "n": 2, "e": 2, "d": 2, "e_y": 3, "e_z": 3, "xi": 3}


def _rounded(values: np.ndarray, decimals: int) -> list[float | None]:
    """A JSON list: rounded values, None for NaN and inf."""
    a = np.round(np.asarray(values, dtype=float), decimals)
    return [float(v) if math.isfinite(v) else None for v in a.tolist()]


def decimation(t: np.ndarray, max_samples: int = MAX_SAMPLES,
               min_step: float = MIN_STEP) -> np.ndarray:
    """Indices of the samples kept: the first of every time bin of width
    max(min_step, span / max_samples), and always the last sample (the end of a track)."""
    t = np.asarray(t, dtype=float)
    if len(t) == 0:
        return np.zeros(0, dtype=int)
    step = max(min_step, float(t[-1] - t[0]) / max_samples)
    bins = np.floor((t - t[0]) / step + 1e-9).astype(np.int64)
    keep = np.flatnonzero(np.diff(bins, prepend=bins[0] - 1) != 0)
    if keep[-1] != len(t) - 1:
        keep = np.append(keep, len(t) - 1)
    return keep


def with_truth(run: RunLog, navigation: str) -> RunLog:
    """The run as the replay and the exports draw it: the vehicles' own (believed) tracks, each
    with the plant's position at its instants (``Track.true_pos``) when the run navigated on its
    sensors (``navigation: ins``); with ideal navigation the two are the same: the run as is."""
    if navigation != "ins" or not run.truth:
        return run
    tracks = {j: (dataclasses.replace(tr, true_pos=true_positions(tr, run.truth[j]))
                  if j in run.truth else tr) for j, tr in run.believed.items()}
    return dataclasses.replace(run, tracks=tracks)


def track_table(tr: Track) -> dict[str, np.ndarray]:
    """The per-vehicle table of a track, by telemetry.csv's column names (the ones the
    page uses), with the truth columns when the track carries its true positions."""
    table = {"t_s": tr.t, "north_m": tr.pos[:, 0], "east_m": tr.pos[:, 1],
             "down_m": tr.pos[:, 2], "e_y_m": tr.e_y, "e_z_m": tr.e_z, "xi_m": tr.xi}
    truth = tr.true_pos
    if truth is not None and len(truth) == len(tr.t):
        truth = np.asarray(truth, dtype=float).reshape(-1, 3)
        table.update(zip(TRUTH, truth.T, strict=True))
    for n in ("lnk_rx", "lnk_lost", *LINK_CAUSES.values()):
        if n in tr.link:
            table[n] = tr.link[n]
    return table


def vehicle_series(sysid: int, table: Mapping[str, Sequence[float] | np.ndarray],
                   max_samples: int = MAX_SAMPLES) -> dict[str, Any]:
    """One vehicle's decimated series for the page: ``t``, ``n``, ``e``, ``d`` (what the
    vehicle reports: its believed position), ``e_y``, ``e_z``, ``xi``; with truth columns
    also ``true`` {``n``, ``e``, ``d``} and ``nav_err`` (horizontal |believed - true|, m)."""
    t = np.asarray(table["t_s"], dtype=float)
    keep = decimation(t, max_samples)
    out: dict[str, Any] = {"id": int(sysid)}
    for key, column in _SERIES.items():
        values = np.asarray(table.get(column, np.full(len(t), math.nan)), dtype=float)
        out[key] = _rounded(values[keep], _DECIMALS[key])
    if all(c in table for c in TRUTH):
        true = [np.asarray(table[c], dtype=float) for c in TRUTH]
        if any(np.isfinite(v).any() for v in true):
            out["true"] = {k: _rounded(v[keep], 2) for k, v in zip("ned", true, strict=True)}
            err = np.hypot(np.asarray(table["north_m"], dtype=float) - true[0],
                           np.asarray(table["east_m"], dtype=float) - true[1])
            out["nav_err"] = _rounded(err[keep], 3)
    return out


def link_rates(table: Mapping[str, Sequence[float] | np.ndarray]) -> dict[str, Any]:
    """Per second of simulated time: the samples the vehicle received (``delivered``) and
    lost by cause, from the cumulative counters carried forward to every sample (the
    differences at each change; a counter that goes back, a restarted autopilot, counts
    from zero again)."""
    t = np.asarray(table["t_s"], dtype=float)
    names = {"delivered": "lnk_rx", "lost": "lnk_lost", **LINK_CAUSES}
    present = {k: np.asarray(table[v], dtype=float) for k, v in names.items() if v in table}
    if "delivered" not in present or not np.isfinite(present["delivered"]).any():
        return {}
    sec = np.floor(t + 1e-9).astype(np.int64)
    edges = np.flatnonzero(np.diff(sec, prepend=sec[0] - 1) != 0)  # first sample of each s
    out: dict[str, Any] = {"t": [float(s) for s in sec[edges].tolist()]}
    for key, cum in present.items():
        c = np.nan_to_num(cum[edges], nan=0.0)
        d = np.diff(c, prepend=0.0)
        d = np.where(d < 0, c, d)  # the counter restarted from zero
        out[key] = [int(v) for v in np.round(d).tolist()]
    return out


def _piece_points(piece: Segment | Arc, d_y: float) -> list[tuple[float, float, float]]:
    """Points of one piece of the path, shifted by d_y to starboard (TURN-1 on arcs)."""
    if isinstance(piece, Arc):
        n = max(2, int(math.ceil(piece.angle / ARC_STEP)) + 1)
        pts = []
        for phi in np.linspace(0.0, piece.angle, n):
            chi = piece.chi0 + piece.sign * phi
            ys = (-math.sin(chi), math.cos(chi))  # starboard normal at heading chi
            r = piece.sign * piece.radius - d_y  # the centre lies sign*R to starboard
            pts.append((piece.center[0] - r * ys[0], piece.center[1] - r * ys[1], piece.depth))
        return pts
    y = piece.y_axis
    return [(p[0] + d_y * y[0], p[1] + d_y * y[1], p[2] + d_y * y[2])
            for p in (piece.start, piece.end)]


def path_points(sc: Scenario, d_y: float = 0.0) -> dict[str, list[float]]:
    """The reference path (d_y = 0) or a vehicle's own line as flown: ``n``, ``e``, ``d``;
    the arcs sampled every ARC_STEP on a turn scenario, sharp corners otherwise."""
    path = Path(sc.path)
    pieces = TurnPath(path, sc.turn_radius).pieces if sc.turn_radius > 0 else path.segments
    pts: list[tuple[float, float, float]] = []
    for piece in pieces:
        for p in _piece_points(piece, d_y):
            if not pts or math.dist(pts[-1], p) > 1e-6:
                pts.append(p)
    return {k: _rounded(np.array([p[i] for p in pts]), 2) for i, k in enumerate("ned")}


def replay_data(run: RunLog, sc: Scenario, tables: Mapping[int, Mapping[str, Any]]
                | None = None, max_samples: int = MAX_SAMPLES) -> dict[str, Any]:
    """Everything the page draws (``tables``: each vehicle's table; default
    :func:`track_table` of the run's tracks)."""
    tables = tables if tables is not None else {j: track_table(tr)
                                                for j, tr in run.tracks.items()}
    vehicles, links = [], {}
    for j, table in tables.items():
        if len(table["t_s"]) == 0:
            continue
        vehicles.append(vehicle_series(j, table, max_samples))
        rates = link_rates(table)
        if rates:
            links[str(j)] = rates
    ts, spread = formation_spread(run.tracks)
    keep = decimation(ts, max_samples)
    lines = {str(v.id): path_points(sc, v.offset[1]) for v in sc.vehicles}
    return {
        "scenario": sc.name,
        "duration": sc.duration,
        "u_d": sc.speed,
        "path": path_points(sc),
        "lines": lines,
        "edges": [[int(a), int(b)] for a, b, _ in sc.formation.links],
        "offsets": [list(v.offset) for v in sc.vehicles],
        "vehicles": vehicles,
        "formation": {"t": _rounded(ts[keep], 2), "spread": _rounded(spread[keep], 3)},
        "links": links,
        "texts": [[round(t, 1), s, sev, txt] for t, s, sev, txt in statustexts(run)][-200:],
    }


def statustexts(run: RunLog) -> list[tuple[float, int, int, str]]:
    """The run's STATUSTEXTs as (simulated s, sysid, severity, text): the tlog stamps them
    with the wall time of their reception, mapped to simulated time through the sender's
    own telemetry (any vehicle's if it sent none; 0 before the clock started)."""
    def clock(tr: Track) -> tuple[np.ndarray, np.ndarray]:
        return np.maximum.accumulate(tr.wall), tr.t

    tracks = [tr for tr in run.tracks.values() if len(tr.t)]
    if not tracks:
        return [(0.0, int(s), int(sev), str(txt)) for _, s, sev, txt in run.statustexts]
    longest = max(tracks, key=lambda tr: len(tr.t))
    out = []
    for wall, sysid, severity, text in run.statustexts:
        tr = run.tracks.get(sysid)
        wall_s, t = clock(tr if tr is not None and len(tr.t) else longest)
        out.append((float(np.interp(wall, wall_s, t)), int(sysid), int(severity), str(text)))
    return out

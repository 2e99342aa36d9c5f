"""Figures of a run computed from its tlog alone (what the GCS received), never from
the processes' internal variables.

The cross-track error of vehicle j is measured from its ``LOCAL_POSITION_NED`` against its
own line (the scenario's path offset by (D_y, D_z), design notes "Path frame"), with the
segment chosen as the autopilot's tracker does (:func:`geometry.path.cross_track_errors`);
its along-path position x_j likewise. The along-track formation error at time t is the
spread max_j - min_j of xi_j = x_j - D_xj over the vehicles reporting at t: zero exactly when
x_j - x_i = D_xj - D_xi for every pair, the paper's goal (3.8).

The other streams are joined to each position sample by (sysid, ``time_boot_ms``):
``ATTITUDE`` and the formation ``NAMED_VALUE_FLOAT`` values (``u_c``, ``form_err``, ...)
share the 10 Hz grid of simulated time; the 1 Hz link statistics (``lnk_*``) are carried
forward to every sample until the next one. Missing values are NaN.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from os import PathLike

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from gcs_tools.link.tlog import read_tlog_fields
from gcs_tools.results.truth import TRUTH_FILE, read_truth
from geometry.path import CrossTrackError, Path, cross_track_errors
from geometry.turn_path import TurnPath, locate_series, segment_of
from scenario.model import Scenario

M = mavlink
#: NAMED_VALUE_FLOAT names of the formation state (autopilot/telemetry.py), 10 Hz.
FORMATION_VALUES = ("u_c", "x_along", "xi", "e_y", "e_z", "form_err")
#: NAMED_VALUE_FLOAT names of integral LOS (autopilot.current_compensation), 10 Hz, when on:
#: the vehicle's current estimate (NED m/s) and its integral terms sigma y_int, sigma z_int (m).
CURRENT_VALUES = ("cur_n", "cur_e", "cur_d", "ilos_y", "ilos_z")
#: NAMED_VALUE_FLOAT names of the link statistics, 1 Hz (cumulative counts but lnk_age).
LINK_VALUES = ("lnk_sent", "lnk_rx", "lnk_lost", "lnk_late", "lnk_age", "lnk_nbrs",
               "lnk_snr", "lnk_col", "lnk_hd", "lnk_blk", "lnk_oor")
#: summary.json's link losses by cause <- their NAMED_VALUE_FLOAT.
LINK_CAUSES = {"snr": "lnk_snr", "collision": "lnk_col", "half_duplex": "lnk_hd",
               "blackout": "lnk_blk", "out_of_range": "lnk_oor"}
CROSS_TRACK_SETTLED = 1.0  # m: "on the line" for the settle time of each vehicle (report, plots)
CROSS_TRACK_SETTLED_FINE = 0.5  # m: the second, finer settle threshold (summary.json's 0.5m)
FORMATION_SETTLED = 0.5  # m: "in formation" for the settle time of the along-track error
_FIELDS = {  # what the report reads of each message (gcs_tools.link.tlog.read_tlog_fields)
    M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: ("time_boot_ms", "x", "y", "z", "vx", "vy", "vz"),
    M.MAVLINK_MSG_ID_ATTITUDE: ("time_boot_ms", "roll", "pitch", "yaw"),
    M.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT: ("time_boot_ms", "name", "value"),
    M.MAVLINK_MSG_ID_STATUSTEXT: ("severity", "text"),
}
_EMPTY = np.zeros(0)


def _empty3() -> np.ndarray:
    return np.zeros((0, 3))


@dataclass
class Track:
    """One vehicle's telemetry, one entry per ``LOCAL_POSITION_NED`` sample (sorted by t)."""

    sysid: int
    t: np.ndarray  # simulated s
    pos: np.ndarray  # (n, 3) NED m
    vel: np.ndarray  # (n, 3) NED m/s
    e_y: np.ndarray  # cross-track errors (3.14) against the vehicle's own line, m
    e_z: np.ndarray
    x: np.ndarray  # along-path position on the formation reference path, m
    xi: np.ndarray  # x - D_x, m
    k: np.ndarray = field(default_factory=lambda: _EMPTY.astype(int))  # path segment
    v_path: np.ndarray = field(default_factory=lambda: _EMPTY)  # velocity along segment k
    att: np.ndarray = field(default_factory=_empty3)  # (n, 3) roll, pitch, yaw rad
    reported: dict[str, np.ndarray] = field(default_factory=dict)  # FORMATION_VALUES
    link: dict[str, np.ndarray] = field(default_factory=dict)  # LINK_VALUES, carried forward
    wall: np.ndarray = field(default_factory=lambda: _EMPTY)  # wall s when received
    true_pos: np.ndarray | None = None
    """(n, 3) NED m: the plant's position at each of the track's instants, on the believed
    tracks of a run that navigated on its sensors (gcs_tools.results.replay_data.with_truth)."""

    @property
    def e_norm(self) -> np.ndarray:
        return np.hypot(self.e_y, self.e_z)

    @property
    def speed(self) -> np.ndarray:
        """Speed over ground |v|, m/s."""
        return np.linalg.norm(self.vel, axis=1) if len(self.vel) else _EMPTY

    def at(self, t: float) -> int:
        """Index of the last sample at or before ``t``."""
        i = int(np.searchsorted(self.t, t + 1e-9)) - 1
        return max(0, min(i, len(self.t) - 1))

    def settle_time(self, threshold: float) -> float:
        """First time after which |(e_y, e_z)| stays below ``threshold`` (inf if never)."""
        return settle_time(self.t, self.e_norm, threshold)


@dataclass
class RunLog:
    """Everything the figures need from one tlog."""

    tracks: dict[int, Track]
    statustexts: list[tuple[float, int, int, str]]  # (wall s, sysid, severity, text)
    wall_span: tuple[float, float]  # first and last record of the tlog, wall s
    believed: dict[int, Track] = field(default_factory=dict)  # what the vehicles reported
    truth: dict[int, Track] = field(default_factory=dict)  # the plant's (gcs_tools.results.truth)
    """The headline ``tracks`` are the believed ones with ``navigation: ideal`` (the paper's
    assumption: they are the truth), the true ones with ``ins``; ``truth`` is empty without
    a truth file."""

    def sim_wall_span(self) -> tuple[float, float, float, float] | None:
        """(t0, t1, wall0, wall1) of the simulated part (t > 0) of every track, or None.

        wall0, wall1: the earliest reception of the first and of the last instant (any
        vehicle's): an autopilot running faster than real time holds telemetry up to
        autopilot.gcs_link.TELEMETRY_HOLD before sending it, so a later reception of the same
        instant says less about when it was simulated."""
        ts = [(tr.t[tr.t > 0], tr.wall[tr.t > 0]) for tr in self.tracks.values()]
        t = np.concatenate([a for a, _ in ts]) if ts else _EMPTY
        if len(t) < 2:
            return None
        wall = np.concatenate([w for _, w in ts])
        t0, t1 = float(t.min()), float(t.max())
        return t0, t1, float(wall[t == t0].min()), float(wall[t == t1].min())


def settle_time(t: np.ndarray, values: np.ndarray, threshold: float) -> float:
    """First time after which ``values`` stay below ``threshold`` (inf if they end above it
    or there is no sample; t[0] if they never reach it)."""
    above = np.nonzero(~(values < threshold))[0]  # NaN counts as not settled
    if len(t) == 0:
        return math.inf
    if len(above) == 0:
        return float(t[0])
    last = above[-1]
    return float(t[last + 1]) if last + 1 < len(t) else math.inf


# ---- reading ----------------------------------------------------------------------------


@dataclass
class _Raw:
    """Per-vehicle samples keyed by time_boot_ms while the tlog is read."""

    pos: dict[int, tuple[float, ...]] = field(default_factory=dict)  # ms -> (wall, x..vz)
    att: dict[int, tuple[float, float, float]] = field(default_factory=dict)
    named: dict[str, dict[int, float]] = field(default_factory=dict)


def _read(tlog: str) -> tuple[dict[int, _Raw], list[tuple[float, int, int, str]], tuple]:
    raw: dict[int, _Raw] = {}
    texts: list[tuple[float, int, int, str]] = []
    first = last = math.nan
    for wall, sysid, _compid, mid, v in read_tlog_fields(tlog, _FIELDS):
        if math.isnan(first):
            first = wall
        last = wall
        if mid == M.MAVLINK_MSG_ID_STATUSTEXT:
            texts.append((wall, sysid, v[0], v[1]))
            continue
        r = raw.get(sysid)
        if r is None:  # (not setdefault: that would build a _Raw for every record)
            r = raw[sysid] = _Raw()
        if mid == M.MAVLINK_MSG_ID_LOCAL_POSITION_NED:
            # Held at t=0 the streams repeat the initial state: one sample per instant.
            r.pos[v[0]] = (wall, *v[1:])
        elif mid == M.MAVLINK_MSG_ID_ATTITUDE:
            r.att[v[0]] = v[1:]
        else:
            named = r.named.get(v[1])
            if named is None:
                named = r.named[v[1]] = {}
            named[v[0]] = v[2]
    return raw, texts, (first, last)


def _aligned(ms: np.ndarray, values: Mapping[int, float]) -> np.ndarray:
    return np.array([values.get(int(k), math.nan) for k in ms], dtype=float)


def _carried(ms: np.ndarray, values: Mapping[int, float]) -> np.ndarray:
    """The latest value at or before each instant (NaN before the first)."""
    if not values:
        return np.full(len(ms), math.nan)
    keys = np.array(sorted(values))
    vals = np.array([values[k] for k in keys], dtype=float)
    idx = np.searchsorted(keys, ms, side="right") - 1
    out = np.where(idx >= 0, vals[np.maximum(idx, 0)], math.nan)
    return out.astype(float)


def _track(sysid: int, r: _Raw, path: Path | TurnPath, offset: Sequence[float]) -> Track:
    ms = np.array(sorted(r.pos), dtype=np.int64)
    rows = np.array([r.pos[int(k)] for k in ms], dtype=float).reshape(-1, 7)
    pos, vel = rows[:, 1:4], rows[:, 4:7]
    if isinstance(path, TurnPath):  # turn arcs: the vehicle's own parallel curve
        locs = locate_series(path, pos)
        errs = [CrossTrackError(lc.y_p - offset[1], lc.z_p - offset[2], lc.x,
                                segment_of(path, lc)) for lc in locs]
        tangents = np.array([lc.x_axis for lc in locs], dtype=float).reshape(-1, 3)
    else:
        errs = cross_track_errors(path, offset, pos)
        axes = np.array([s.x_axis for s in path.segments], dtype=float)
        tangents = axes[np.array([e.k for e in errs], dtype=int)] if errs else _empty3()
    k = np.array([e.k for e in errs], dtype=int)
    x = np.array([e.x for e in errs], dtype=float)
    att = np.array([r.att.get(int(m), (math.nan,) * 3) for m in ms], dtype=float).reshape(-1, 3)
    return Track(
        sysid=sysid, t=ms * 1e-3, pos=pos, vel=vel,
        e_y=np.array([e.e_y for e in errs], dtype=float),
        e_z=np.array([e.e_z for e in errs], dtype=float),
        x=x, xi=x - offset[0], k=k,
        v_path=np.einsum("ij,ij->i", vel, tangents) if len(k) else _EMPTY,
        att=att,
        reported={n: _aligned(ms, r.named.get(n, {}))
                  for n in (*FORMATION_VALUES, *CURRENT_VALUES)},
        link={n: _carried(ms, r.named.get(n, {})) for n in LINK_VALUES},
        wall=rows[:, 0],
    )  # fmt: skip


# The live view (gcs_tools.results.live) fills the same samples as the GCS receives them.
RawSamples = _Raw
track_of = _track


def reference_path(sc: Scenario) -> Path | TurnPath:
    """The formation's reference path as the vehicles fly it (with its turn arcs, if any)."""
    path: Path | TurnPath = Path(sc.path)
    return TurnPath(path, sc.turn_radius) if sc.turn_radius > 0.0 else path


def load_run(tlog: str, sc: Scenario, truth: str | None = None) -> RunLog:
    """Read a tlog once: every scenario vehicle's track (empty if it sent nothing); with a
    ``truth`` file (plant_sim.truth) also the true tracks (:class:`RunLog`)."""
    raw, texts, span = _read(str(tlog))
    path = reference_path(sc)
    tracks = {v.id: _track(v.id, raw.get(v.id, _Raw()), path, v.offset) for v in sc.vehicles}
    rows = read_truth(truth) if truth is not None else {}
    if not rows:
        return RunLog(tracks, texts, span, believed=tracks)
    true = {v.id: _track(v.id, _true_raw(raw.get(v.id, _Raw()), rows.get(v.id, {})), path,
                         v.offset) for v in sc.vehicles}
    return RunLog(true if sc.navigation == "ins" else tracks, texts, span, believed=tracks,
                  truth=true)


def _true_raw(r: _Raw, truth: Mapping[int, tuple[float, ...]]) -> _Raw:
    """The vehicle's samples with the true position and velocity at its instants (its other
    streams as it reported them)."""
    pos = {ms: (row[0], *truth[ms]) for ms, row in r.pos.items() if ms in truth}
    return _Raw(pos, r.att, r.named)


def load_run_folder(run_dir: str | PathLike[str], sc: Scenario) -> RunLog:
    """:func:`load_run` of a run folder: its telemetry.tlog and, if there is one, its truth."""
    folder = os.fspath(run_dir)
    return load_run(os.path.join(folder, "telemetry.tlog"), sc,
                    truth=os.path.join(folder, TRUTH_FILE))


def load_tracks(tlog: str, sc: Scenario) -> dict[int, Track]:
    """Every vehicle's track, deduplicated and sorted by simulated time."""
    return load_run(tlog, sc).tracks


# ---- formation --------------------------------------------------------------------------


def common_times(tracks: dict[int, Track]) -> np.ndarray:
    sets = [set(np.round(tr.t, 3)) for tr in tracks.values()]
    return np.array(sorted(set.intersection(*sets))) if sets else np.array([])


def formation_error(tracks: dict[int, Track]) -> tuple[np.ndarray, np.ndarray]:
    """(t, spread of x_j - D_xj) at the instants every vehicle reported."""
    ts = common_times(tracks)
    spread = []
    for t in ts:
        xi = [tr.xi[tr.at(t)] for tr in tracks.values()]
        spread.append(max(xi) - min(xi))
    return ts, np.array(spread)


def formation_spread(tracks: Mapping[int, Track]) -> tuple[np.ndarray, np.ndarray]:
    """(t, spread of xi_j) over the vehicles still reporting: an instant counts the vehicles
    whose track covers it (so a lost vehicle leaves the formation when its telemetry ends)
    and is skipped if one of them lacks that sample (a lost datagram) or fewer than two
    remain."""
    live = [tr for tr in tracks.values() if len(tr.t)]
    if len(live) < 2:
        return _EMPTY, _EMPTY
    by_ms = [dict(zip(np.round(tr.t * 1e3).astype(np.int64).tolist(), tr.xi.tolist(),
                      strict=True)) for tr in live]  # fmt: skip
    ends = [(int(round(tr.t[0] * 1e3)), int(round(tr.t[-1] * 1e3))) for tr in live]
    ts, spread = [], []
    for ms in sorted(set().union(*by_ms)):
        covering = [d for d, (a, b) in zip(by_ms, ends, strict=True) if a <= ms <= b]
        if len(covering) < 2 or any(ms not in d for d in covering):
            continue
        xi = [d[ms] for d in covering]
        ts.append(ms * 1e-3)
        spread.append(max(xi) - min(xi))
    return np.array(ts, dtype=float), np.array(spread, dtype=float)


def along_speed(track: Track, t0: float, t1: float) -> float:
    """Mean along-path speed of one vehicle over [t0, t1] (difference of x over time)."""
    i0, i1 = track.at(t0), track.at(t1)
    dt = track.t[i1] - track.t[i0]
    return float((track.x[i1] - track.x[i0]) / dt) if dt > 0 else math.nan


def formation_speed(tracks: dict[int, Track], t0: float, t1: float) -> float:
    """Mean along-path speed of the formation (mean over vehicles) over [t0, t1]."""
    return float(np.mean([along_speed(tr, t0, t1) for tr in tracks.values()]))

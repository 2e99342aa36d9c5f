"""The run's truth (plant_sim.truth's ``truth.tlog``) and the navigation figures against it.

The plant writes every vehicle's true position and velocity at 10 Hz, as LOCAL_POSITION_NED
from system 200 with the vehicle's id as component id; the vehicles' own LOCAL_POSITION_NED
(telemetry.tlog) is their belief. The two are joined by (vehicle, time_boot_ms).

Navigation error = estimate - truth (NED, m). Per vehicle (summary.json ``navigation``):
``final_error_m`` and ``max_error_m`` (3-D norm), ``drift_percent_dt`` (final horizontal error
in % of the horizontal distance travelled, the usual figure of dead-reckoning drift), and the
final error along and across the vehicle's own line (``final_along_track_error_m``,
``final_cross_track_error_m``: the believed minus the true x and e_y of (3.14)).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from gcs_tools.link.tlog import read_tlog_fields

TRUTH_FILE = "truth.tlog"
PLANT_SYSID = 200
_TRUE_STATE = ("time_boot_ms", "x", "y", "z", "vx", "vy", "vz")
TruthRows = dict[int, dict[int, tuple[float, float, float, float, float, float]]]


def read_truth(path: Path | str) -> TruthRows:
    """vehicle id -> time_boot_ms -> (n, e, d, vn, ve, vd) of a truth tlog ({} if absent)."""
    path = Path(path)
    out: TruthRows = {}
    if not path.is_file():
        return out
    fields = {mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED: _TRUE_STATE}
    for _, sysid, compid, _, (ms, *state) in read_tlog_fields(path, fields):
        if sysid == PLANT_SYSID:
            out.setdefault(compid, {})[ms] = tuple(state)
    return out


def _num(v: float) -> float | None:
    return float(f"{v:.6g}") if math.isfinite(v) else None


def nav_errors(believed: Any, true: Any) -> np.ndarray:
    """(n, 3) estimate - truth at the believed track's instants (NaN where no truth)."""
    out = np.full((len(believed.t), 3), math.nan)
    if not len(true.t):
        return out
    idx = np.searchsorted(true.t, believed.t)
    idx = np.minimum(idx, len(true.t) - 1)
    hit = np.abs(true.t[idx] - believed.t) < 5e-4
    out[hit] = believed.pos[hit] - true.pos[idx[hit]]
    return out


def true_positions(believed: Any, true: Any) -> np.ndarray:
    """(n, 3) true position at the believed track's instants (NaN where no truth)."""
    return believed.pos - nav_errors(believed, true)


def navigation_summary(believed: Any, true: Any) -> dict[str, Any]:
    """summary.json ``navigation`` of one vehicle (module docstring)."""
    if not len(true.t) or not len(believed.t):
        return {}
    err = nav_errors(believed, true)
    ok = np.isfinite(err[:, 0])
    if not ok.any():
        return {}
    norm = np.linalg.norm(err[ok], axis=1)
    last = err[ok][-1]
    steps = np.diff(true.pos[:, :2], axis=0)
    travelled = float(np.sum(np.hypot(steps[:, 0], steps[:, 1])))
    horiz = math.hypot(last[0], last[1])
    # The errors in the path frame: believed minus true along-path x and cross-track e_y.
    i_true = np.searchsorted(true.t, believed.t[ok][-1])
    i_true = min(int(i_true), len(true.t) - 1)
    return {
        "final_error_m": _num(float(norm[-1])),
        "max_error_m": _num(float(np.max(norm))),
        "drift_percent_dt": _num(100.0 * horiz / travelled) if travelled > 0 else None,
        "final_horizontal_error_m": _num(horiz),
        "final_along_track_error_m": _num(float(believed.x[ok][-1] - true.x[i_true])),
        "final_cross_track_error_m": _num(float(believed.e_y[ok][-1] - true.e_y[i_true])),
        "distance_travelled_m": _num(travelled),
    }


TRUTH_COLUMNS = ("true_north_m", "true_east_m", "true_down_m", "nav_err_n_m", "nav_err_e_m",
                 "nav_err_d_m")
"""telemetry.csv's truth columns (after ``wall_s``): the plant's position at the row's instant
and the navigation error, estimate - truth; empty without a truth file."""


def truth_columns(believed: Any, true: Any | None) -> list[np.ndarray]:
    """The TRUTH_COLUMNS of one vehicle's rows (NaN without a truth)."""
    if true is None:
        nan = np.full(len(believed.t), math.nan)
        return [nan] * len(TRUTH_COLUMNS)
    err = nav_errors(believed, true)
    pos = believed.pos - err
    return [pos[:, 0], pos[:, 1], pos[:, 2], err[:, 0], err[:, 1], err[:, 2]]


def add_navigation(summary: dict[str, Any], run: Any, navigation: str,
                   formation: dict[str, Any]) -> None:
    """Each vehicle's ``navigation`` figures into ``summary``; with ``ins`` (the headline
    figures are the true ones then) the believed ones beside them: per vehicle ``believed``
    {final_cross_track_m, max_cross_track_m}, and the formation's ``believed`` (``formation``:
    the formation summary of the believed tracks)."""
    summary["navigation"] = navigation
    for j, believed in run.believed.items():
        v = summary["vehicles"].get(str(j))
        if v is None or j not in run.truth:
            continue
        v["navigation"] = navigation_summary(believed, run.truth[j])
        if navigation == "ins" and len(believed.t):
            e = believed.e_norm
            v["believed"] = {"final_cross_track_m": _num(float(e[-1])),
                             "max_cross_track_m": _num(float(np.max(e)))}
    if navigation == "ins" and run.truth:
        summary["formation"]["believed"] = {k: formation.get(k) for k in (
            "initial_error_m", "max_error_m", "final_error_m", "settle_time_s")}


def navigation_lines(summary: dict[str, Any]) -> list[str]:
    """The text summary's navigation lines (``navigation: ins`` only: with ideal the figures
    read as they always did)."""
    if summary.get("navigation") != "ins":
        return []
    parts = []
    for j, v in summary["vehicles"].items():
        nav = v.get("navigation") or {}
        if nav.get("final_error_m") is not None:
            parts.append(f"{j} {nav['final_error_m']:.2f} / {nav['max_error_m']:.2f} m")
    return ["  navigation: ins (the figures above are the true ones); navigation error "
            "final / max: " + (", ".join(parts) if parts else "no truth")]

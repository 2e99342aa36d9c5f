"""The run report: ``telemetry.csv``, ``summary.json``, PNG plots and a text summary, all
computed from the run's ``telemetry.tlog`` and its resolved ``scenario.yaml`` (what the GCS
received; no process's internal variables).

``python -m gcs_tools.report RUN_DIR`` rebuilds the report of a run folder;
``python -m gcs_tools.report --tlog mav.tlog --scenario S.yaml --out DIR`` makes one from
any tlog, e.g. the one MAVProxy or QGroundControl recorded.

Figures (``summary.json``; times are simulated seconds since the mission started, null
means "never", e.g. an error that had not settled by the end of the run):

- per vehicle: final and maximum cross-track error norm |(e_y, e_z)| of (3.14) against its
  own line; the time after which the norm stays below ``CROSS_TRACK_SETTLED`` (1 m), and
  below ``CROSS_TRACK_SETTLED_FINE`` (0.5 m); the
  final along-path speed (mean of dx_j/dt over the last ``FINAL_WINDOW`` s) and its error
  from u_d, the paper's goal (3.9); its last link statistics;
- formation: the along-track formation error (spread of x_j - D_xj, the paper's goal
  (3.8)) at the start, its maximum, final value and the time after which it stays below
  ``FORMATION_SETTLED`` (0.5 m); the final formation speed (mean over vehicles) and its
  error from u_d;
- on a path with corners (.corner_figures): ``straight`` (largest cross-track and formation
  error more than 100 m from a corner after 250 s) and ``turns`` (largest deviation of an
  inter-vehicle distance from its designed value and smallest ratio of the two, near a corner);
- with integral LOS: each vehicle's last current estimate (``final_current_estimate_ned_m_s``)
  and the time after which |(e_y, e_z)| stays below 0.5 m (``cross_track_settle_time_0.5m_s``);
- link statistics summed over the vehicles; wall-clock span of the recording, of the
  simulated part, and the real-time factor (simulated s per wall s) from the tlog's stamps.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from comms.config import ConfigError
from gcs_tools.results.analysis import (
    CROSS_TRACK_SETTLED,
    CROSS_TRACK_SETTLED_FINE,
    CURRENT_VALUES,
    FORMATION_SETTLED,
    LINK_CAUSES,
    LINK_VALUES,
    RunLog,
    along_speed,
    formation_spread,
    load_run,
    settle_time,
)
from gcs_tools.results.corner_figures import corner_figures
from gcs_tools.results.safety_report import format_safety, safety_status, safety_summary
from gcs_tools.results.truth import (
    TRUTH_COLUMNS,
    TRUTH_FILE,
    add_navigation,
    navigation_lines,
    truth_columns,
)
from scenario.loader import load_scenario
from scenario.model import Scenario

FINAL_WINDOW = 10.0  # s of simulated time over which the final speeds are averaged

CSV_COLUMNS = (
    "t_s", "sysid", "north_m", "east_m", "down_m", "vn_m_s", "ve_m_s", "vd_m_s", "speed_m_s",
    "v_path_m_s", "roll_rad", "pitch_rad", "yaw_rad", "segment", "x_along_m", "xi_m",
    "e_y_m", "e_z_m", "e_norm_m", "u_c_m_s", "form_err_m", "formation_spread_m",
    *LINK_VALUES, "cur_n_m_s", "cur_e_m_s", "cur_d_m_s", "ilos_y_m", "ilos_z_m", "wall_s",
)  # fmt: skip
"""``wall_s``: wall-clock time the sample was received, s since the Unix epoch (the tlog's
stamps are simulated time: gcs_tools.link.tlog)."""


def _num(value: float, decimals: int | None = None) -> float | None:
    """A JSON number: 6 significant digits, or ``decimals`` decimals (times, counts);
    None for NaN and inf (JSON has neither)."""
    v = float(value)
    if not math.isfinite(v):
        return None
    return round(v, decimals) if decimals is not None else float(f"{v:.6g}")


# ---- summary ----------------------------------------------------------------------------


def _last_finite(values: np.ndarray) -> float:
    finite = values[np.isfinite(values)]
    return float(finite[-1]) if len(finite) else math.nan


def _vehicle_summary(tr: Any, u_d: float) -> dict[str, Any]:
    if len(tr.t) == 0:
        return {"samples": 0}
    e = tr.e_norm
    t_end = float(tr.t[-1])
    speed = along_speed(tr, t_end - FINAL_WINDOW, t_end)
    return {
        "samples": len(tr.t),
        "last_time_s": _num(t_end, 3),
        "final_cross_track_m": _num(e[-1]),
        "final_e_y_m": _num(tr.e_y[-1]),
        "final_e_z_m": _num(tr.e_z[-1]),
        "max_cross_track_m": _num(np.max(e)),
        "cross_track_settle_time_s": _num(settle_time(tr.t, e, CROSS_TRACK_SETTLED), 3),
        "cross_track_settle_time_0.5m_s": _num(settle_time(tr.t, e, CROSS_TRACK_SETTLED_FINE), 3),
        "final_speed_m_s": _num(speed),
        "final_speed_error_m_s": _num(speed - u_d),
        "final_depth_m": _num(tr.pos[-1, 2]),
        "link": {n: _num(_last_finite(tr.link[n]), 3) for n in LINK_VALUES if n in tr.link},
        **_current_estimate(tr),
    }


def _current_estimate(tr: Any) -> dict[str, Any]:
    """The vehicle's last current estimate (integral LOS only; else nothing)."""
    est = [_last_finite(tr.reported[n]) for n in ("cur_n", "cur_e", "cur_d")]
    if not any(math.isfinite(v) for v in est):
        return {}
    return {"final_current_estimate_ned_m_s": [_num(v) for v in est]}


def _formation_summary(run: RunLog, u_d: float) -> dict[str, Any]:
    ts, spread = formation_spread(run.tracks)
    if len(ts) == 0:
        return {"vehicles": len(run.tracks), "samples": 0}
    t_end = float(ts[-1])
    # The vehicles in the formation at its last instant (a lost one's track ended before).
    live = [tr for tr in run.tracks.values()
            if len(tr.t) and tr.t[0] <= t_end + 1e-6 and tr.t[-1] >= t_end - 1e-6]
    speed = float(np.mean([along_speed(tr, t_end - FINAL_WINDOW, t_end) for tr in live]))
    return {
        "vehicles": len(live),
        "samples": len(ts),
        "initial_error_m": _num(spread[0]),
        "max_error_m": _num(np.max(spread)),
        "final_error_m": _num(spread[-1]),
        "settle_time_s": _num(settle_time(ts, spread, FORMATION_SETTLED), 3),
        "final_speed_m_s": _num(speed),
        "final_speed_error_m_s": _num(speed - u_d),
    }


def _link_summary(run: RunLog) -> dict[str, Any]:
    last = {n: [_last_finite(tr.link[n]) for tr in run.tracks.values() if n in tr.link]
            for n in LINK_VALUES}  # fmt: skip
    totals = {n: float(np.nansum(v)) if any(math.isfinite(x) for x in v) else math.nan
              for n, v in last.items() if n != "lnk_age"}  # fmt: skip
    ages = [a for a in last["lnk_age"] if math.isfinite(a) and a >= 0]
    rx, lost = totals.get("lnk_rx", math.nan), totals.get("lnk_lost", math.nan)
    ratio = lost / (rx + lost) if rx + lost > 0 else math.nan
    return {
        "sent": _num(totals.get("lnk_sent", math.nan), 0),
        "delivered": _num(rx, 0),
        "lost": _num(lost, 0),
        "late": _num(totals.get("lnk_late", math.nan), 0),
        "loss_ratio": _num(ratio),
        "max_newest_sample_age_s": _num(max(ages), 3) if ages else None,
        "lost_by_cause": {cause: _num(totals.get(name, math.nan), 0)
                          for cause, name in LINK_CAUSES.items()},
    }


def summarize(run: RunLog, sc: Scenario, status: str = "completed",
              runner: dict[str, Any] | None = None) -> dict[str, Any]:
    """summary.json of a run (see the module docstring for every figure)."""
    ends = [float(tr.t[-1]) for tr in run.tracks.values() if len(tr.t)]
    span = run.sim_wall_span()
    wall: dict[str, Any] = {"recording_s": _num(run.wall_span[1] - run.wall_span[0], 3)}
    if span is not None:
        t0, t1, w0, w1 = span
        wall["simulation_s"] = _num(w1 - w0, 3)
        wall["real_time_factor"] = _num((t1 - t0) / (w1 - w0), 3) if w1 > w0 else None
    out: dict[str, Any] = {
        "scenario": sc.name,
        "status": status,
        "duration_s": sc.duration,
        "sim_time_s": _num(max(ends), 3) if ends else None,
        "u_d_m_s": sc.speed,
        "thresholds": {
            "cross_track_m": CROSS_TRACK_SETTLED,
            "formation_m": FORMATION_SETTLED,
            "final_window_s": FINAL_WINDOW,
        },
        "vehicles": {str(j): _vehicle_summary(tr, sc.speed) for j, tr in run.tracks.items()},
        "formation": _formation_summary(run, sc.speed),
        "link": _link_summary(run),
        "wall": wall,
    }
    out.update(corner_figures(run.tracks, sc))
    out["safety"] = safety_summary(run.statustexts, sc)  # the plant's truth (safety_report)
    out["status"] = safety_status(status, out["safety"])
    if run.truth:  # the navigation figures against the plant's truth (gcs_tools.results.truth)
        believed = RunLog(run.believed, run.statustexts, run.wall_span)
        add_navigation(out, run, sc.navigation, _formation_summary(believed, sc.speed))
    if runner:
        out["runner"] = runner
    return out


# ---- CSV --------------------------------------------------------------------------------


def write_csv(run: RunLog, path: Path) -> int:
    """telemetry.csv: one row per vehicle per LOCAL_POSITION_NED sample; the row count."""
    ts, spread = formation_spread(run.believed or run.tracks)
    spread_at = dict(zip(np.round(ts * 1e3).astype(np.int64).tolist(), spread.tolist(),
                         strict=True))  # fmt: skip
    rows = 0
    with open(path, "w", newline="", encoding="utf-8") as f:
        w = csv.writer(f)
        w.writerow(CSV_COLUMNS + TRUTH_COLUMNS)
        for j, tr in (run.believed or run.tracks).items():
            if not len(tr.t):
                continue
            speed = tr.speed
            ms = np.round(tr.t * 1e3).astype(np.int64)
            cols = [
                tr.t, np.full(len(tr.t), j), tr.pos[:, 0], tr.pos[:, 1], tr.pos[:, 2],
                tr.vel[:, 0], tr.vel[:, 1], tr.vel[:, 2], speed, tr.v_path,
                tr.att[:, 0], tr.att[:, 1], tr.att[:, 2], tr.k, tr.x, tr.xi,
                tr.e_y, tr.e_z, tr.e_norm, tr.reported["u_c"], tr.reported["form_err"],
                np.array([spread_at.get(int(m), math.nan) for m in ms]),
                *(tr.link[n] for n in LINK_VALUES),
                *(tr.reported[n] for n in CURRENT_VALUES), tr.wall,
            ]  # fmt: skip
            # As Python numbers (tolist): formatting numpy scalars one by one costs 2-3x more.
            lists = [np.asarray(c).tolist() for c in (*cols, *truth_columns(tr, run.truth.get(j)))]
            for t, *rest, wall, tn, te, td, en, ee, ed in zip(*lists, strict=True):
                w.writerow([f"{t:.3f}", *map(_cell, rest), f"{wall:.3f}",
                            *map(_cell, (tn, te, td, en, ee, ed))])
                rows += 1
    return rows


def _cell(v: Any) -> str:
    """An integer as such, a float to 7 significant digits (mm up to 10 km), NaN empty."""
    if type(v) is float:
        return "" if v != v else f"{v:.7g}"
    if isinstance(v, int | np.integer):
        return str(int(v))
    f = float(v)
    return "" if math.isnan(f) else f"{f:.7g}"


# ---- text -------------------------------------------------------------------------------


def _fmt(value: Any, unit: str, fmt: str = ".2f", never: str = "never") -> str:
    return never if value is None else f"{value:{fmt}} {unit}"


def format_summary(s: dict[str, Any]) -> str:
    """A few lines for the terminal at the end of a run."""
    wall = s.get("wall", {})
    rtf = wall.get("real_time_factor")
    lines = [
        f"{s['scenario']}: {s['status']}, {_fmt(s.get('sim_time_s'), 's', '.1f', '-')} "
        f"simulated in {_fmt(wall.get('simulation_s'), 's', '.1f', '-')} wall"
        + (f" (x{rtf:.1f} real time)" if rtf else ""),
    ]
    end, duration = s.get("sim_time_s"), s["duration_s"]
    if end is None or end < duration - 1.0:
        lines.append(f"  warning: the telemetry ends at t = {_fmt(end, 's', '.1f', '-')} of "
                     f"the {duration:g} s the scenario lasts")
    lines += [
        f"  {'vehicle':>7}  {'|e| final':>10}  {'|e| max':>9}  "
        f"{'|e|<' + format(s['thresholds']['cross_track_m'], 'g') + ' m after':>14}  "
        f"{'speed error':>12}",
    ]
    for j, v in s["vehicles"].items():
        if not v.get("samples"):
            lines.append(f"  {j:>7}  no position telemetry")
            continue
        err = v["final_speed_error_m_s"]
        lines.append(
            f"  {j:>7}  {_fmt(v['final_cross_track_m'], 'm'):>10}  "
            f"{_fmt(v['max_cross_track_m'], 'm', '.1f'):>9}  "
            f"{_fmt(v['cross_track_settle_time_s'], 's', '.1f'):>14}  "
            f"{'-' if err is None else format(err, '+.3f') + ' m/s':>12}"
        )
    f = s["formation"]
    if f.get("samples"):
        lines.append(
            f"  formation: error < {s['thresholds']['formation_m']:g} m after "
            f"{_fmt(f['settle_time_s'], 's', '.1f')}, final {_fmt(f['final_error_m'], 'm', '.3f')}"
            f", speed {_fmt(f['final_speed_m_s'], 'm/s', '.3f', '-')} (u_d {s['u_d_m_s']:g} m/s)"
        )
    safety = format_safety(s.get("safety"))
    if safety:
        lines.append(safety)
    lines += navigation_lines(s)
    link = s["link"]
    if link.get("sent") is not None:
        ratio = link.get("loss_ratio")
        # A sample sent once is received (or lost) by each neighbour that listens to it:
        # delivered and lost count receptions, one per receiver, so they may exceed sent.
        lines.append(
            f"  links: {link['sent']:.0f} samples sent; per receiver "
            f"{link['delivered']:.0f} delivered, {link['lost']:.0f} lost"
            + (f" ({100 * ratio:.1f} %)" if ratio is not None else "")
        )
    return "\n".join(lines)


# ---- the whole report -------------------------------------------------------------------


def write_report(out_dir: Path, sc: Scenario, tlog: Path | None = None,
                 status: str = "completed", runner: dict[str, Any] | None = None,
                 plots: bool = True) -> dict[str, Any]:
    """telemetry.csv, summary.json, the plots and replay.html (gcs_tools.results.replay) in
    ``out_dir``; returns the summary."""
    out_dir = Path(out_dir)
    tlog = Path(tlog or out_dir / "telemetry.tlog")
    run = load_run(str(tlog), sc, truth=str(tlog.parent / TRUTH_FILE))
    summary = summarize(run, sc, status, runner)
    write_csv(run, out_dir / "telemetry.csv")
    (out_dir / "summary.json").write_text(json.dumps(summary, indent=2) + "\n", encoding="utf-8")
    if plots:  # after summary.json is written: a plotting failure must not lose it
        from gcs_tools.results.plots import plot_run  # matplotlib (a second of start-up) only then

        summary_plots = plot_run(run, sc, out_dir)
        if run.truth and sc.navigation == "ins":  # ideal: the plots it always had
            from gcs_tools.results.nav_plots import plot_navigation

            summary_plots += plot_navigation(run, out_dir)
        summary["plots"] = [p.name for p in summary_plots]
        (out_dir / "summary.json").write_text(json.dumps(summary, indent=2) + "\n",
                                              encoding="utf-8")
        from gcs_tools.results.replay import write_replay  # replay.html (plotly's bundle) likewise

        write_replay(run, sc, out_dir)
    return summary


def previous_outcome(*dirs: Path | None) -> tuple[str | None, dict[str, Any] | None]:
    """(status, runner block) of the run's earlier summary.json (the first of ``dirs`` that
    holds one); (None, None) if there is none. Rebuilding a report must keep what happened to
    the run (interrupted, failed, lost vehicles): only mission.py's runner saw it."""
    for d in dirs:
        path = d / "summary.json" if d is not None else None
        if path is None or not path.is_file():
            continue
        try:
            old = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, ValueError):
            continue
        if isinstance(old, dict) and isinstance(old.get("status"), str):
            runner = old.get("runner")
            return old["status"], runner if isinstance(runner, dict) else None
    return None, None


def telemetry_status(s: dict[str, Any]) -> str:
    """The status of a run known only from its telemetry (no earlier summary.json):
    "completed" only when the telemetry reaches the scenario's duration (within 1 s)."""
    end, duration = s.get("sim_time_s"), s["duration_s"]
    if not end:
        return "not started: no telemetry after t = 0 (the clock never ran)"
    if end < duration - 1.0:
        return f"incomplete: the telemetry ends at t = {end:.1f} s of {duration:g} s"
    return "completed"


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m gcs_tools.report",
        description="Rebuild telemetry.csv, summary.json and the plots of a run from its tlog.",
    )
    ap.add_argument("run_dir", nargs="?", type=Path, help="a run folder of mission.py")
    ap.add_argument("--tlog", type=Path, help="another tlog (default RUN_DIR/telemetry.tlog)")
    ap.add_argument("--scenario", type=Path, help="scenario (default RUN_DIR/scenario.yaml)")
    ap.add_argument("--out", type=Path, help="output folder (default RUN_DIR)")
    ap.add_argument("--no-plots", action="store_true", help="CSV and summary only")
    ap.add_argument("--json", action="store_true", help="print summary.json on stdout")
    args = ap.parse_args(argv)
    base = args.run_dir
    scenario = args.scenario or (base / "scenario.yaml" if base else None)
    tlog = args.tlog or (base / "telemetry.tlog" if base else None)
    out = args.out or base
    if scenario is None or tlog is None or out is None:
        ap.error("give RUN_DIR, or --tlog, --scenario and --out")
    try:
        sc = load_scenario(scenario)
    except ConfigError as e:
        print(f"report: {e.in_file(scenario)}", file=sys.stderr)
        return 2
    out.mkdir(parents=True, exist_ok=True)
    status, runner = previous_outcome(base, out)
    try:
        summary = write_report(out, sc, tlog, status=status or "completed", runner=runner,
                               plots=not args.no_plots)
        if status is None:  # no earlier report: judge from the telemetry, and say so
            summary["status"] = telemetry_status(summary)
            (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n",
                                              encoding="utf-8")
    except OSError as e:
        print(f"report: {e}", file=sys.stderr)
        return 1
    print(json.dumps(summary, indent=2) if args.json else format_summary(summary))
    return 0

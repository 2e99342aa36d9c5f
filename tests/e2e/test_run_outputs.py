"""The run folder of mission.py: every file, and summary.json's figures checked
against an independent computation from the tlog with plain pymavlink (``mavutil``) and
numpy, not with gcs_tools.results.analysis.

One real run of the paper's scenario, shortened to 150 s (every cross-track error settles
under 1 m by ~50 s, the formation error under 0.5 m by ~21 s): tests/conftest.py's
``paper_run``, which the formation and MAVSDK tests share; plus the report of a synthetic
300 s, three-vehicle tlog with known errors (timing and exact figures), ~5 s.
"""

from __future__ import annotations

import csv
import json
import math
import time
from pathlib import Path

import numpy as np
import pytest
from PIL import Image
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as M

from gcs_tools.link.tlog import TlogWriter
from gcs_tools.results.report import CSV_COLUMNS, write_report
from gcs_tools.results.truth import TRUTH_COLUMNS
from scenario.loader import load_scenario
from tests.helpers.e2e import PAPER_RUN_DURATION, SCENARIOS, PaperRun

PLOTS = ("plot_cross_track.png", "plot_velocity.png", "plot_xy.png", "plot_depth.png",
         "plot_formation.png", "plot_overview.png")
DURATION = PAPER_RUN_DURATION


# ---- the independent computation --------------------------------------------------------


def _read(tlog: Path) -> tuple[dict[int, dict[int, tuple]], dict[tuple[int, str], list]]:
    """{sysid: {ms: (north, east, down, wall)}} and {(sysid, name): [(ms, value)]}."""
    pos: dict[int, dict[int, tuple]] = {}
    named: dict[tuple[int, str], list] = {}
    log = mavutil.mavlink_connection(str(tlog))
    wall = math.nan  # the tlog's stamps are simulated time; SYSTEM_TIME from 255 is the wall's
    while (m := log.recv_match(type=["LOCAL_POSITION_NED", "NAMED_VALUE_FLOAT",
                                     "SYSTEM_TIME"])) is not None:
        j = m.get_srcSystem()
        if m.get_type() == "SYSTEM_TIME":
            if j == 255:
                wall = m.time_unix_usec * 1e-6
        elif m.get_type() == "LOCAL_POSITION_NED":
            pos.setdefault(j, {})[m.time_boot_ms] = (m.x, m.y, m.z, wall)
        else:
            named.setdefault((j, m.name), []).append((m.time_boot_ms, m.value))
    return pos, named


def _settle(t: np.ndarray, e: np.ndarray, threshold: float) -> float | None:
    above = np.flatnonzero(e >= threshold)
    if not len(above):
        return float(t[0])
    return float(t[above[-1] + 1]) if above[-1] + 1 < len(t) else None


def _independent(tlog: Path, sc) -> dict:
    """The paper's path is the north axis at 50 m depth: e_y = east - D_y,
    e_z = down - 50 - D_z, x = north (design notes, "Path frame")."""
    assert sc.path[0] == (0.0, 0.0, 50.0) and sc.path[1][1:] == (0.0, 50.0)
    pos, named = _read(tlog)
    out: dict = {"vehicles": {}}
    xi_by_ms = {}
    for v in sc.vehicles:
        ms = np.array(sorted(pos[v.id]))
        p = np.array([pos[v.id][k] for k in ms])
        t = ms / 1000.0
        e = np.hypot(p[:, 1] - v.offset[1], p[:, 2] - 50.0 - v.offset[2])
        i0 = np.flatnonzero(t <= t[-1] - 10.0 + 1e-9)[-1]
        speed = (p[-1, 0] - p[i0, 0]) / (t[-1] - t[i0])
        out["vehicles"][str(v.id)] = {
            "samples": len(t), "final": e[-1], "max": e.max(), "settle": _settle(t, e, 1.0),
            "speed_error": speed - sc.speed,
            "lnk_sent": named[(v.id, "lnk_sent")][-1][1],
        }
        xi_by_ms[v.id] = dict(zip(ms.tolist(), (p[:, 0] - v.offset[0]).tolist(), strict=True))
    common = sorted(set.intersection(*(set(d) for d in xi_by_ms.values())))
    spread = np.array([max(d[k] for d in xi_by_ms.values()) - min(d[k] for d in xi_by_ms.values())
                       for k in common])  # fmt: skip
    tc = np.array(common) / 1000.0
    out["formation"] = {"final": spread[-1], "settle": _settle(tc, spread, 0.5),
                        "initial": spread[0], "spread": dict(zip(common, spread, strict=True))}
    later = [(k, w) for d in pos.values() for k, (*_, w) in d.items() if k > 0]
    (k0, w0), k1 = min(later), max(later)[0]
    w1 = min(w for k, w in later if k == k1)  # the earliest reception of each end instant
    out["rtf"] = (k1 - k0) / 1000.0 / (w1 - w0)
    out["pos"], out["named"] = pos, named
    return out


# ---- one real run -----------------------------------------------------------------------


@pytest.mark.xdist_group("paper_run")
def test_run_folder_has_everything(paper_run: PaperRun) -> None:
    out, printed, stderr = paper_run.out, paper_run.printed, paper_run.stderr
    for name in ("scenario.yaml", "mission.waypoints", "telemetry.tlog", "truth.tlog",
                 "telemetry.csv", "summary.json", "mission.log", "plant.log", "autopilot-1.log",
                 "autopilot-2.log", "autopilot-3.log", *PLOTS):
        assert (out / name).stat().st_size > 0, name
    assert printed == json.loads((out / "summary.json").read_text())
    assert printed["plots"] == list(PLOTS)
    assert load_scenario(out / "scenario.yaml").duration == DURATION
    # Progress lines (not a TTY: about one per tenth of the duration) and the text summary.
    progress = [ln for ln in stderr.splitlines() if ln.startswith("t ") and "worst |e|" in ln]
    assert 5 <= len(progress) <= 11, stderr
    assert "|e|<1 m after" in stderr and "formation: error < 0.5 m after" in stderr
    for name in PLOTS:
        with Image.open(out / name) as img:
            assert img.format == "PNG" and img.width >= 700 and img.height >= 400, name
            # Not blank: a plot has lines in several colours.
            assert len(img.convert("RGB").getcolors(1 << 20) or []) > 20, name


@pytest.mark.xdist_group("paper_run")
def test_summary_agrees_with_an_independent_computation(paper_run: PaperRun) -> None:
    out, summary = paper_run.out, paper_run.printed
    sc = load_scenario(out / "scenario.yaml")
    ref = _independent(out / "telemetry.tlog", sc)

    def close(a: float | None, b: float | None, tol: float = 1e-5) -> bool:
        if a is None or b is None:
            return a is b
        return abs(a - b) <= tol * max(1.0, abs(b))

    assert summary["status"] == "completed"
    assert summary["sim_time_s"] == pytest.approx(DURATION, abs=0.2)
    for j, mine in summary["vehicles"].items():
        r = ref["vehicles"][j]
        assert mine["samples"] == r["samples"] >= DURATION * 10 - 2, j
        assert close(mine["final_cross_track_m"], r["final"]), j
        assert close(mine["max_cross_track_m"], r["max"]), j
        assert close(mine["cross_track_settle_time_s"], r["settle"], 1e-6), j
        assert r["settle"] is not None and r["settle"] < DURATION - 10, j  # a real settle time
        assert close(mine["final_speed_error_m_s"], r["speed_error"]), j
        assert mine["link"]["lnk_sent"] == r["lnk_sent"] > 0, j
    f = summary["formation"]
    assert close(f["initial_error_m"], ref["formation"]["initial"])
    assert f["initial_error_m"] == pytest.approx(20.0, abs=0.1)  # D_x = 0, 20, 20
    assert close(f["final_error_m"], ref["formation"]["final"])
    assert close(f["settle_time_s"], ref["formation"]["settle"], 1e-6)
    assert summary["link"]["sent"] == sum(r["lnk_sent"] for r in ref["vehicles"].values())
    assert summary["wall"]["real_time_factor"] == pytest.approx(ref["rtf"], rel=1e-3)


@pytest.mark.xdist_group("paper_run")
def test_csv_rows_join_the_streams(paper_run: PaperRun) -> None:
    out = paper_run.out
    sc = load_scenario(out / "scenario.yaml")
    ref = _independent(out / "telemetry.tlog", sc)
    with open(out / "telemetry.csv", newline="") as f:
        reader = csv.DictReader(f)
        assert tuple(reader.fieldnames or ()) == CSV_COLUMNS + TRUTH_COLUMNS
        rows = list(reader)
    for j in sc.ids:
        mine = [r for r in rows if r["sysid"] == str(j)]
        assert len(mine) == len(ref["pos"][j])  # one row per vehicle per sample
        u_c = dict(ref["named"][(j, "u_c")])
        sent = ref["named"][(j, "lnk_sent")]
        for r in mine[::97]:
            ms = round(float(r["t_s"]) * 1000)
            n, e, d, _ = ref["pos"][j][ms]
            assert [float(r[c]) for c in ("north_m", "east_m", "down_m")] == pytest.approx(
                [n, e, d], rel=1e-5, abs=1e-5)
            # navigation: ideal: the plant's truth (truth.tlog) is what the vehicle reported
            assert [float(r[c]) for c in ("true_north_m", "true_east_m", "true_down_m")] == (
                pytest.approx([n, e, d], rel=1e-5, abs=1e-5))
            assert [float(r[c]) for c in ("nav_err_n_m", "nav_err_e_m", "nav_err_d_m")] == [0, 0, 0]
            if ms in u_c:  # NAMED_VALUE_FLOAT joined by time_boot_ms
                assert float(r["u_c_m_s"]) == pytest.approx(u_c[ms], rel=1e-5)
            before = [v for k, v in sent if k <= ms]  # 1 Hz link statistics carried forward
            assert (r["lnk_sent"] == "") if not before else float(r["lnk_sent"]) == before[-1]
            spread = ref["formation"]["spread"].get(ms)
            if spread is not None:
                assert float(r["formation_spread_m"]) == pytest.approx(spread, abs=2e-5)


# ---- a synthetic 300 s, three-vehicle tlog ------------------------------------------------


def _synthetic_tlog(path: Path, sc, tau: float = 10.0) -> dict[int, float]:
    """10 Hz telemetry of the paper's scenario for 300 s: vehicle j's east error decays as
    a_j exp(-t/tau), its along-track position runs at u_d from -D_xj... so the formation is
    exact; returns each vehicle's |e| settle time under 1 m."""
    mavs = {v.id: M.MAVLink(None, srcSystem=v.id, srcComponent=1) for v in sc.vehicles}
    amp = {v.id: 5.0 * v.id for v in sc.vehicles}
    with TlogWriter(path) as tlog:
        for k in range(3000):
            t = 0.1 * k
            for v in sc.vehicles:
                mav, ms = mavs[v.id], 100 * k
                e_y = amp[v.id] * math.exp(-t / tau)
                x = sc.speed * t + v.offset[0]
                for msg in (
                    mav.local_position_ned_encode(ms, x, v.offset[1] + e_y, 50.0, sc.speed,
                                                  -e_y / tau, 0.0),
                    mav.attitude_encode(ms, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
                    *(mav.named_value_float_encode(ms, n.encode(), val) for n, val in
                      (("u_c", sc.speed), ("e_y", e_y), ("e_z", 0.0), ("x_along", x),
                       ("xi", x - v.offset[0]), ("form_err", 0.0))),
                ):
                    tlog.write(bytes(msg.pack(mav)), 1e9 + t / 10.0)
    # First 10 Hz sample at which amp exp(-t/tau) < 1.
    return {j: math.ceil(tau * math.log(a) * 10.0 - 1e-9) / 10.0 for j, a in amp.items()}


def test_report_of_a_long_run_is_fast_and_exact(tmp_path: Path) -> None:
    sc = load_scenario(SCENARIOS / "paper-fig3.4.yaml")
    settle = _synthetic_tlog(tmp_path / "telemetry.tlog", sc)
    # This thread's CPU time, not wall time (on a loaded machine the wall time took 19-29 s)
    # and not the process's (numpy's BLAS threads spin while they wait for a CPU, which
    # tripled it under load): a check that the report is not quadratic in the run's length,
    # not a benchmark.
    t0 = time.thread_time()
    summary = write_report(tmp_path, sc)
    elapsed = time.thread_time() - t0
    assert elapsed < 8.0, f"report took {elapsed:.1f} s of CPU"  # ~2.5 s here
    for j, t in settle.items():
        v = summary["vehicles"][str(j)]
        assert v["samples"] == 3000
        assert v["cross_track_settle_time_s"] == pytest.approx(t, abs=1e-6)
        assert v["max_cross_track_m"] == pytest.approx(5.0 * j, rel=1e-5)
        assert v["final_speed_error_m_s"] == pytest.approx(0.0, abs=1e-4)
    assert summary["formation"]["final_error_m"] == pytest.approx(0.0, abs=1e-4)
    assert summary["formation"]["settle_time_s"] == 0.0
    assert summary["wall"]["real_time_factor"] == pytest.approx(10.0, rel=1e-3)
    assert all((tmp_path / name).exists() for name in PLOTS)

"""The run's truth file (plant_sim.truth) read back by the report (gcs_tools.results.truth), and the
navigation figures against it."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gcs_tools.results.analysis import Track
from gcs_tools.results.truth import nav_errors, navigation_summary, read_truth, truth_columns
from plant_sim import dynamics as dyn
from plant_sim.truth import TruthLog


def _track(t: np.ndarray, pos: np.ndarray) -> Track:
    return Track(sysid=1, t=t, pos=pos, vel=np.zeros_like(pos), e_y=pos[:, 1], e_z=pos[:, 2],
                 x=pos[:, 0], xi=pos[:, 0])


def test_truth_log_round_trip_on_its_grid(tmp_path) -> None:
    log = TruthLog(tmp_path / "truth.tlog", [1, 4])
    states = np.zeros((2, dyn.STATE_SIZE))
    for k in range(25):  # 10 ms steps: the 10 Hz grid keeps k = 0, 10, 20
        states[:, dyn.IX] = k * 0.02
        states[1, dyn.IY] = 5.0
        states[:, dyn.IU] = 2.0
        log.record(k * 10_000, states)
        log.record(k * 10_000, states)  # a re-sent state is written once
    log.close()
    rows = read_truth(tmp_path / "truth.tlog")
    assert sorted(rows) == [1, 4] and sorted(rows[4]) == [0, 100, 200]
    assert rows[4][200][:2] == pytest.approx((0.4, 5.0))
    assert rows[1][100][3] == pytest.approx(2.0)  # NED velocity of u = 2 at psi = 0


def test_navigation_figures_of_a_drifting_estimate() -> None:
    t = np.arange(0.0, 100.1, 0.1)
    true = np.column_stack([2.0 * t, np.zeros_like(t), np.full_like(t, 20.0)])
    believed = true + np.column_stack([0.005 * 2.0 * t, 0.01 * 2.0 * t, np.zeros_like(t)])
    b, tr = _track(t, believed), _track(t, true)
    nav = navigation_summary(b, tr)
    final = math.hypot(1.0, 2.0)  # 0.5 % along and 1 % across of 200 m
    assert nav["final_error_m"] == pytest.approx(final, rel=1e-5)
    assert nav["max_error_m"] == pytest.approx(final, rel=1e-5)
    assert nav["drift_percent_dt"] == pytest.approx(100 * final / 200.0, rel=1e-4)
    assert nav["final_along_track_error_m"] == pytest.approx(1.0, rel=1e-5)
    assert nav["final_cross_track_error_m"] == pytest.approx(2.0, rel=1e-5)
    cols = truth_columns(b, tr)
    assert cols[0][-1] == pytest.approx(200.0) and cols[4][-1] == pytest.approx(2.0)
    # Instants without a truth sample: NaN, not a wrong join.
    gaps = nav_errors(b, _track(t[::2] + 0.05, true[::2]))
    assert np.isnan(gaps).all()

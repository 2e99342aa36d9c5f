"""The replay's data (gcs_tools.results: replay_data), the page's file (replay), the live
feed (live) and the export's pure parts (export), against the math, on
synthetic tables and tlogs: no processes, a few seconds. The real runs in a real browser are
tests/e2e/test_browser.py."""

from __future__ import annotations

import json
import math
import re
import struct
import urllib.request
from pathlib import Path

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as M

from gcs_tools.results.analysis import RunLog, Track
from gcs_tools.results.export import gpx, quaternion
from gcs_tools.results.live import LiveFeed, LiveServer
from gcs_tools.results.replay import page, plotly_bundle, write_index
from gcs_tools.results.replay_data import (
    decimation,
    link_rates,
    path_points,
    replay_data,
    track_table,
    vehicle_series,
    with_truth,
)
from geometry.path import Path as MissionPath
from geometry.rotations import euler_to_rotation, quat_to_rotation
from geometry.turn_path import Arc, TurnPath
from scenario.loader import load_scenario
from tests.helpers.e2e import SCENARIOS


def _table(n: int = 301, truth: bool = False) -> dict[str, np.ndarray]:
    """A vehicle going north at 2 m/s, 10 Hz, 10 m east of the line; with ``truth`` its true
    position is 3 m north and 4 m west of what it believes (|error| 5 m)."""
    t = np.arange(n) * 0.1
    table = {"t_s": t, "north_m": 2.0 * t, "east_m": np.full(n, 10.0),
             "down_m": np.full(n, 50.0), "e_y_m": np.full(n, 0.5), "e_z_m": np.zeros(n),
             "xi_m": 2.0 * t}
    if truth:
        table.update(true_north_m=2.0 * t - 3.0, true_east_m=np.full(n, 14.0),
                     true_down_m=np.full(n, 50.2))
    return table


def test_decimation_keeps_one_sample_per_bin_and_the_last():
    t = np.arange(0, 100.05, 0.1)  # 1001 samples, 10 Hz
    keep = decimation(t, max_samples=1500, min_step=0.2)
    assert np.allclose(np.diff(t[keep][:-1]), 0.2)  # every other sample
    assert keep[-1] == len(t) - 1
    keep = decimation(t, max_samples=100, min_step=0.2)  # the span rules: 1 s bins
    assert 100 <= len(keep) <= 102 and np.allclose(np.diff(t[keep][:-1]), 1.0)
    assert len(decimation(np.zeros(0))) == 0


def test_vehicle_series_without_truth_has_no_true_track():
    s = vehicle_series(2, _table())
    assert s["id"] == 2 and "true" not in s and "nav_err" not in s
    assert s["t"][:3] == [0.0, 0.2, 0.4] and s["n"][:3] == [0.0, 0.4, 0.8]
    assert s["e"][0] == 10.0 and s["d"][0] == 50.0 and s["e_y"][0] == 0.5


def test_vehicle_series_picks_up_the_navigation_truth_columns():
    s = vehicle_series(1, _table(truth=True))
    assert s["true"]["n"][:2] == [-3.0, -2.6] and s["true"]["e"][0] == 14.0
    assert s["true"]["d"][0] == 50.2
    assert s["nav_err"] == [5.0] * len(s["t"])  # hypot(3, 4): believed minus true
    # A truth column of NaN only (no truth stream in that run): no true track.
    table = _table(truth=True)
    for c in ("true_north_m", "true_east_m", "true_down_m"):
        table[c] = np.full(len(table["t_s"]), math.nan)
    assert "true" not in vehicle_series(1, table)


def _track(n: int = 301) -> Track:
    table = _table(n)
    pos = np.column_stack([table["north_m"], table["east_m"], table["down_m"]])
    return Track(sysid=1, t=table["t_s"], pos=pos, vel=np.zeros((n, 3)), e_y=table["e_y_m"],
                 e_z=table["e_z_m"], x=table["xi_m"], xi=table["xi_m"],
                 wall=1000.0 + table["t_s"])


def test_track_table_carries_a_tracks_truth_when_the_analysis_has_one():
    tr = _track()
    assert "true_north_m" not in track_table(tr)
    tr.true_pos = tr.pos + np.array([-3.0, 4.0, 0.0])  # as the navigation's analysis adds it
    table = track_table(tr)
    assert np.allclose(table["true_north_m"], tr.pos[:, 0] - 3.0)
    assert np.allclose(table["true_east_m"], 14.0)
    assert vehicle_series(1, table)["nav_err"][0] == 5.0


def test_with_truth_draws_the_believed_tracks_with_the_plants_positions():
    """A run that navigated on its sensors: the replay's tracks are what the vehicles believed,
    each carrying the plant's position at its instants (the truth file's 10 Hz instants)."""
    believed = _track()
    true = _track()
    true.pos = true.pos + np.array([1.0, -2.0, 0.0])
    keep = slice(None, None, 10)  # the truth at every 10th instant only
    true.t, true.pos = true.t[keep], true.pos[keep]
    run = RunLog({1: true}, [], (0.0, 1.0), believed={1: believed}, truth={1: true})
    drawn = with_truth(run, "ins").tracks[1]
    assert drawn.pos is believed.pos
    assert np.allclose(drawn.true_pos[::10], believed.pos[::10] + [1.0, -2.0, 0.0])
    assert np.isnan(drawn.true_pos[1]).all()  # no truth at that instant: not drawn
    assert with_truth(run, "ideal") is run


def test_link_rates_are_the_differences_of_the_cumulative_counters():
    t = np.arange(0, 5.0, 0.1)
    sec = np.floor(t + 1e-9)
    rx = 10.0 * sec  # 10 delivered every second
    lost = np.where(sec >= 2, 1.0 * (sec - 1), 0.0)  # 1 lost a second from t = 2
    snr = lost.copy()
    rx[t >= 4.0] = 3.0  # the autopilot restarted: its counters begin again
    rates = link_rates({"t_s": t, "lnk_rx": rx, "lnk_lost": lost, "lnk_snr": snr})
    assert rates["t"] == [0.0, 1.0, 2.0, 3.0, 4.0]
    assert rates["delivered"] == [0, 10, 10, 10, 3]
    assert rates["lost"] == [0, 0, 1, 1, 1] and rates["snr"] == rates["lost"]
    assert link_rates({"t_s": t}) == {}


def test_turn_arcs_are_sampled_on_each_vehicles_own_radius():
    """(TURN-1): vehicle j's arc has radius R_j = R - sign D_y about the corner's centre."""
    sc = load_scenario(SCENARIOS / "turn-90-current.yaml")
    tp = TurnPath(MissionPath(sc.path), sc.turn_radius)
    arc = next(p for p in tp.pieces if isinstance(p, Arc))
    for v in sc.vehicles:
        d_y = v.offset[1]
        pts = path_points(sc, d_y)
        xy = np.column_stack([pts["n"], pts["e"]])
        r = np.hypot(xy[:, 0] - arc.center[0], xy[:, 1] - arc.center[1])
        on_arc = np.abs(r - (arc.radius - arc.sign * d_y)) < 0.02
        assert on_arc.sum() >= 20, (v.id, d_y)  # the arc, sampled every 3 deg
    straight = path_points(load_scenario(SCENARIOS / "paper-fig3.4.yaml"), 10.0)
    assert straight["e"] == [10.0, 10.0]  # the paper's north line, 10 m to starboard


def test_quaternion_is_the_zyx_rotation():
    for roll, pitch, yaw in [(0.1, -0.2, 2.5), (-1.0, 0.7, -3.0), (0, 0, 0)]:
        x, y, z, w = quaternion(roll, pitch, yaw)
        assert np.allclose(quat_to_rotation(w, x, y, z), euler_to_rotation(roll, pitch, yaw))


def _run() -> tuple[RunLog, object]:
    sc = load_scenario(SCENARIOS / "paper-fig3.4.yaml")
    tr = _track()
    tracks = {v.id: tr if v.id == 1 else Track(v.id, np.zeros(0), np.zeros((0, 3)),
                                               np.zeros((0, 3)), *(np.zeros(0),) * 4)
              for v in sc.vehicles}
    return RunLog(tracks, [(1010.0, 1, 4, "hello </script>")], (1000.0, 1030.0)), sc


def test_page_is_one_offline_file_with_its_data(tmp_path: Path):
    run, sc = _run()
    data = replay_data(run, sc)
    assert [v["id"] for v in data["vehicles"]] == [1]
    assert data["texts"] == [[10.0, 1, 4, "hello </script>"]]  # wall 1010 is t = 10 s
    html = page(data, "replay")
    assert "hello <\\/script>" in html  # the data cannot end its <script> element
    scripts = re.findall(r"<script[^>]*\bsrc=", html)
    assert scripts == []  # nothing to load: every script is inline
    assert "<link rel=\"icon\" href=\"data:,\">" in html
    (tmp_path / "a" / "b").mkdir(parents=True)
    (tmp_path / "a" / "b" / "replay.html").write_text(html)
    (tmp_path / "a" / "b" / "summary.json").write_text(json.dumps(
        {"status": "completed", "formation": {"final_error_m": 0.0123}}))
    index = write_index(tmp_path).read_text()
    assert 'href="a/b/replay.html"' in index and "0.0123" in index and "1 runs" in index


def test_the_kept_plotly_bundle_is_the_packed_plotly_js(tmp_path: Path):
    """The report keeps the packed bundle between runs: what it reads back is what it packs,
    the bytes of the plotly package's own plotly.js, and an unusable cache only costs time."""
    import base64
    import gzip

    from plotly.offline import get_plotlyjs

    fresh = plotly_bundle.__wrapped__(None)
    assert gzip.decompress(base64.b64decode(fresh)).decode("utf-8") == get_plotlyjs()
    assert plotly_bundle.__wrapped__(tmp_path) == fresh  # packed, then kept
    (kept,) = tmp_path.iterdir()
    assert kept.read_text(encoding="ascii") == fresh
    assert plotly_bundle.__wrapped__(tmp_path) == fresh  # read back
    blocked = tmp_path / "a-file"
    blocked.write_text("not a folder")
    assert plotly_bundle.__wrapped__(blocked) == fresh


def test_gpx_tracks_convert_back_to_the_positions():
    run, sc = _run()
    text = gpx(run, sc, step=1.0)
    pts = re.findall(r'<trkpt lat="([-\d.]+)" lon="([-\d.]+)"><ele>([-\d.]+)</ele>', text)
    assert len(pts) == 31 and text.count("<trk>") == 1  # 0..30 s every 1 s, vehicle 1 only
    for k, (lat, lon, ele) in enumerate(pts):
        n, e, d = sc.origin.to_ned(float(lat), float(lon), float(ele))
        assert abs(n - 2.0 * k) < 0.005 and abs(e - 10.0) < 0.005 and abs(d - 50.0) < 0.002


def _frame(msg: M.MAVLink_message) -> bytes:
    from comms import mavframe

    return mavframe.payload_of(msg)


def test_live_feed_and_server_serve_what_the_links_received():
    sc = load_scenario(SCENARIOS / "paper-fig3.4.yaml")
    wall = iter(np.arange(1000.0, 2000.0, 0.01))
    feed = LiveFeed(sc, clock=lambda: float(next(wall)))
    for ms in range(0, 10_001, 100):  # 10 s at 10 Hz of vehicle 2
        msg = M.MAVLink_local_position_ned_message(ms, ms * 2e-3, -10.0, 50.0, 2.0, 0.0, 0.0)
        feed.on_frame(2, M.MAVLINK_MSG_ID_LOCAL_POSITION_NED, _frame(msg))
    text = M.MAVLink_statustext_message(4, b"link check", 0, 0)
    feed.on_frame(2, M.MAVLINK_MSG_ID_STATUSTEXT, _frame(text))
    feed.on_frame(99, M.MAVLINK_MSG_ID_STATUSTEXT, _frame(text))  # not in the scenario
    pos = feed.raw[2].pos
    assert list(pos)[:3] == [0, 200, 400] and len(pos) == 51  # 5 Hz of simulated time
    with LiveServer(feed, port=0) as server:
        with urllib.request.urlopen(server.url + "data.json", timeout=10) as r:
            data = json.load(r)
        with urllib.request.urlopen(server.url, timeout=10) as r:
            html = r.read().decode()
    assert [v["id"] for v in data["vehicles"]] == [2] and data["live"] == "data.json"
    v = data["vehicles"][0]
    assert v["t"][-1] == 10.0 and v["n"][-1] == 20.0 and v["e"][-1] == -10.0
    assert v["e_y"][-1] == pytest.approx(0.0, abs=1e-6)  # on its own line (D_y = -10)
    assert data["texts"][0][3] == "link check" and not data["done"]
    assert '"live":"data.json"' in html and "startReplay" in html
    assert feed.done  # closed: the page stops polling
    assert struct.calcsize("<I6f") == 28


def test_mission_live_on_a_taken_port_exits_2_and_starts_nothing(tmp_path: Path):
    import socket
    import subprocess
    import sys

    from tests.helpers import ROOT

    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        res = subprocess.run([sys.executable, str(ROOT / "gcs_tools" / "mission.py"),
                              str(SCENARIOS / "paper-fig3.4.yaml"), "--out",
                              str(tmp_path / "run"), "--ports", "auto", "--live", str(port)],
                             capture_output=True, text=True, timeout=60)
    assert res.returncode == 2, res.stderr
    assert f"--live {port}: cannot serve on 127.0.0.1:{port}" in res.stderr
    assert not (tmp_path / "run").exists()


def test_fleet_live_on_a_taken_port_exits_2_and_starts_nothing(tmp_path: Path):
    import socket
    import subprocess
    import sys

    from tests.helpers import ROOT

    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        res = subprocess.run([sys.executable, "-m", "gcs_tools.fleet",
                              str(SCENARIOS / "paper-fig3.4.yaml"), "--out", str(tmp_path / "f"),
                              "--ports", "auto", "--live", str(port)], cwd=ROOT,
                             capture_output=True, text=True, timeout=60)
    assert res.returncode == 2, res.stderr
    assert f"--live {port}: cannot serve on 127.0.0.1:{port}" in res.stderr
    assert not (tmp_path / "f").exists()

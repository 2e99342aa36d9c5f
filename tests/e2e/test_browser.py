"""The replay and the live view in a real browser (headless Chromium over the DevTools
protocol: tests/helpers/browser.py), and the exports of a real run read back.

- replay.html of the shared paper run (tests/conftest.py ``paper_run``, 150 s) loads from
  file:// with no console error and no request but its own file, shows every vehicle, and
  moving the slider moves them to where telemetry.csv has them at that time (read from the
  page's table and from the map's plotted markers); play advances the time.
- ``mission.py --live PORT`` serves the same page while the run goes on: the time it shows
  advances between two looks, every vehicle is there, and the server is gone with the run.
- the MCAP export read back with the ``mcap`` library against the tlog read with plain
  pymavlink; the GPX against telemetry.csv; KML and GeoJSON parsed.

Outside CI a missing Chromium skips the browser tests (saying how to install it); under
CI=true they fail (.ci/run installs it).
"""

from __future__ import annotations

import csv
import json
import socket
import subprocess
import sys
import time
import urllib.error
import urllib.request
import xml.etree.ElementTree as ET
from datetime import datetime
from pathlib import Path

import numpy as np
import pytest
from pymavlink import mavutil

from scenario.loader import load_scenario
from tests.helpers import ROOT
from tests.helpers.browser import Browser, require_chromium
from tests.helpers.e2e import lean_pair, start_mission
from tests.helpers.faults import free_port

pytestmark = pytest.mark.e2e
POSITIONS_JS = """JSON.stringify((() => {
  const rows = [...document.querySelectorAll('#readout tbody tr')];
  const map = document.getElementById('map').data.find((t) => t.name === 'vehicles');
  return {time: window.replay.time(), range: window.replay.range(),
          table: rows.map((r) => [Number(r.dataset.vehicle), r.dataset.north, r.dataset.east]),
          markers: [map.x, map.y],
          cursor: document.getElementById('errors').layout.shapes[0].x0};
})())"""


def _csv(out: Path) -> dict[int, dict[str, np.ndarray]]:
    rows: dict[int, list[dict[str, str]]] = {}
    with open(out / "telemetry.csv", newline="") as f:
        for r in csv.DictReader(f):
            rows.setdefault(int(r["sysid"]), []).append(r)
    return {j: {k: np.array([float(r[k]) for r in rs]) for k in ("t_s", "north_m", "east_m",
                                                                  "down_m", "e_norm_m")}
            for j, rs in rows.items()}


def _slide(b: Browser, t: float) -> dict:
    """Move the slider as a user does (its value, then an input event); what the page shows."""
    b.evaluate(f"(() => {{ const s = document.getElementById('slider'); s.value = {t}; "
               "s.dispatchEvent(new Event('input')); return true; })()")
    return json.loads(b.evaluate(POSITIONS_JS))


def _check_against_csv(shown: dict, table: dict[int, dict[str, np.ndarray]], tol: float) -> None:
    t = shown["time"]
    for k, (j, north, east) in enumerate(shown["table"]):
        want_n = np.interp(t, table[j]["t_s"], table[j]["north_m"])
        want_e = np.interp(t, table[j]["t_s"], table[j]["east_m"])
        assert abs(float(north) - want_n) < tol and abs(float(east) - want_e) < tol, (j, t)
        # The map's marker of the vehicle is where the table says (x east, y north).
        assert shown["markers"][0][k] == pytest.approx(float(east), abs=1e-9)
        assert shown["markers"][1][k] == pytest.approx(float(north), abs=1e-9)


@pytest.mark.xdist_group("paper_run")
def test_replay_in_chromium(paper_run):
    chromium = require_chromium()
    replay = paper_run.out / "replay.html"
    assert replay.is_file() and replay.stat().st_size < 4e6
    table = _csv(paper_run.out)
    with Browser(chromium) as b:
        b.call("Page.navigate", url=replay.resolve().as_uri())
        b.wait_for("window.replay && window.replay.ready", 60)
        shown = json.loads(b.evaluate(POSITIONS_JS))
        assert [row[0] for row in shown["table"]] == [1, 2, 3]  # every vehicle
        lo, hi = shown["range"]
        assert lo == 0.0 and hi == pytest.approx(table[1]["t_s"][-1], abs=0.25)
        at30 = _slide(b, 30.0)
        at120 = _slide(b, 120.0)
        assert at30["time"] == 30.0 and at120["time"] == 120.0 and at120["cursor"] == 120.0
        _check_against_csv(at30, table, 0.05)
        _check_against_csv(at120, table, 0.05)
        for (j, n30, _), (_, n120, _) in zip(at30["table"], at120["table"], strict=True):
            moved = float(n120) - float(n30)  # north at about u_d = 2 m/s, in formation
            assert 150.0 < moved < 210.0, (j, moved)
        b.evaluate("document.getElementById('slider').value = 10; "
                   "document.getElementById('slider').dispatchEvent(new Event('input'))")
        b.evaluate("document.getElementById('play').click()")
        b.wait_for("window.replay.time() > 12", 20)  # 10x: 2 s of replay in 0.2 s wall
        b.evaluate("document.getElementById('play').click()")
        assert b.errors() == []
        assert {u for u in b.requests()} == {replay.resolve().as_uri()}  # nothing else loaded


def _wait_http(url: str, proc: subprocess.Popen, timeout: float = 60.0) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        assert proc.poll() is None, proc.communicate()
        try:
            with urllib.request.urlopen(url, timeout=5):
                return
        except (urllib.error.URLError, ConnectionError):
            time.sleep(0.2)
    raise AssertionError(f"nothing served at {url} within {timeout:g} s")


def test_live_view_in_chromium(tmp_path: Path):
    """The live view during a 90 s two-vehicle run paced at 1.5x real time (60 s wall: the
    browser's start and the page's first load take 5-30 s on a busy machine)."""
    chromium = require_chromium()
    port = free_port()
    proc, out = start_mission(tmp_path, lean_pair(tmp_path),
                              ["--duration", "90", "--max-speed", "1.5", "--live", str(port)])
    url = f"http://127.0.0.1:{port}/"
    try:
        _wait_http(url + "data.json", proc)
        with Browser(chromium) as b:
            b.call("Page.navigate", url=url)
            b.wait_for("window.replay && window.replay.ready", 60)
            first = json.loads(b.wait_for(f"window.replay.range()[1] > 1 && ({POSITIONS_JS})",
                                          60))
            assert proc.poll() is None and first["range"][1] < 85.0
            later = json.loads(b.wait_for(
                f"window.replay.range()[1] > {first['range'][1] + 3} && ({POSITIONS_JS})", 60))
            assert proc.poll() is None  # the run goes on: the page follows it
            for shown in (first, later):
                assert [row[0] for row in shown["table"]] == [1, 2]
                assert shown["time"] == shown["range"][1]  # at the newest time
                assert all(x is not None for x in shown["markers"][0])
            moved = float(later["table"][0][1]) - float(first["table"][0][1])
            assert moved > 1.5  # vehicle 1 went north between the looks (u_d 2 m/s)
            assert b.errors() == []
            last = json.loads(b.evaluate(POSITIONS_JS))
        proc.communicate(timeout=240)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 0
    _check_against_csv(last, _csv(out), 0.05)  # what it showed is what the GCS recorded
    with pytest.raises(OSError), socket.create_connection(("127.0.0.1", port), timeout=2):
        pass  # the server died with the run


def _export(run_dir: Path, fmt: str, out: Path) -> Path:
    res = subprocess.run([sys.executable, "-m", "gcs_tools.export", str(run_dir), "--format",
                          fmt, "--out", str(out)], cwd=ROOT, capture_output=True, text=True,
                         timeout=120)
    assert res.returncode == 0, res.stderr
    return out


def _tlog(path: Path) -> tuple[dict[int, dict[int, tuple]], list[str]]:
    """{sysid: {time_boot_ms: (x, y, z)}} and the STATUSTEXTs, with plain pymavlink."""
    pos: dict[int, dict[int, tuple]] = {}
    texts = []
    log = mavutil.mavlink_connection(str(path))
    while (m := log.recv_match(type=["LOCAL_POSITION_NED", "STATUSTEXT"])) is not None:
        if m.get_type() == "STATUSTEXT":
            texts.append(m.text)
        else:
            pos.setdefault(m.get_srcSystem(), {})[m.time_boot_ms] = (m.x, m.y, m.z)
    return pos, texts


@pytest.mark.xdist_group("paper_run")
def test_mcap_against_the_tlog(paper_run, tmp_path: Path):
    from mcap.reader import make_reader
    from mcap_protobuf.decoder import DecoderFactory

    path = _export(paper_run.out, "mcap", tmp_path / "run.mcap")
    pos, texts = _tlog(paper_run.out / "telemetry.tlog")
    origin = paper_run.scenario.origin
    got: dict[str, list] = {}
    schemas: dict[str, str] = {}
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for schema, channel, message in reader.iter_messages():
            schemas[channel.topic] = schema.name
            if channel.message_encoding == "json":
                got.setdefault(channel.topic, []).append(json.loads(message.data))
        f.seek(0)
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        topics = [t for t in schemas if schemas[t].startswith("foxglove.")]
        for _, channel, message, decoded in reader.iter_decoded_messages(topics=topics):
            got.setdefault(channel.topic, []).append((message.log_time, decoded))
    for j in (1, 2, 3):
        assert schemas[f"/vehicle_{j}/location"] == "foxglove.LocationFix"
        assert schemas[f"/vehicle_{j}/pose"] == "foxglove.PoseInFrame"
        want = [pos[j][ms] for ms in sorted(pos[j])]
        poses = got[f"/vehicle_{j}/pose"]
        fixes = got[f"/vehicle_{j}/location"]
        assert len(poses) == len(fixes) == len(want)
        for (_, p), (_, fix), w in zip(poses, fixes, want, strict=True):
            assert (p.pose.position.x, p.pose.position.y, p.pose.position.z) == \
                pytest.approx(w, abs=1e-9) and p.frame_id == "ned"
            n, e, d = origin.to_ned(fix.latitude, fix.longitude, fix.altitude)
            assert (n, e, d) == pytest.approx(w, abs=1e-3)
        stamps = np.array([t for t, _ in poses], dtype=np.int64)
        ms = np.array(sorted(pos[j]), dtype=np.int64)
        assert np.allclose(np.diff(stamps), np.diff(ms) * 1_000_000, atol=2)  # simulated time
        errors = got[f"/vehicle_{j}/errors"]
        assert len(errors) == len(want)
        assert errors[-1]["e_norm"] == pytest.approx(
            paper_run.printed["vehicles"][str(j)]["final_cross_track_m"], rel=1e-4)
        assert got[f"/vehicle_{j}/links"][-1]["lnk_rx"] > 0
    assert schemas["/log"] == "foxglove.Log"
    # Every STATUSTEXT of the tlog, once. The MCAP orders them by their simulated time, mapped
    # from each sender's own clock, so texts two vehicles sent at once may swap places.
    logs = got.get("/log", [])
    assert sorted(m.message for _, m in logs) == sorted(texts)
    assert [t for t, _ in logs] == sorted(t for t, _ in logs)


@pytest.mark.xdist_group("paper_run")
def test_gpx_kml_geojson_against_the_csv(paper_run, tmp_path: Path):
    table = _csv(paper_run.out)
    origin = load_scenario(paper_run.out / "scenario.yaml").origin
    ns = {"g": "http://www.topografix.com/GPX/1/1"}
    root = ET.parse(_export(paper_run.out, "gpx", tmp_path / "run.gpx")).getroot()
    trks = root.findall("g:trk", ns)
    assert [t.find("g:name", ns).text for t in trks] == ["vehicle 1", "vehicle 2", "vehicle 3"]
    for j, trk in zip((1, 2, 3), trks, strict=True):
        pts = trk.findall("g:trkseg/g:trkpt", ns)
        assert len(pts) == pytest.approx(table[j]["t_s"][-1] + 2, abs=1.5)  # 1 s apart
        times = [datetime.fromisoformat(p.find("g:time", ns).text.replace("Z", "+00:00"))
                 for p in pts]
        for p, when in zip(pts, times, strict=True):
            t = table[j]["t_s"][0] + (when - times[0]).total_seconds()
            row = int(np.argmin(np.abs(table[j]["t_s"] - t)))
            assert abs(table[j]["t_s"][row] - t) < 1e-3
            n, e, d = origin.to_ned(float(p.get("lat")), float(p.get("lon")),
                                    float(p.find("g:ele", ns).text))
            assert abs(n - table[j]["north_m"][row]) < 0.01
            assert abs(e - table[j]["east_m"][row]) < 0.01
            assert abs(d - table[j]["down_m"][row]) < 0.002
    kml = ET.parse(_export(paper_run.out, "kml", tmp_path / "run.kml")).getroot()
    names = [n.text for n in kml.iter("{http://www.opengis.net/kml/2.2}name")]
    assert names[1:] == ["vehicle 1", "vehicle 2", "vehicle 3", "reference path"]
    geo = json.loads(_export(paper_run.out, "geojson", tmp_path / "run.geojson").read_text())
    feats = geo["features"]
    assert [f["properties"]["name"] for f in feats][:3] == ["vehicle 1", "vehicle 2",
                                                             "vehicle 3"]
    lon, lat, alt = feats[0]["geometry"]["coordinates"][-1]
    n, e, d = origin.to_ned(lat, lon, alt)
    assert (n, e) == pytest.approx((table[1]["north_m"][-1], table[1]["east_m"][-1]), abs=0.01)


@pytest.mark.xdist_group("paper_run")
def test_replay_draws_true_and_believed_tracks(paper_run, tmp_path: Path):
    """A run whose analysis carries the truth (as realistic navigation's does): the paper
    run's tracks with a true position 3 m south and 4 m east of the believed one."""
    from gcs_tools.results.analysis import load_run
    from gcs_tools.results.replay import write_replay

    chromium = require_chromium()
    run = load_run(str(paper_run.out / "telemetry.tlog"), paper_run.scenario)
    for tr in run.tracks.values():
        tr.true_pos = tr.pos + np.array([-3.0, 4.0, 0.5])
    replay = write_replay(run, paper_run.scenario, tmp_path)
    with Browser(chromium) as b:
        b.call("Page.navigate", url=replay.resolve().as_uri())
        b.wait_for("window.replay && window.replay.ready", 60)
        shown = _slide(b, 60.0)
        true = json.loads(b.evaluate(
            "JSON.stringify((() => { const d = document.getElementById('map').data; "
            "const t = d.find((x) => x.name === 'true position'); "
            "return {x: t.x, y: t.y, tracks: d.filter((x) => / true$/.test(x.name)).length, "
            "err: [...document.querySelectorAll('#readout tbody tr')]"
            ".map((r) => r.cells[6].textContent)}; })())"))
        assert true["tracks"] == 3 and true["err"] == ["5.00"] * 3
        for k, (_, north, east) in enumerate(shown["table"]):
            assert true["y"][k] == pytest.approx(float(north) - 3.0, abs=0.02)
            assert true["x"][k] == pytest.approx(float(east) + 4.0, abs=0.02)
        assert b.errors() == []


def test_fleet_live_serves_what_the_vehicles_send(tmp_path: Path):
    """``fleet --live``: its listening-only links feed the view while another ground station
    (mission.py --no-spawn) flies a 12 s run paced at real time."""
    fleet = subprocess.Popen(
        [sys.executable, "-m", "gcs_tools.fleet", str(lean_pair(tmp_path)), "--ports", "auto",
         "--duration", "12", "--max-speed", "1", "--live", "0", "--out", str(tmp_path / "f")],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    mission = None
    try:
        lines = [fleet.stdout.readline() for _ in range(5)]  # live view, 2 vehicles, logs, cmd
        url = next(s.split()[-1] for s in lines if s.startswith("live view:"))
        attach = lines[-1].split()
        mission = subprocess.Popen(attach + ["--out", str(tmp_path / "run"), "--quiet",
                                             "--no-plots"], cwd=ROOT, stdout=subprocess.PIPE,
                                   stderr=subprocess.PIPE, text=True)
        seen = []
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and mission.poll() is None:
            try:
                with urllib.request.urlopen(url + "data.json", timeout=10) as r:
                    data = json.load(r)
            except (urllib.error.URLError, ConnectionError):
                # The fleet ends (its plant reached the duration: it closes the server, then
                # exits) while mission.py still writes its report; a request the server had
                # accepted as it closed is reset.
                fleet.wait(timeout=30)
                break
            if len(data["vehicles"]) == 2:
                seen.append(min(v["t"][-1] for v in data["vehicles"]))
            time.sleep(1.0)
        assert mission.wait(timeout=120) == 0, mission.communicate()
        assert fleet.wait(timeout=60) == 0, fleet.communicate()
    finally:
        for p in (mission, fleet):
            if p is not None and p.poll() is None:
                p.kill()
                p.communicate()
    assert len(seen) >= 3 and seen[-1] > seen[0] + 3.0, seen  # it followed the run
    table = _csv(tmp_path / "run")
    assert table[1]["t_s"][-1] >= 11.0

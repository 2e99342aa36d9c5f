"""``python -m gcs_tools.export DIR --format mcap|gpx|kml|geojson [--out FILE]``: a run folder
in the field's log formats, from its tlog and scenario.yaml (the report's reader,
:func:`gcs_tools.results.analysis.load_run`).

- **MCAP** (Foxglove, Lichtblick, ROS 2 tools), protobuf-encoded with Foxglove's published
  schemas (``foxglove-schemas-protobuf``) through the ``mcap`` writer: per vehicle J
  ``/vehicle_J/location`` (``foxglove.LocationFix``: WGS-84 from the scenario's origin),
  ``/vehicle_J/pose`` (``foxglove.PoseInFrame`` in frame ``ned``: x north, y east, z down, the
  attitude as a quaternion), ``/vehicle_J/errors`` (``auv.Errors`` JSON: ``e_y``, ``e_z``,
  ``e_norm``, ``xi``, ``formation_spread``, m, numeric series for the Plot panel),
  ``/vehicle_J/links`` (``auv.Links`` JSON: the cumulative counters ``lnk_*`` at each
  change); ``/log`` (``foxglove.Log``: the STATUSTEXTs, name ``vehicle_J``). Every sample
  at its simulated time, placed on the wall clock at the mission's start (the tlog's stamps).
  With the navigation's truth in the analysis, ``/vehicle_J/true_pose`` too.
- **GPX / KML / GeoJSON**: one track per vehicle in WGS-84 (and one per vehicle's truth when
  the run has it), altitude in metres (negative below the surface), sampled every
  ``--step`` s (default 1); GPX and GeoJSON carry each point's time.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Iterator, Sequence
from datetime import datetime, timezone
from pathlib import Path
from typing import Any
from xml.sax.saxutils import escape

import numpy as np

from gcs_tools.results.analysis import LINK_VALUES, RunLog, formation_spread, load_run_folder
from gcs_tools.results.replay_data import TRUTH, decimation, statustexts, track_table, with_truth
from scenario.model import Scenario

FORMATS = ("mcap", "gpx", "kml", "geojson")
DEFAULT_STEP = 1.0  # s between the points of a GPX/KML/GeoJSON track
FRAME = "ned"  # the local frame's id in the MCAP poses
_ERRORS_SCHEMA = {
    "title": "auv.Errors", "type": "object",
    "properties": {k: {"type": "number"} for k in
                   ("e_y", "e_z", "e_norm", "xi", "formation_spread")},
}
_LINKS_SCHEMA = {"title": "auv.Links", "type": "object",
                 "properties": {k: {"type": "number"} for k in LINK_VALUES}}


def mission_start_wall(run: RunLog) -> float:
    """Wall time (Unix s) of simulated t = 0: the first reception of the first instant less
    that instant (0 with no simulated telemetry)."""
    span = run.sim_wall_span()
    return span[2] - span[0] if span is not None else 0.0


def _severity_level(severity: int) -> int:
    """foxglove.Log level of a MAV_SEVERITY (0 emergency .. 7 debug)."""
    from foxglove_schemas_protobuf.Log_pb2 import Log

    if severity <= 2:
        return Log.FATAL
    return {3: Log.ERROR, 4: Log.WARNING, 5: Log.INFO, 6: Log.INFO}.get(severity, Log.DEBUG)


def quaternion(roll: float, pitch: float, yaw: float) -> tuple[float, float, float, float]:
    """(x, y, z, w) of the body -> NED rotation R = Rz(yaw) Ry(pitch) Rx(roll), the ZYX
    convention of MAVLink's ATTITUDE and of plant_sim.sensors.euler_to_quaternion (which the
    tools may not import: tests/laws/test_layering.py); Foxglove orders the parts x, y, z, w."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return (sr * cp * cy - cr * sp * sy, cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy, cr * cp * cy + sr * sp * sy)


def _finite(v: float) -> float | None:
    return float(v) if math.isfinite(v) else None


def write_mcap(run: RunLog, sc: Scenario, path: Path) -> int:
    """The MCAP file; the number of messages written."""
    from foxglove_schemas_protobuf.LocationFix_pb2 import LocationFix
    from foxglove_schemas_protobuf.Log_pb2 import Log
    from foxglove_schemas_protobuf.PoseInFrame_pb2 import PoseInFrame
    from mcap.writer import CompressionType, Writer
    from mcap_protobuf.schema import register_schema

    start = mission_start_wall(run)
    ns = lambda t: int(round((start + t) * 1e9))  # noqa: E731
    ts, spread = formation_spread(run.tracks)
    spread_at = dict(zip(np.round(ts * 1e3).astype(np.int64).tolist(), spread.tolist(),
                         strict=True))  # fmt: skip
    count = 0
    with open(path, "wb") as f:
        w = Writer(f, compression=CompressionType.ZSTD)
        w.start(profile="", library="gcs_tools.export")
        schemas = {cls: register_schema(w, cls) for cls in (LocationFix, PoseInFrame, Log)}
        errors_schema = w.register_schema("auv.Errors", "jsonschema",
                                          json.dumps(_ERRORS_SCHEMA).encode())
        links_schema = w.register_schema("auv.Links", "jsonschema",
                                         json.dumps(_LINKS_SCHEMA).encode())

        def channel(topic: str, schema: int, encoding: str = "protobuf") -> int:
            return w.register_channel(topic, encoding, schema)

        log_ch = channel("/log", schemas[Log])
        for j, tr in run.tracks.items():
            if not len(tr.t):
                continue
            table = track_table(tr)
            loc = channel(f"/vehicle_{j}/location", schemas[LocationFix])
            pose = channel(f"/vehicle_{j}/pose", schemas[PoseInFrame])
            err = channel(f"/vehicle_{j}/errors", errors_schema, "json")
            lnk = channel(f"/vehicle_{j}/links", links_schema, "json")
            true = (channel(f"/vehicle_{j}/true_pose", schemas[PoseInFrame])
                    if all(c in table for c in TRUTH) else None)
            last_link: tuple | None = None
            for i, t in enumerate(tr.t.tolist()):
                stamp = ns(t)
                lat, lon, alt = sc.origin.to_geodetic(*tr.pos[i])
                fix = LocationFix(frame_id=f"vehicle_{j}", latitude=lat, longitude=lon,
                                  altitude=alt)
                fix.timestamp.FromNanoseconds(stamp)
                w.add_message(loc, stamp, fix.SerializeToString(), stamp, i)
                w.add_message(pose, stamp, _pose(stamp, tr.pos[i], tr.att[i]), stamp, i)
                if true is not None:
                    p = [table[c][i] for c in TRUTH]
                    w.add_message(true, stamp, _pose(stamp, p, tr.att[i]), stamp, i)
                ms = int(round(t * 1e3))
                e = {"e_y": _finite(tr.e_y[i]), "e_z": _finite(tr.e_z[i]),
                     "e_norm": _finite(tr.e_norm[i]), "xi": _finite(tr.xi[i]),
                     "formation_spread": _finite(spread_at.get(ms, math.nan))}
                w.add_message(err, stamp, json.dumps(e).encode(), stamp, i)
                links = tuple(float(tr.link[n][i]) for n in LINK_VALUES if n in tr.link)
                if links != last_link and any(math.isfinite(v) for v in links):
                    body = {n: _finite(tr.link[n][i]) for n in LINK_VALUES if n in tr.link}
                    w.add_message(lnk, stamp, json.dumps(body).encode(), stamp, i)
                    count += 1
                last_link = links
                count += 3 + (true is not None)
        for k, (t, sysid, severity, text) in enumerate(statustexts(run)):
            stamp = ns(t)
            entry = Log(level=_severity_level(severity), message=text, name=f"vehicle_{sysid}")
            entry.timestamp.FromNanoseconds(stamp)
            w.add_message(log_ch, stamp, entry.SerializeToString(), stamp, k)
            count += 1
        w.finish()
    return count


def _pose(stamp: int, pos: Sequence[float], att: Sequence[float]) -> bytes:
    from foxglove_schemas_protobuf.PoseInFrame_pb2 import PoseInFrame

    msg = PoseInFrame(frame_id=FRAME)
    msg.timestamp.FromNanoseconds(stamp)
    msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = (float(v) for v in pos)
    q = quaternion(*(float(a) if math.isfinite(a) else 0.0 for a in att))
    o = msg.pose.orientation
    o.x, o.y, o.z, o.w = q
    return msg.SerializeToString()


# ---- GPX, KML, GeoJSON ------------------------------------------------------------------


def tracks_geodetic(run: RunLog, sc: Scenario, step: float = DEFAULT_STEP
                    ) -> Iterator[tuple[str, np.ndarray, list[tuple[float, float, float]]]]:
    """(name, t, [(lat, lon, alt)]) of each vehicle's track, then of its truth if any,
    one point every ``step`` s (and the last)."""
    for j, tr in run.tracks.items():
        if not len(tr.t):
            continue
        table = track_table(tr)
        keep = decimation(tr.t, max_samples=10**9, min_step=step)
        yield (f"vehicle {j}", tr.t[keep],
               [sc.origin.to_geodetic(*p) for p in tr.pos[keep].tolist()])
        if all(c in table for c in TRUTH):
            true = np.column_stack([np.asarray(table[c], dtype=float) for c in TRUTH])[keep]
            yield (f"vehicle {j} true", tr.t[keep],
                   [sc.origin.to_geodetic(*p) for p in true.tolist()])


def _iso(wall: float) -> str:
    return datetime.fromtimestamp(wall, tz=timezone.utc).strftime("%Y-%m-%dT%H:%M:%S.%fZ")


def gpx(run: RunLog, sc: Scenario, step: float = DEFAULT_STEP) -> str:
    start = mission_start_wall(run)
    out = ['<?xml version="1.0" encoding="UTF-8"?>',
           '<gpx version="1.1" creator="gcs_tools.export" '
           'xmlns="http://www.topografix.com/GPX/1/1">',
           f"<metadata><name>{escape(sc.name)}</name></metadata>"]
    for name, t, pts in tracks_geodetic(run, sc, step):
        out.append(f"<trk><name>{escape(name)}</name><trkseg>")
        out += [f'<trkpt lat="{lat:.8f}" lon="{lon:.8f}"><ele>{alt:.3f}</ele>'
                f"<time>{_iso(start + ti)}</time></trkpt>"
                for ti, (lat, lon, alt) in zip(t.tolist(), pts, strict=True)]
        out.append("</trkseg></trk>")
    out.append("</gpx>")
    return "\n".join(out) + "\n"


def _path_geodetic(sc: Scenario) -> list[tuple[float, float, float]]:
    from gcs_tools.results.replay_data import path_points

    p = path_points(sc)
    return [sc.origin.to_geodetic(n, e, d) for n, e, d in zip(p["n"], p["e"], p["d"],
                                                                strict=True)]


def kml(run: RunLog, sc: Scenario, step: float = DEFAULT_STEP) -> str:
    def placemark(name: str, pts: list[tuple[float, float, float]]) -> str:
        coords = " ".join(f"{lon:.8f},{lat:.8f},{alt:.3f}" for lat, lon, alt in pts)
        return (f"<Placemark><name>{escape(name)}</name><LineString>"
                "<altitudeMode>absolute</altitudeMode>"
                f"<coordinates>{coords}</coordinates></LineString></Placemark>")

    marks = [placemark(name, pts) for name, _, pts in tracks_geodetic(run, sc, step)]
    marks.append(placemark("reference path", _path_geodetic(sc)))
    return ('<?xml version="1.0" encoding="UTF-8"?>\n'
            '<kml xmlns="http://www.opengis.net/kml/2.2"><Document>'
            f"<name>{escape(sc.name)}</name>\n" + "\n".join(marks) + "\n</Document></kml>\n")


def geojson(run: RunLog, sc: Scenario, step: float = DEFAULT_STEP) -> str:
    start = mission_start_wall(run)
    features: list[dict[str, Any]] = []
    for name, t, pts in tracks_geodetic(run, sc, step):
        features.append({
            "type": "Feature",
            "geometry": {"type": "LineString",
                         "coordinates": [[round(lon, 8), round(lat, 8), round(alt, 3)]
                                         for lat, lon, alt in pts]},
            "properties": {"name": name, "t_s": [round(x, 3) for x in t.tolist()],
                           "coordTimes": [_iso(start + x) for x in t.tolist()]},
        })
    features.append({"type": "Feature", "properties": {"name": "reference path"},
                     "geometry": {"type": "LineString", "coordinates": [
                         [round(lon, 8), round(lat, 8), round(alt, 3)]
                         for lat, lon, alt in _path_geodetic(sc)]}})
    return json.dumps({"type": "FeatureCollection", "features": features}) + "\n"


def export(run_dir: Path, fmt: str, out: Path | None = None,
           step: float = DEFAULT_STEP) -> Path:
    """Write the run folder's export in ``fmt``; the file's path (default
    ``run_dir/telemetry.<fmt>``)."""
    from scenario.loader import load_scenario

    sc = load_scenario(Path(run_dir) / "scenario.yaml")
    run = with_truth(load_run_folder(run_dir, sc), sc.navigation)
    path = Path(out) if out is not None else Path(run_dir) / f"telemetry.{fmt}"
    if fmt == "mcap":
        write_mcap(run, sc, path)
    else:
        text = {"gpx": gpx, "kml": kml, "geojson": geojson}[fmt](run, sc, step)
        path.write_text(text, encoding="utf-8")
    return path


def main(argv: Sequence[str] | None = None) -> int:
    from comms.config import ConfigError
    from gcs_tools.link.argtypes import positive_float

    ap = argparse.ArgumentParser(prog="python -m gcs_tools.export",
                                 description="Export a run folder (its tlog) as MCAP "
                                 "(Foxglove schemas), GPX, KML or GeoJSON.")
    ap.add_argument("run_dir", type=Path, help="a run folder of mission.py")
    ap.add_argument("--format", required=True, choices=FORMATS)
    ap.add_argument("--out", type=Path, help="output file (default RUN_DIR/telemetry.FORMAT)")
    ap.add_argument("--step", type=positive_float, default=DEFAULT_STEP, metavar="S",
                    help=f"GPX/KML/GeoJSON: s between track points (default {DEFAULT_STEP:g})")
    args = ap.parse_args(argv)
    if not (args.run_dir / "telemetry.tlog").is_file():
        print(f"export: {args.run_dir}: no telemetry.tlog (not a run folder?)", file=sys.stderr)
        return 2
    try:
        path = export(args.run_dir, args.format, args.out, args.step)
    except ConfigError as e:
        print(f"export: {args.run_dir / 'scenario.yaml'}: {e}", file=sys.stderr)
        return 2
    except OSError as e:
        print(f"export: {e}", file=sys.stderr)
        return 1
    print(f"{path} ({path.stat().st_size / 1e6:.2f} MB)")
    return 0

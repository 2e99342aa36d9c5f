"""``replay.html``: an interactive replay of a run in the browser, one self-contained file
that works offline (no network fetch: the Plotly bundle, the page's script and the data are
all inside it).

The data is :func:`gcs_tools.results.replay_data.replay_data` of the run's analysis (the tlog alone,
as the report's); the drawing is Plotly's (plotly.js, the bundle that the ``plotly`` Python
package ships for offline use), driven by ``replay_assets/replay.js``. The bundle (4.8 MB)
is stored gzip-compressed and base64-encoded (2.0 MB) and unpacked by the browser's own
``DecompressionStream`` before it runs, so each run folder carries 2 MB instead of 5.

``python -m gcs_tools.replay DIR [DIR ...]`` rebuilds the replay of run folders (the report
does it too: ``python -m gcs_tools.report DIR``); ``--index SWEEP_DIR`` writes
``SWEEP_DIR/index.html`` linking the replays of the runs under it.
"""

from __future__ import annotations

import argparse
import base64
import gzip
import hashlib
import html
import importlib.util
import json
import os
import sys
from collections.abc import Sequence
from functools import lru_cache
from pathlib import Path
from typing import Any

from gcs_tools.results.analysis import RunLog
from gcs_tools.results.replay_data import replay_data, with_truth
from scenario.model import Scenario

ASSETS = Path(__file__).with_name("replay_assets")
FILE_NAME = "replay.html"

_PAGE = """<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8">
<meta name="viewport" content="width=device-width, initial-scale=1">
<link rel="icon" href="data:,">
<title>{title}</title>
<style>
body {{ font-family: sans-serif; margin: 8px; font-size: 13px; }}
#controls {{ display: flex; gap: 8px; align-items: center; margin: 4px 0; }}
#slider {{ flex: 1; }}
#grid {{ display: grid; grid-template-columns: 1fr 1fr; gap: 6px; }}
#map {{ grid-row: span 2; height: 660px; }}
.plot {{ height: 328px; }}
table {{ border-collapse: collapse; }} td, th {{ padding: 1px 8px; text-align: right; }}
#texts {{ font-family: monospace; white-space: pre; color: #444; }}
</style></head><body>
<div id="title"></div>
<div id="controls"><button id="play">play</button>
<label>speed <select id="speed"><option>1</option><option>2</option><option>5</option>
<option selected>10</option><option>20</option><option>50</option><option>100</option>
</select> x</label><input id="slider" type="range" min="0" max="0" step="0.1" value="0">
<span id="time"></span></div>
<div id="status"></div>
<div id="grid"><div id="map"></div><div id="shape" class="plot"></div>
<div id="errors" class="plot"></div>
<div id="depth" class="plot"></div><div id="links" class="plot"></div></div>
<table id="readout"><thead><tr><th>vehicle</th><th>north (m)</th><th>east (m)</th>
<th>down (m)</th><th>|e| (m)</th><th>xi (m)</th><th>nav error (m)</th></tr></thead>
<tbody></tbody></table>
<div id="texts"></div>
<script id="replay-data" type="application/json">{data}</script>
<script id="plotly-gz" type="application/octet-stream">{plotly}</script>
<script>{script}</script>
<script>
(async () => {{
  const b64 = document.getElementById("plotly-gz").textContent.trim();
  const bytes = Uint8Array.from(atob(b64), (c) => c.charCodeAt(0));
  const stream = new Blob([bytes]).stream().pipeThrough(new DecompressionStream("gzip"));
  const code = await new Response(stream).text();
  const s = document.createElement("script");
  s.textContent = code;
  document.head.appendChild(s);
  startReplay(JSON.parse(document.getElementById("replay-data").textContent));
}})();
</script>
</body></html>
"""


BUNDLE_CACHE = Path(__file__).with_name("__pycache__")
"""Where :func:`plotly_bundle` keeps the packed bundle between runs (beside the compiled
modules, as the plant keeps its numba kernels), one file per plotly.js content."""


def _plotly_js() -> bytes:
    """The plotly.js file of the ``plotly`` package, read without importing the package (its
    import is a tenth of a second of the report)."""
    spec = importlib.util.find_spec("plotly")
    for folder in (spec.submodule_search_locations or []) if spec is not None else []:
        path = Path(folder) / "package_data" / "plotly.min.js"
        if path.is_file():
            return path.read_bytes()
    from plotly.offline import get_plotlyjs  # another layout: plotly's own accessor

    return get_plotlyjs().encode("utf-8")


@lru_cache(maxsize=1)
def plotly_bundle(cache: Path | None = BUNDLE_CACHE) -> str:
    """plotly.js of the pinned ``plotly`` package, gzip-compressed and base64-encoded.

    Packing it took 0.16 s of CPU in every report (bench/README.md, "fifth session"), for the
    same bytes every time: it is kept in ``cache`` (None: not kept), named by the hash of
    plotly.js, and written atomically (parallel sweep runs may race for it). A cache that cannot
    be read or written is only slower."""
    js = _plotly_js()
    name = f"plotly-{hashlib.sha256(js).hexdigest()[:20]}.gz.b64"
    if cache is not None:
        try:
            return (cache / name).read_text(encoding="ascii")
        except OSError:
            pass
    packed = base64.b64encode(gzip.compress(js, compresslevel=6, mtime=0)).decode("ascii")
    if cache is not None:
        try:
            cache.mkdir(exist_ok=True)
            tmp = cache / f"{name}.{os.getpid()}.tmp"
            tmp.write_text(packed, encoding="ascii")
            os.replace(tmp, cache / name)
        except OSError:
            pass
    return packed


def _json_in_html(data: Any) -> str:
    """JSON safe inside a <script> element ("</" would end it)."""
    return json.dumps(data, separators=(",", ":"), allow_nan=False).replace("</", "<\\/")


def page(data: dict[str, Any], title: str) -> str:
    """The whole page for ``data`` (a dict of :func:`replay_data`; with ``live`` set to a
    URL the page polls it for fresh data every second)."""
    return _PAGE.format(title=html.escape(title), data=_json_in_html(data),
                        plotly=plotly_bundle(),
                        script=(ASSETS / "replay.js").read_text(encoding="utf-8"))


def write_replay(run: RunLog, sc: Scenario, out_dir: Path) -> Path:
    """``out_dir/replay.html`` of a run; its path."""
    path = Path(out_dir) / FILE_NAME
    data = replay_data(with_truth(run, sc.navigation), sc)
    path.write_text(page(data, f"replay: {sc.name}"), encoding="utf-8")
    return path


def _figure(summary: dict[str, Any], *keys: str) -> str:
    value: Any = summary
    for k in keys:
        value = value.get(k) if isinstance(value, dict) else None
    return "-" if value is None else (f"{value:.3g}" if isinstance(value, float) else str(value))


def write_index(sweep_dir: Path) -> Path:
    """``sweep_dir/index.html``: a table of the run folders under ``sweep_dir`` that have a
    replay (relative links, so the folder can be moved), with a few of their figures."""
    sweep_dir = Path(sweep_dir)
    rows = []
    for replay in sorted(sweep_dir.rglob(FILE_NAME)):
        run = replay.parent
        try:
            summary = json.loads((run / "summary.json").read_text(encoding="utf-8"))
        except (OSError, ValueError):
            summary = {}
        rel, name = replay.relative_to(sweep_dir).as_posix(), run.relative_to(sweep_dir).as_posix()
        cells = [f'<a href="{html.escape(rel)}">{html.escape(name)}</a>',
                 html.escape(str(summary.get("status", "-"))),
                 _figure(summary, "formation", "final_error_m"),
                 _figure(summary, "formation", "settle_time_s"),
                 _figure(summary, "link", "loss_ratio")]
        rows.append("<tr>" + "".join(f"<td>{c}</td>" for c in cells) + "</tr>")
    body = "\n".join(rows) or '<tr><td colspan="5">no run folder with a replay.html</td></tr>'
    path = sweep_dir / "index.html"
    path.write_text(
        "<!DOCTYPE html><html lang=\"en\"><head><meta charset=\"utf-8\"><title>runs of "
        f"{html.escape(sweep_dir.name)}</title><style>body{{font-family:sans-serif}} td,th"
        "{padding:2px 10px}</style></head><body>"
        f"<h3>{len(rows)} runs of {html.escape(sweep_dir.name)}</h3><table><tr><th>run</th>"
        "<th>status</th><th>final formation error (m)</th><th>formation settled after (s)"
        f"</th><th>loss ratio</th></tr>\n{body}\n</table></body></html>\n", encoding="utf-8")
    return path


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m gcs_tools.replay",
                                 description="Write replay.html of run folders from their "
                                 "tlog and scenario.yaml, or a sweep's index page.")
    ap.add_argument("run_dirs", nargs="*", type=Path, help="run folders of mission.py")
    ap.add_argument("--index", type=Path, metavar="SWEEP_DIR",
                    help="write SWEEP_DIR/index.html linking the replays under it")
    args = ap.parse_args(argv)
    if not args.run_dirs and args.index is None:
        ap.error("give run folders or --index SWEEP_DIR")
    from comms.config import ConfigError
    from gcs_tools.results.analysis import load_run_folder
    from scenario.loader import load_scenario

    for d in args.run_dirs:
        try:
            sc = load_scenario(d / "scenario.yaml")
            path = write_replay(load_run_folder(d, sc), sc, d)
        except (ConfigError, OSError) as e:
            print(f"replay: {d}: {e}", file=sys.stderr)
            return 2 if isinstance(e, ConfigError) else 1
        print(f"{path} ({path.stat().st_size / 1e6:.2f} MB)")
    if args.index is not None:
        print(write_index(args.index))
    return 0

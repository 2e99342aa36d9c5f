"""A headless Chromium driven over the DevTools protocol, for the browser tests.

The distribution's Chromium (``apt-get install -y chromium``; .ci/run installs it) starts with a
fresh profile, no network services of its own (no background networking, component updates,
sync, QUIC) and ``--remote-debugging-port=0``: it picks a free port and writes it into
``DevToolsActivePort`` in the profile folder, so no fixed port is used. One page target is
driven over its WebSocket (``websocket-client``): commands with ids, events collected as
they come (console messages, exceptions, log entries, network requests).
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import tempfile
import time
import urllib.request
from pathlib import Path
from typing import Any

import pytest

from gcs_tools.run.processes import die_with_parent

CHROMIUM_NAMES = ("chromium", "chromium-browser")
START_TIMEOUT = 30.0  # wall s for Chromium to write its DevTools port
INSTALL = "apt-get update && apt-get install -y chromium"


def chromium_path() -> str | None:
    for name in CHROMIUM_NAMES:
        found = shutil.which(name)
        if found:
            return found
    return None


def require_chromium() -> str:
    """Chromium's path; outside CI a missing Chromium skips the test (saying how to install
    it), under CI=true it fails: CI installs it (.ci/run)."""
    path = chromium_path()
    if path is None:
        if os.environ.get("CI") == "true":
            pytest.fail(f"Chromium is not installed (CI=true): {INSTALL}")
        pytest.skip(f"Chromium is not installed: {INSTALL}")
    try:
        import websocket  # noqa: F401  (websocket-client, a test dependency)
    except ImportError:
        pytest.fail("websocket-client is missing: pip install -e '.[test]'")
    return path


class Browser:
    """A headless Chromium with one page (a context manager: killed and its profile removed
    on exit)."""

    def __init__(self, chromium: str) -> None:
        self.profile = Path(tempfile.mkdtemp(prefix="chromium-test-"))
        self.proc = subprocess.Popen(
            [chromium, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
             "--no-first-run", "--disable-background-networking", "--disable-component-update",
             "--disable-sync", "--disable-dev-shm-usage", "--remote-debugging-port=0",
             "--remote-allow-origins=*", f"--user-data-dir={self.profile}",
             "--window-size=1400,1100", "about:blank"],
            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, start_new_session=True,
            preexec_fn=die_with_parent(signal.SIGKILL))
        self.events: list[dict[str, Any]] = []
        self._next = 0
        self.ws: Any = None
        try:
            port = self._port()
            with urllib.request.urlopen(f"http://127.0.0.1:{port}/json/list", timeout=10) as r:
                pages = [t for t in json.load(r) if t.get("type") == "page"]
            import websocket

            self.ws = websocket.create_connection(pages[0]["webSocketDebuggerUrl"],
                                                  timeout=30, suppress_origin=True)
            for domain in ("Runtime", "Log", "Network", "Page"):
                self.call(f"{domain}.enable")
        except BaseException:
            self.close()  # no Chromium left behind by a failed start
            raise

    def _port(self) -> int:
        marker = self.profile / "DevToolsActivePort"
        deadline = time.monotonic() + START_TIMEOUT
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                err = self.proc.stderr.read().decode(errors="replace") if self.proc.stderr else ""
                raise RuntimeError(f"Chromium exited with {self.proc.returncode}: {err[-2000:]}")
            if marker.exists():
                text = marker.read_text().split()
                if text:
                    return int(text[0])
            time.sleep(0.1)
        raise RuntimeError(f"Chromium wrote no DevToolsActivePort within {START_TIMEOUT:g} s")

    def call(self, method: str, **params: Any) -> dict[str, Any]:
        """One DevTools command; its result (events meanwhile are kept in ``events``)."""
        self._next += 1
        ident = self._next
        self.ws.send(json.dumps({"id": ident, "method": method, "params": params}))
        while True:
            msg = json.loads(self.ws.recv())
            if msg.get("id") == ident:
                if "error" in msg:
                    raise RuntimeError(f"{method}: {msg['error']}")
                return msg.get("result", {})
            if "method" in msg:
                self.events.append(msg)

    def evaluate(self, expression: str) -> Any:
        """The value of a JavaScript expression in the page (promises awaited)."""
        res = self.call("Runtime.evaluate", expression=expression, returnByValue=True,
                        awaitPromise=True)
        if "exceptionDetails" in res:
            raise RuntimeError(f"{expression}: {res['exceptionDetails']}")
        return res["result"].get("value")

    def wait_for(self, expression: str, timeout: float = 30.0) -> Any:
        """Poll an expression until it is truthy; its value (AssertionError on timeout)."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            value = self.evaluate(expression)
            if value:
                return value
            time.sleep(0.2)
        raise AssertionError(f"{expression} still false after {timeout:g} s; console: "
                             f"{self.errors()}")

    def errors(self) -> list[str]:
        """Console errors, uncaught exceptions and error log entries seen so far."""
        out = []
        for ev in self.events:
            m, p = ev["method"], ev.get("params", {})
            if m == "Runtime.exceptionThrown":
                out.append(json.dumps(p.get("exceptionDetails", {}))[:500])
            elif m == "Runtime.consoleAPICalled" and p.get("type") in ("error", "assert"):
                out.append(" ".join(str(a.get("value", a.get("description")))
                                    for a in p.get("args", [])))
            elif m == "Log.entryAdded" and p.get("entry", {}).get("level") == "error":
                out.append(p["entry"].get("text", ""))
        return out

    def requests(self) -> list[str]:
        """URLs of every request the page made."""
        return [ev["params"]["request"]["url"] for ev in self.events
                if ev["method"] == "Network.requestWillBeSent"]

    def screenshot(self, path: Path, width: int = 1400, height: int = 1100) -> None:
        import base64

        self.call("Emulation.setDeviceMetricsOverride", width=width, height=height,
                  deviceScaleFactor=1, mobile=False)
        data = self.call("Page.captureScreenshot", format="png")["data"]
        Path(path).write_bytes(base64.b64decode(data))

    def close(self) -> None:
        if self.ws is not None:
            try:
                self.ws.close()
            except Exception:  # noqa: BLE001 - closing a socket that may already be gone
                pass
        if self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGKILL)
        self.proc.wait(timeout=10)
        shutil.rmtree(self.profile, ignore_errors=True)

    def __enter__(self) -> Browser:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def screenshot_replay(replay: Path, out: Path, t: float | None = None) -> dict[str, Any]:
    """A PNG of a replay.html with its slider at ``t`` (default: the end); the positions
    the page shows then."""
    chromium = chromium_path()
    if chromium is None:
        raise SystemExit(f"Chromium is not installed: {INSTALL}")
    with Browser(chromium) as b:
        b.call("Page.navigate", url=Path(replay).resolve().as_uri())
        b.wait_for("window.replay && window.replay.ready", 60)
        end = b.evaluate("window.replay.range()[1]")
        b.evaluate(f"window.replay.setTime({end if t is None else t})")
        time.sleep(0.5)
        b.screenshot(out)
        return b.evaluate("window.replay.positions()")


if __name__ == "__main__":  # python -m tests.helpers.browser REPLAY.html OUT.png [T]
    import sys

    print(screenshot_replay(Path(sys.argv[1]), Path(sys.argv[2]),
                            float(sys.argv[3]) if len(sys.argv) > 3 else None))

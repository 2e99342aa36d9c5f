"""One run of a sweep, on whichever machine executes it (a Dask worker, or this process).

:func:`run` is the Dask task: it runs ``gcs_tools/mission.py`` in a temporary folder under the
worker's own directory (no shared file system is assumed), measures the run's figures there
(:func:`figures`) and returns its row and the whole run folder as a tar.gz, which the client
unpacks into its ``--out``.  A run announces its start as an event on the sweep's topic
(``Worker.log_event``), so the client can count how often a run was started: more than once
means a worker died with it and the scheduler gave it to another one.

mission.py is started in its own session (a terminal's Ctrl-C reaches only the sweep, which
then stops the runs in order) through :func:`main`, which asks the kernel to send it SIGTERM
when the thread that started it dies (``PR_SET_PDEATHSIG``): a worker killed mid-run takes its
mission.py (which stops its plant and autopilots on SIGTERM) with it.  :func:`stop` (run on
every worker by the client on SIGTERM/SIGINT) stops a sweep's running missions and makes its
queued runs return at once, marked not run.
"""

from __future__ import annotations

import contextlib
import ctypes
import io
import json
import math
import os
import shutil
import signal
import subprocess
import sys
import tarfile
import tempfile
import threading
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from comms import busy_wait
from gcs_tools.run.launch import REPO_ROOT, child_env

MISSION = REPO_ROOT / "gcs_tools" / "mission.py"
FIGURES = ("final_cross_track_m", "formation_error_m", "formation_speed_m_s", "loss_ratio",
           "real_time_factor")
SETUP_RETRIES = 2  # re-runs of a run that failed in its set-up, before its clock ran
# --ports auto picks free ports before the children bind them: on a busy machine another program
# can take one in between; and on a loaded machine a plant can take longer to answer than the
# GCS waits to connect or arm.  Neither is a property of the run: run it again.
PORT_TAKEN = "Address already in use"
SETUP_FAILURES = (PORT_TAKEN, "connect failed:", "launch failed:")
STOP_GRACE = 20.0  # wall s a stopped mission.py gets to stop its children before SIGKILL
POLL = 0.25  # wall s between looks at a running mission.py
NOT_RUN = "not run"
STOPPED = "stopped"
PR_SET_PDEATHSIG = 1

_lock = threading.Lock()
_running: dict[str, set[subprocess.Popen[bytes]]] = {}  # sweep id -> its mission.py processes
_stopped: set[str] = set()


def figures(run_dir: Path, window: float) -> dict[str, Any]:
    """The figures of one run (gcs_tools.sweeps.sweep's docstring), None where they cannot be
    computed; the end window is the run's last ``window`` s. Also ``settle_time_s`` (when the
    formation error and every cross-track error have settled: gcs_tools.results.analysis's
    thresholds; None: never) and ``window_start_s``; the end-window figures stay None, and
    ``unsettled`` says why, when the window starts before that."""
    from gcs_tools.results.analysis import (
        CROSS_TRACK_SETTLED,
        FORMATION_SETTLED,
        formation_error,
        formation_speed,
        load_tracks,
        settle_time,
    )
    from scenario.loader import load_scenario

    out: dict[str, Any] = dict.fromkeys(FIGURES)
    sc = load_scenario(run_dir / "scenario.yaml")
    tracks = {j: tr for j, tr in load_tracks(str(run_dir / "telemetry.tlog"), sc).items()
              if len(tr.t)}
    if tracks:
        end = min(float(tr.t[-1]) for tr in tracks.values())
        t0 = end - window
        out["final_cross_track_m"] = max(float(tr.e_norm[-1]) for tr in tracks.values())
        ts, spread = formation_error(tracks)
        # The end window measures the settled formation: a run whose formation or a vehicle's
        # cross-track error settles only after the window starts would mix the approach into
        # its figures (a run too short to settle gives figures that do not follow the loss),
        # so those figures are left empty and the row says why.
        settle = max([settle_time(ts, spread, FORMATION_SETTLED),
                      *(tr.settle_time(CROSS_TRACK_SETTLED) for tr in tracks.values())])
        out["settle_time_s"] = round(settle, 3) if math.isfinite(settle) else None
        out["window_start_s"] = round(t0, 3)
        if settle <= t0:
            sel = spread[ts >= t0] if len(ts) else spread
            out["formation_error_m"] = float(np.max(sel)) if len(sel) else None
            speed = formation_speed(tracks, t0, end)
            out["formation_speed_m_s"] = speed if math.isfinite(speed) else None
        else:
            when = ("not settled by the end" if not math.isfinite(settle)
                    else f"settled at t = {settle:.1f} s")
            out["unsettled"] = (f"{when}; the end window starts at t = {t0:.1f} s: no "
                                "end-window figures")
    try:
        summary = json.loads((run_dir / "summary.json").read_text())
    except (OSError, ValueError):
        summary = {}
    out["loss_ratio"] = (summary.get("link") or {}).get("loss_ratio")
    out["real_time_factor"] = (summary.get("wall") or {}).get("real_time_factor")
    return out


def pack(folder: Path) -> bytes:
    """``folder``'s files as a tar.gz (names relative to it)."""
    buf = io.BytesIO()
    with tarfile.open(fileobj=buf, mode="w:gz", compresslevel=6) as tar:
        for path in sorted(folder.rglob("*")):
            tar.add(path, arcname=str(path.relative_to(folder)), recursive=False)
    return buf.getvalue()


def unpack(archive: bytes, folder: Path) -> None:
    """Extract a :func:`pack` archive into ``folder`` (refusing paths that leave it)."""
    folder.mkdir(parents=True, exist_ok=True)
    with tarfile.open(fileobj=io.BytesIO(archive), mode="r:gz") as tar:
        tar.extractall(folder, filter="data")


def _worker() -> Any:
    """The Dask worker running this task, or None outside one."""
    try:
        from distributed import get_worker

        return get_worker()
    except (ImportError, ValueError):
        return None


def _register(sweep: str, proc: subprocess.Popen[bytes] | None) -> bool:
    """Note ``proc`` as running for ``sweep`` (None: just ask); False once the sweep stopped."""
    with _lock:
        if sweep in _stopped:
            return False
        if proc is not None:
            _running.setdefault(sweep, set()).add(proc)
        return True


def _unregister(sweep: str, proc: subprocess.Popen[bytes]) -> None:
    with _lock:
        _running.get(sweep, set()).discard(proc)


def stop(sweep: str) -> int:
    """Stop ``sweep``'s runs in this process: SIGTERM to every running mission.py (each then
    stops its own children), and every run not started yet returns not run.  The number of
    missions signalled."""
    with _lock:
        _stopped.add(sweep)
        procs = list(_running.get(sweep, ()))
    for proc in procs:
        with contextlib.suppress(ProcessLookupError):
            proc.send_signal(signal.SIGTERM)
    return len(procs)


def _mission(argv: Sequence[str], log: Path, env: dict[str, str], sweep: str,
             timeout: float) -> int | str:
    """Run mission.py to its end; its exit code, 'timeout' or STOPPED."""
    with open(log, "wb") as out:
        proc = subprocess.Popen(
            [sys.executable, "-m", "gcs_tools.sweeps.task", str(os.getpid()), *argv],
            cwd=log.parent, stdin=subprocess.DEVNULL, stdout=out, stderr=subprocess.STDOUT,
            env=env, start_new_session=True)
    if not _register(sweep, proc):  # stopped between the look before and the start
        proc.send_signal(signal.SIGTERM)
    deadline = time.monotonic() + timeout
    outcome: int | str | None = None
    try:
        while outcome is None:
            try:
                code = proc.wait(POLL)
            except subprocess.TimeoutExpired:
                if time.monotonic() > deadline:
                    proc.send_signal(signal.SIGTERM)
                    outcome = "timeout"
                continue
            outcome = code if _register(sweep, None) else STOPPED
    finally:
        if proc.poll() is None:  # an exception above: the mission must not outlive the task
            proc.send_signal(signal.SIGTERM)
        try:  # a signalled mission.py stops its plant and autopilots; give it the time
            proc.wait(STOP_GRACE)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
        _unregister(sweep, proc)
    return outcome


def run(job: dict[str, Any]) -> dict[str, Any]:
    """Run one sweep job (keys: sweep, tag, scenario, extra, window, parallel, timeout) in a
    temporary folder; its row, plus ``archive`` (the run folder as tar.gz)."""
    sweep, tag = job["sweep"], job["tag"]
    worker = _worker()
    address = worker.address if worker is not None else "local"
    row: dict[str, Any] = {"worker": address}
    if not _register(sweep, None):
        return {"row": {**row, "exit_status": NOT_RUN}, "archive": None}
    if worker is not None:
        worker.log_event(f"sweep-{sweep}", {"tag": tag, "worker": address})
    base = Path(worker.local_directory) if worker is not None else None
    env = {**os.environ, **child_env(), "PYTHONUNBUFFERED": "1"}
    extra = list(job["extra"])
    if job["parallel"]:
        # Other runs share the machine: a busy-waiting process (comms.busy_wait) takes
        # the CPU they need, and each run would pin its plant to the same CPU.
        for name, value in busy_wait.OFF.items():
            env.setdefault(name, value)
        extra.append("--no-pin")
    t0 = time.monotonic()
    with tempfile.TemporaryDirectory(prefix=f"sweep-{tag}-", dir=base) as tmp:
        src = Path(tmp) / f"{tag}.yaml"
        src.write_text(yaml.safe_dump(job["scenario"], sort_keys=False))
        run_dir = Path(tmp) / tag
        log = Path(tmp) / "sweep-mission.out"
        for retry in range(SETUP_RETRIES + 1):
            if retry:
                shutil.rmtree(run_dir, ignore_errors=True)
            status = _mission([str(MISSION), str(src), "--out", str(run_dir), "--ports", "auto",
                               "--quiet", *extra], log, env, sweep, job["timeout"])
            text = log.read_text(errors="replace")
            if (status in (0, STOPPED) or retry == SETUP_RETRIES
                    or not any(f in text for f in SETUP_FAILURES)):
                break
        row.update(exit_status=status, setup_retries=retry,
                   wall_s=round(time.monotonic() - t0, 2))
        run_dir.mkdir(exist_ok=True)
        if status != 0:
            (run_dir / "sweep-error.txt").write_text(text)
        if status != STOPPED:
            try:
                row.update(figures(run_dir, job["window"]))
            except Exception as e:  # a run that left no usable tlog: its row says so
                row["error"] = f"{type(e).__name__}: {e}"
        return {"row": row, "archive": pack(run_dir)}


def main(argv: Sequence[str]) -> None:
    """``python -m gcs_tools.sweeps.task PARENT_PID MISSION ARGS...``: exec mission.py so that
    it gets SIGTERM when the thread that started it dies (Linux; elsewhere just exec)."""
    parent, args = int(argv[0]), list(argv[1:])
    with contextlib.suppress(OSError, AttributeError):
        ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGTERM, 0, 0, 0)
    if os.getppid() != parent:  # the parent died before the request above took effect
        sys.exit(143)
    os.execv(sys.executable, [sys.executable, *args])


if __name__ == "__main__":
    main(sys.argv[1:])

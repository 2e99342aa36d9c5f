"""Sweeps on a real Dask cluster on this machine: a scheduler and two workers started with the
standard ``dask scheduler`` / ``dask worker`` commands, each in its own empty folder, on free
ports; and a sweep that is sent SIGTERM.  Everything started here is stopped here."""

from __future__ import annotations

import contextlib
import csv
import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import psutil
import pytest

from gcs_tools.run.ports import PortAllocator
from tests.helpers.e2e import lean_pair

DASK = [sys.executable, "-m", "dask"]  # the `dask` command of this Python
RUN_FILES = ("telemetry.tlog", "telemetry.csv", "summary.json", "mission.log", "plant.log",
             "autopilot-1.log", "autopilot-2.log", "scenario.yaml", "sweep-row.json")


class Cluster:
    """A scheduler and its workers, each a process group of its own."""

    def __init__(self, tmp: Path) -> None:
        self.tmp = tmp
        self.address = f"tcp://127.0.0.1:{PortAllocator().tcp()}"
        self.procs: list[subprocess.Popen[bytes]] = []
        self.workers: list[subprocess.Popen[bytes]] = []

    def _start(self, name: str, argv: list[str]) -> subprocess.Popen[bytes]:
        folder = self.tmp / name
        folder.mkdir(parents=True)
        with open(self.tmp / f"{name}.log", "wb") as log:
            proc = subprocess.Popen(argv, cwd=folder, stdin=subprocess.DEVNULL, stdout=log,
                                    stderr=subprocess.STDOUT, start_new_session=True)
        self.procs.append(proc)
        return proc

    def start(self, workers: int) -> None:
        host, port = self.address.removeprefix("tcp://").split(":")
        self._start("scheduler", [*DASK, "scheduler", "--host", host, "--port", port,
                                  "--no-dashboard"])
        for k in range(workers):
            self.workers.append(self._start(f"worker{k + 1}", [*DASK, "worker", self.address]))
        from distributed import Client

        with Client(self.address, timeout=60) as client:
            client.wait_for_workers(workers, timeout=120)

    def worker_addresses(self) -> dict[int, str]:
        """Popen pid of each `dask worker` -> its worker's address."""
        from distributed import Client

        with Client(self.address, timeout=30) as client:
            by_pid = {pid: a for a, pid in client.run(os.getpid).items()}
        out = {}
        for proc in self.workers:
            pids = [proc.pid] + [c.pid for c in psutil.Process(proc.pid).children(True)]
            out[proc.pid] = next(by_pid[p] for p in pids if p in by_pid)
        return out

    def stop(self) -> None:
        for proc in reversed(self.procs):
            with contextlib.suppress(ProcessLookupError):
                os.killpg(proc.pid, signal.SIGTERM)
        for proc in reversed(self.procs):
            try:
                proc.wait(20)
            except subprocess.TimeoutExpired:
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(proc.pid, signal.SIGKILL)
                proc.wait(10)

    def logs(self) -> str:
        return "\n".join(f"--- {p.name}\n{p.read_text()[-2000:]}"
                         for p in sorted(self.tmp.glob("*.log")))


@contextlib.contextmanager
def cluster(tmp: Path, workers: int = 2) -> Iterator[Cluster]:
    c = Cluster(tmp)
    try:
        c.start(workers)
        yield c
    finally:
        c.stop()


def _sweep(out: Path, *extra: str, latencies: str = "0,0.2") -> list[str]:
    """A sweep of 10 s runs of tests.helpers.e2e.lean_pair (two vehicles: a mission, a plant
    and two autopilots per run) over loss and latency."""
    return [sys.executable, "-m", "gcs_tools.sweep", str(lean_pair(out.parent)), "--set",
            "comms.loss.p=0,0.5", "--set", f"comms.latency={latencies}", "--duration", "10",
            "--out", str(out), *extra]


def _rows(out: Path) -> list[dict[str, str]]:
    with open(out / "sweep.csv") as f:
        return list(csv.DictReader(f))


def _mission_descendants(pid: int) -> list[psutil.Process]:
    """The missions among ``pid``'s descendants. A mission's child forked but not yet exec'd
    still shows the mission's command line: one whose parent is a mission is not counted."""
    out = []
    try:
        procs = psutil.Process(pid).children(recursive=True)
    except psutil.Error:
        return []
    for c in procs:
        try:
            if ("gcs_tools/mission.py" in " ".join(c.cmdline())
                    and "gcs_tools/mission.py" not in " ".join(c.parent().cmdline())):
                out.append(c)
        except (psutil.Error, AttributeError):  # gone meanwhile (parent() may be None)
            continue
    return out


def _alive(procs: list[psutil.Process]) -> list[str]:
    return [" ".join(p.cmdline())[:120] for p in procs
            if p.is_running() and p.status() != psutil.STATUS_ZOMBIE]


@pytest.mark.e2e
def test_two_worker_cluster_runs_a_2x2_sweep(tmp_path):
    """Every run folder comes back from the workers into --out; sweep.csv names both."""
    out = tmp_path / "out"
    with cluster(tmp_path / "cluster") as c:
        proc = subprocess.run(_sweep(out, "--cluster", c.address, "--no-plots",
                                     "--plot", "loss_ratio"), cwd=tmp_path,
                              capture_output=True, text=True, timeout=900)
        assert proc.returncode == 0, proc.stdout + proc.stderr + c.logs()
        addresses = set(c.worker_addresses().values())
    rows = _rows(out)
    assert len(rows) == 4
    assert {(r["comms.loss.p"], r["comms.latency"]) for r in rows} == {
        ("0", "0"), ("0", "0.2"), ("0.5", "0"), ("0.5", "0.2")}
    assert {r["worker"] for r in rows} == addresses and len(addresses) == 2
    for r in rows:
        assert r["exit_status"] == "0" and r["attempts"] == "1"
        assert float(r["wall_s"]) > 0
        for name in RUN_FILES:
            assert (out / "runs" / r["run"] / name).stat().st_size > 0, (r["run"], name)
        loss = float(r["loss_ratio"])  # the swept value reached the run on the worker
        assert loss == 0.0 if r["comms.loss.p"] == "0" else 0.3 < loss < 0.7
    for k in (1, 2):  # nothing of a run stays in the worker's own folder
        assert not list((tmp_path / "cluster" / f"worker{k}").rglob("telemetry.tlog"))
    assert "each run takes 2 CPU(s)" in proc.stdout  # 2-CPU workers: one run at a time
    summary = list(csv.DictReader(open(out / "sweep_summary.csv")))
    assert len(summary) == 4 and all(s["runs"] == "1" for s in summary)
    # 10 s runs never settle: no formation figures; the loss ratio is the heatmap
    assert (out / "sweep_loss_ratio_heatmap.png").stat().st_size > 1000
    report = (out / "sweep_report.md").read_text()
    assert "sweep_loss_ratio_heatmap.png" in report and "| comms.loss.p |" in report


@pytest.mark.e2e
def test_killed_worker_run_is_retried_on_the_other(tmp_path):
    """SIGKILL to a worker (nanny and worker process) while its run goes on: the run is
    started again on the other worker, the row counts 2 attempts and names the dead worker,
    and the dead worker's mission, plant and autopilots are gone."""
    out = tmp_path / "out"
    with cluster(tmp_path / "cluster") as c:
        addresses = c.worker_addresses()
        victim = c.workers[0]
        # Two runs, one per worker: the victim's is the one retried.
        sweep = subprocess.Popen(_sweep(out, "--cluster", c.address, "--no-report",
                                        latencies="0"), cwd=tmp_path,
                                 stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        try:
            deadline = time.monotonic() + 300
            doomed: list[psutil.Process] = []
            while len(doomed) < 4 and time.monotonic() < deadline:  # mid-run: mission.py,
                time.sleep(0.2)  # its plant and its 2 autopilots are up
                doomed = _mission_descendants(victim.pid)[:1]
                with contextlib.suppress(psutil.Error, IndexError):
                    doomed += doomed[0].children(recursive=True)
            assert len(doomed) >= 4, "no run started on the first worker"
            os.killpg(victim.pid, signal.SIGKILL)
            stdout, _ = sweep.communicate(timeout=900)
        finally:
            if sweep.poll() is None:
                sweep.send_signal(signal.SIGTERM)
                sweep.communicate(timeout=120)
        assert sweep.returncode == 0, stdout + c.logs()
        gone_by = time.monotonic() + 30  # SIGTERM from the kernel; mission.py stops the rest
        while _alive(doomed) and time.monotonic() < gone_by:
            time.sleep(0.5)
        assert not _alive(doomed)
    rows = _rows(out)
    assert len(rows) == 2 and all(r["exit_status"] == "0" for r in rows), rows
    retried = [r for r in rows if r["attempts"] != "1"]
    assert len(retried) == 1, rows
    assert retried[0]["attempts"] == "2"
    assert retried[0]["retried_from"] == addresses[victim.pid]
    assert retried[0]["worker"] == addresses[c.workers[1].pid]
    assert (out / "runs" / retried[0]["run"] / "telemetry.tlog").stat().st_size > 0
    assert "(2 attempts)" in stdout


@pytest.mark.e2e
def test_sigterm_stops_the_runs_and_writes_not_run_rows(tmp_path):
    """SIGTERM to a local sweep mid-run: it exits 143 within its bound, no process it
    started is left, and sweep.csv has every row, the interrupted ones marked stopped and
    the one not started not run."""
    out = tmp_path / "out"
    argv = [sys.executable, "-m", "gcs_tools.sweep", str(lean_pair(tmp_path)), "--set",
            "comms.loss.p=0,0.1,0.2", "--jobs", "2", "--no-report", "--out", str(out)]
    sweep = subprocess.Popen(argv, cwd=tmp_path, stdout=subprocess.PIPE,
                             stderr=subprocess.STDOUT, text=True)
    try:
        deadline = time.monotonic() + 180
        descendants: list[psutil.Process] = []
        while len(descendants) < 8 and time.monotonic() < deadline:
            time.sleep(0.2)  # two missions, each with a plant and 2 autopilots
            descendants = psutil.Process(sweep.pid).children(recursive=True)
        assert len(descendants) == 8, descendants
        assert len(_mission_descendants(sweep.pid)) == 2
        sweep.send_signal(signal.SIGTERM)
        stdout, _ = sweep.communicate(timeout=120)
    finally:
        if sweep.poll() is None:
            sweep.kill()
            sweep.communicate()
    assert sweep.returncode == 143, stdout
    assert not _alive(descendants)
    rows = _rows(out)
    assert [r["comms.loss.p"] for r in rows] == ["0", "0.1", "0.2"]
    # Two were running (stopped), the third had not started.
    assert sorted(r["exit_status"] for r in rows) == ["not run", "stopped", "stopped"], rows
    assert "3 stopped or not run" in stdout
    assert (out / "sweep_report.md").exists()

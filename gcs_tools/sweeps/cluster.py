"""Where a sweep's runs execute: a Dask distributed cluster, or this machine, one code path.

``--cluster tcp://HOST:PORT`` connects to a scheduler started with ``dask scheduler --host H
--port P`` whose workers were started with ``dask worker tcp://H:P``.  A run takes N + 1 CPUs
(N autopilots and the plant), so each worker declares its CPUs as the Dask resource ``CPU``
(:class:`CpuSlots`, a worker plugin: also on workers that join later; a worker started with
its own ``--resources CPU=n`` keeps it) and each run asks for ``min(N + 1, the smallest
worker's CPUs)`` of them: a 2-CPU worker runs one run at a time, an 8-CPU one two of a
three-AUV fleet.  A worker that dies mid-run: the scheduler gives its run to another worker
(up to ``distributed.scheduler.allowed-failures`` deaths per run, 3 by default, then the row
says the worker died); every start is an event on the sweep's topic, so the row counts its
``attempts``.

Without ``--cluster``, an in-process ``LocalCluster`` (no worker processes: threads of this
process start the missions, so nothing outlives it; about a second to start) runs ``--jobs``
runs at a time.
"""

from __future__ import annotations

import contextlib
import logging
import os
import sys
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import Any, TextIO

from distributed.diagnostics.plugin import WorkerPlugin

from gcs_tools.sweeps import task

CPU = "CPU"
CONNECT_TIMEOUT = 30.0  # wall s to reach the scheduler
WORKER_WAIT = 120.0  # wall s a sweep waits for a worker to appear (at start, or all gone)
POLL = 0.2  # wall s between looks at the runs' futures


class ClusterError(RuntimeError):
    """The cluster cannot be reached or has no worker."""


def usable_cpus() -> int:
    """The CPUs this process may run on."""
    with contextlib.suppress(AttributeError):
        return len(os.sched_getaffinity(0))
    return os.cpu_count() or 1


class CpuSlots(WorkerPlugin):
    """Declare the worker's CPUs as its resource ``CPU`` unless it already has one."""

    name = "gcs_tools.sweep.cpu-slots"

    async def setup(self, worker: Any) -> None:
        if CPU not in worker.state.total_resources:
            await worker.set_resources(**{CPU: float(usable_cpus())})


def worker_cpus(dask_worker: Any) -> float:
    """A worker's ``CPU`` resource (run on each worker by Client.run)."""
    return float(dask_worker.state.total_resources.get(CPU, 0.0))


@dataclass
class Runner:
    """The runs of one sweep on a cluster (``address``) or this machine (``jobs`` at once)."""

    address: str | None
    jobs: int
    cpus_per_run: int
    client: Any = field(default=None, init=False)
    resources: dict[str, float] | None = field(default=None, init=False)
    workers: dict[str, float] = field(default_factory=dict, init=False)
    _local: Any = field(default=None, init=False)

    def __enter__(self) -> Runner:
        from distributed import Client, LocalCluster

        logging.getLogger("distributed").setLevel(logging.ERROR)
        if self.address is None:
            self._local = LocalCluster(n_workers=1, threads_per_worker=self.jobs,
                                       processes=False, dashboard_address=None)
            self.client = Client(self._local)
            return self
        try:
            self.client = Client(self.address, timeout=CONNECT_TIMEOUT)
        except (OSError, TimeoutError) as e:
            raise ClusterError(f"cannot reach the Dask scheduler at {self.address}: {e}") from e
        try:
            self.client.wait_for_workers(1, timeout=WORKER_WAIT)
        except TimeoutError:
            self.client.close()
            raise ClusterError(f"the Dask scheduler at {self.address} has no worker after "
                               f"{WORKER_WAIT:g} s (start one: dask worker {self.address})"
                               ) from None
        self.client.register_plugin(CpuSlots())
        self.workers = self.client.run(worker_cpus)
        smallest = min(self.workers.values())
        self.resources = {CPU: float(min(self.cpus_per_run, smallest))}
        return self

    def __exit__(self, *exc: object) -> None:
        with contextlib.suppress(Exception):
            self.client.close(timeout=10)
        if self._local is not None:
            with contextlib.suppress(Exception):
                self._local.close(timeout=10)

    def describe(self) -> str:
        if self.address is None:
            return f"this machine, {self.jobs} at a time"
        assert self.resources is not None
        return (f"Dask cluster {self.address}: {len(self.workers)} worker(s) "
                f"({', '.join(f'{a} {c:g} CPUs' for a, c in self.workers.items())}); "
                f"each run takes {self.resources[CPU]:g} CPU(s) of its worker")

    def submit(self, jobs: list[dict[str, Any]]) -> dict[Any, dict[str, Any]]:
        """Submit every job; {future: job}."""
        return {self.client.submit(task.run, job, key=f"sweep-{job['sweep']}-{job['tag']}",
                                   pure=False, resources=self.resources): job for job in jobs}

    def finished(self, pending: dict[Any, dict[str, Any]]
                 ) -> Iterator[tuple[dict[str, Any], dict[str, Any]]]:
        """(job, result) of each pending future that is done now, removed from ``pending``."""
        from distributed import KilledWorker

        for fut in [f for f in pending if f.done()]:
            job = pending.pop(fut)
            try:
                result = fut.result()
            except KilledWorker as e:
                result = {"row": {"exit_status": "worker died", "error": str(e)}}
            except Exception as e:  # the task itself failed: its row says how
                result = {"row": {"exit_status": "error", "error": f"{type(e).__name__}: {e}"}}
            fut.release()
            yield job, result

    def wait(self, pending: dict[Any, dict[str, Any]], on_result: Callable[..., None],
             stop: Callable[[], bool]) -> None:
        """Hand each run's result to ``on_result(job, result)`` as it finishes, until every
        run did or ``stop()`` says so.  Raises ClusterError when no worker is left for
        WORKER_WAIT s."""
        alone_since: float | None = None
        next_check = time.monotonic()
        while pending and not stop():
            got = False
            for job, result in self.finished(pending):
                on_result(job, result)
                got = True
            now = time.monotonic()
            if self.address is not None and now >= next_check:
                next_check = now + 5.0
                if self.client.nthreads():
                    alone_since = None
                elif alone_since is None:
                    alone_since = now
                elif now - alone_since > WORKER_WAIT:
                    raise ClusterError(f"no worker left at {self.address} for "
                                       f"{WORKER_WAIT:g} s")
            if not got:
                time.sleep(POLL)

    def stop(self, sweep: str, pending: dict[Any, dict[str, Any]],
             on_result: Callable[..., None]) -> None:
        """Stop the sweep's runs on every worker, hand over the results that still come within
        the stop grace (runs stopped mid-way come back marked), cancel the rest."""
        with contextlib.suppress(Exception):
            self.client.run(task.stop, sweep, on_error="ignore")
        deadline = time.monotonic() + task.STOP_GRACE + 10.0
        while pending and time.monotonic() < deadline:
            for job, result in self.finished(pending):
                on_result(job, result)
            time.sleep(POLL)
        with contextlib.suppress(Exception):
            self.client.cancel(list(pending))

    def attempts(self, sweep: str) -> dict[str, list[str]]:
        """tag -> the workers its run was started on, in order."""
        starts: dict[str, list[str]] = {}
        with contextlib.suppress(Exception):
            for _, msg in self.client.get_events(f"sweep-{sweep}"):
                starts.setdefault(msg["tag"], []).append(msg["worker"])
        return starts


class Progress:
    """Runs done / total, failures and an ETA: a tqdm bar on a terminal, else plain lines."""

    def __init__(self, total: int, done: int, stream: TextIO | None = None) -> None:
        self.total, self.done, self.failed = total, done, 0
        self.stream = stream or sys.stderr
        self.t0 = time.monotonic()
        self.new = 0  # runs finished by this invocation (the ETA's rate)
        self.bar: Any = None
        if self.stream.isatty():
            from tqdm import tqdm

            self.bar = tqdm(total=total, initial=done, unit="run", file=self.stream,
                            dynamic_ncols=True, desc="sweep")

    def eta(self) -> str:
        left = self.total - self.done
        if not self.new or not left:
            return "?" if left else "0 s"
        s = (time.monotonic() - self.t0) / self.new * left
        return f"{s / 60:.0f} min" if s >= 120 else f"{s:.0f} s"

    def update(self, tag: str, ok: bool, note: str) -> None:
        self.done += 1
        self.new += 1
        self.failed += not ok
        if self.bar is not None:
            self.bar.set_postfix(failed=self.failed, refresh=False)
            self.bar.update(1)
            if not ok:
                self.bar.write(f"sweep: {tag} failed: {note}")
            return
        print(f"sweep: {self.done}/{self.total} done, {self.failed} failed, ETA {self.eta()}"
              f" ({tag}: {note})", file=self.stream, flush=True)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()

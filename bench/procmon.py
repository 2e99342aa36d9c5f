"""Peak memory and CPU time of a process tree, read from /proc (Linux) while it runs.

A sampling thread walks the tree under a root pid every ``period`` s and keeps, per pid, the
last ``VmHWM`` (the kernel's peak resident set size of that process: it only grows, so the last
sample before the process exits is its peak up to at most one period of growth) and the last
utime + stime (``/proc/PID/stat`` fields 14 and 15, clock ticks). Processes are grouped into
kinds by their command line: ``plant`` (``-m plant_sim``), ``autopilot`` (``-m autopilot``),
``inprocess`` (``-m bench.inprocess``), ``gcs`` (``mission.py``, or any other root) and
``other``. Without /proc every figure is None.
"""

from __future__ import annotations

import os
import threading
from dataclasses import dataclass, field
from pathlib import Path

_PROC = Path("/proc")
_TICK = os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else 100


KINDS = {"plant_sim": "plant", "autopilot": "autopilot", "bench.inprocess": "inprocess"}


def kind_of(cmdline: list[str]) -> str:
    """plant / autopilot / inprocess / gcs / other, from a process's argv."""
    for a, b in zip(cmdline, cmdline[1:], strict=False):
        if a == "-m" and b in KINDS:
            return KINDS[b]
    if any(arg.endswith("mission.py") for arg in cmdline) or "gcs_tools.mission" in cmdline:
        return "gcs"
    return "other"


@dataclass
class ProcSample:
    pid: int
    kind: str
    hwm_kb: int = 0
    cpu_s: float = 0.0


def _read(pid: int) -> tuple[list[str], int, float, int] | None:
    """(argv, VmHWM kB, CPU s, ppid) of a live process, None if it is gone."""
    try:
        stat = (_PROC / str(pid) / "stat").read_text()
        status = (_PROC / str(pid) / "status").read_text()
        argv = (_PROC / str(pid) / "cmdline").read_bytes().split(b"\0")
    except OSError:
        return None
    fields = stat.rsplit(")", 1)[1].split()
    hwm = 0
    for line in status.splitlines():
        if line.startswith("VmHWM:"):
            hwm = int(line.split()[1])
            break
    cpu = (int(fields[11]) + int(fields[12])) / _TICK
    return [a.decode(errors="replace") for a in argv if a], hwm, cpu, int(fields[1])


def _children(pid: int) -> list[int]:
    out: list[int] = []
    try:
        tasks = list((_PROC / str(pid) / "task").iterdir())
    except OSError:
        return out
    for task in tasks:
        try:
            out += [int(c) for c in (task / "children").read_text().split()]
        except OSError:
            continue
    return out


@dataclass
class ProcessMonitor:
    """Samples the tree under ``root`` until :meth:`stop`; results in :meth:`by_kind`."""

    root: int
    period: float = 0.2
    samples: dict[int, ProcSample] = field(default_factory=dict)
    _stop: threading.Event = field(default_factory=threading.Event)
    _thread: threading.Thread | None = None

    @property
    def available(self) -> bool:
        return (_PROC / str(os.getpid()) / "status").exists()

    def start(self) -> ProcessMonitor:
        if self.available:
            self._thread = threading.Thread(target=self._loop, name="procmon", daemon=True)
            self._thread.start()
        return self

    def sample(self) -> None:
        todo, seen = [self.root], set()
        while todo:
            pid = todo.pop()
            if pid in seen:
                continue
            seen.add(pid)
            got = _read(pid)
            if got is None:
                continue
            argv, hwm, cpu, _ppid = got
            s = self.samples.get(pid)
            if s is None:
                root_kind = kind_of(argv) if kind_of(argv) != "other" else "gcs"
                s = self.samples[pid] = ProcSample(pid, root_kind if pid == self.root else "other")
            kind = kind_of(argv)
            if pid != self.root and kind == "gcs":
                kind = "other"  # forked by mission.py, not yet exec'd
            # A child seen between fork and exec still has the parent's argv, and an exiting
            # one has none: keep the first real classification.
            if pid != self.root and s.kind == "other" and kind != "other":
                s.kind = kind
            s.hwm_kb = max(s.hwm_kb, hwm)
            s.cpu_s = max(s.cpu_s, cpu)
            todo += _children(pid)

    def _loop(self) -> None:
        while not self._stop.wait(self.period):
            self.sample()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join()

    def by_kind(self) -> dict[str, dict[str, float | int | None]]:
        """Per kind: count, peak RSS (max over its processes, MB), CPU s (sum)."""
        out: dict[str, dict[str, float | int | None]] = {}
        for kind in ("plant", "autopilot", "gcs", "inprocess"):
            ss = [s for s in self.samples.values() if s.kind == kind]
            if not ss and kind == "inprocess":
                continue
            out[kind] = {
                "count": len(ss),
                "peak_rss_mb": round(max(s.hwm_kb for s in ss) / 1024, 1) if ss else None,
                "cpu_s": round(sum(s.cpu_s for s in ss), 2) if ss else None,
            }
        return out

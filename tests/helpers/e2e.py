"""Helpers for end-to-end tests: run gcs_tools/mission.py on a scenario, for real.

Every run uses free ports (``--ports auto``) and its own fleet name, so two test runs on
one machine do not collide; mission.py stops every process it started.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import yaml

from gcs_tools.results.analysis import Track, load_tracks
from scenario.loader import load_scenario
from scenario.model import Scenario
from tests.helpers import ROOT

SCENARIOS = ROOT / "scenarios"
LEAN_RATE = 50.0
"""Hz: the control rate of the end-to-end runs whose subject is not the rate (a fault, the
link, the graph, a corner, a current): half the scenarios' default, and half the CPU, as a
control step of the SITL costs about the same whatever its length. The paper's scenario and
the single-vehicle cross-track tests keep 100 Hz."""
PAPER_RUN_DURATION = 150.0  # simulated s of tests/conftest.py's paper_run: settled by 120 s


def lean_pair(tmp: Path) -> Path:
    """The paper's scenario cut to vehicles 1 and 2 (one link) at LEAN_RATE, written into
    ``tmp``: for the tests of tools that run missions (sweeps, clusters) whose subject is not
    the formation. Such a run costs one autopilot process less and a third of the control
    steps of the paper's; its link still carries samples, so swept losses show."""
    data = yaml.safe_load((SCENARIOS / "paper-fig3.4.yaml").read_text())
    data["name"] = "lean-pair"
    data["control_rate"] = LEAN_RATE
    data["vehicles"] = data["vehicles"][:2]
    data["formation"]["links"] = [[1, 2, 4.0]]
    path = tmp / "lean-pair.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def start_mission(tmp: Path, scenario: dict | Path, extra: list[str] | None = None,
                  plots: bool = False, quiet: bool = True) -> tuple[subprocess.Popen, Path]:
    """Start mission.py on a scenario (a dict is written to a file first); (process, run dir).
    Without ``plots`` the run's report has no PNGs (``--no-plots``: matplotlib's start-up and
    drawing are a second or two of CPU per run, and only tests/e2e/test_run_outputs.py and
    the stand-in runs look at plots); without ``quiet`` it prints its progress lines."""
    if isinstance(scenario, dict):
        src = tmp / "scenario.yaml"
        src.write_text(yaml.safe_dump(scenario))
    else:
        src = scenario
    out = tmp / "run"
    cmd = [sys.executable, str(ROOT / "gcs_tools" / "mission.py"), str(src), "--out", str(out),
           "--ports", "auto", *(("--quiet",) if quiet else ()),
           *(() if plots else ("--no-plots",)), *(extra or [])]
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, env={**os.environ, "PYTHONUNBUFFERED": "1"})
    return proc, out


def _logs(out: Path) -> str:
    return "\n".join(f"--- {p.name}\n{p.read_text()[-3000:]}" for p in sorted(out.glob("*.log")))


def autopilot_pid(proc: subprocess.Popen, sysid: int, scenario_name: str) -> int:
    """The pid of vehicle ``sysid``'s autopilot started by the mission.py process ``proc``
    (its fleet is ``<scenario name>-<mission.py pid>``)."""
    pids = subprocess.run(
        ["pgrep", "-f", f"autopilot --sysid {sysid} .*--fleet {scenario_name}-{proc.pid}"],
        capture_output=True, text=True).stdout.split()
    assert len(pids) == 1, pids
    return int(pids[0])


def finish_mission(proc: subprocess.Popen, out: Path, timeout: float = 600.0
                   ) -> tuple[Path, Scenario, dict[int, Track]]:
    """Wait for mission.py; on failure raise with its output and every process log."""
    wait_mission(proc, out, timeout)
    return (out, *read_run(out))


def read_run(out: Path) -> tuple[Scenario, dict[int, Track]]:
    """(resolved scenario, tracks from the tlog) of the run folder ``out``."""
    sc = load_scenario(out / "scenario.yaml")
    return sc, load_tracks(str(out / "telemetry.tlog"), sc)


def wait_mission(proc: subprocess.Popen, out: Path, timeout: float = 600.0) -> tuple[str, str]:
    """Wait for mission.py: its (stdout, stderr); on failure raise with them and every
    process log."""
    try:
        stdout, stderr = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.send_signal(2)
        stdout, stderr = proc.communicate(timeout=30)
        raise AssertionError(f"mission.py did not finish in {timeout} s\n{_logs(out)}") from None
    if proc.returncode != 0:
        raise AssertionError(f"mission.py exited {proc.returncode}\nstdout:\n{stdout}\n"
                             f"stderr:\n{stderr}\n{_logs(out)}")
    return stdout, stderr


def run_mission(tmp: Path, scenario: dict | Path, timeout: float = 600.0,
                extra: list[str] | None = None) -> tuple[Path, Scenario, dict[int, Track]]:
    """Run a scenario end to end; return (run dir, resolved scenario, tracks from the tlog)."""
    proc, out = start_mission(tmp, scenario, extra)
    return finish_mission(proc, out, timeout)


@dataclass(frozen=True)
class PaperRun:
    """A finished ``mission.py scenarios/paper-fig3.4.yaml --json`` run."""

    out: Path  # the run folder
    scenario: Scenario  # as resolved (out/scenario.yaml)
    tracks: dict[int, Track]  # from the tlog
    printed: dict  # the JSON summary mission.py printed on stdout (nothing else is there)
    stderr: str  # its progress lines and text summary (not a TTY, not --quiet)


def run_paper(tmp: Path, duration: float) -> PaperRun:
    """Run the paper's scenario for ``duration`` simulated s with the whole report (plots,
    --json, progress lines): what tests/conftest.py's ``paper_run`` shares."""
    proc, out = start_mission(tmp, SCENARIOS / "paper-fig3.4.yaml",
                              ["--duration", f"{duration:g}", "--json"], plots=True, quiet=False)
    stdout, stderr = wait_mission(proc, out)
    return PaperRun(out, *read_run(out), json.loads(stdout), stderr)

"""The mission runner (gcs_tools.run.runner.Run) with stand-in plant and autopilot processes
(tests/helpers/standins.py), since it must not need the real ones: a whole run, a process that
dies or never comes up, signals, refusals, JSON mode, attach mode (--no-spawn), CPU layout."""

from __future__ import annotations

import _thread
import dataclasses
import json
import os
import signal
import socket
import sys
import threading
import time
from pathlib import Path
from typing import Any

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink

from gcs_tools.run import placement
from gcs_tools.run.launch import CpuPinning, Launcher
from gcs_tools.run.loss import LossPolicy
from gcs_tools.run.options import EXIT_FAILED, EXIT_OK, EXIT_SIGINT, EXIT_SIGTERM, RunOptions
from gcs_tools.run.ports import PortAllocator
from gcs_tools.run.processes import ProcessExited, ProcessGroup
from gcs_tools.run.runner import Run
from scenario.loader import load_scenario
from scenario.model import FormationSpec, Scenario
from tests.helpers import ROOT as REPO
from tests.helpers import process_alive
from tests.helpers.standins import STANDINS

REFERENCE = REPO / "scenarios" / "paper-fig3.4.yaml"
SLEEPER = [sys.executable, "-c", "import time; time.sleep(60)"]
M = mavlink


class FakeLauncher(Launcher):
    """Stand-ins from tests/helpers/standins.py: FakeVehicle processes and a plant that
    ends the run."""

    def __init__(self, flags: Path, die_after: float = -1.0, mute: int = 0,
                 refuse: str = "-") -> None:
        super().__init__()
        self.flags = flags
        self.die_after = die_after  # s after MISSION_START the last vehicle exits with 3
        self.mute = mute  # this vehicle's process never answers
        self.refuse = refuse  # the last vehicle refuses: "mission", "param" or "-" (nothing)

    def plant(self, scenario_file: Path, ports: Any, options: RunOptions,
              fleet: str = "default") -> list[str]:
        return [
            self.python,
            str(STANDINS),
            "fake-plant",
            str(self.flags),
            ",".join(map(str, ports)),
            "0",
        ]

    def autopilot(self, sysid: int, scenario_file: Path, ports: Any, fleet: str,
                  options: RunOptions, nominal: Any = ()) -> list[str]:  # fmt: skip
        if sysid == self.mute:
            return SLEEPER
        last = sysid == max(ports)
        die = self.die_after if last else -1.0
        return _fake_autopilot_argv(self.flags, sysid, ports[sysid].gcs, die,
                                    self.refuse if last else "-")


def _fake_autopilot_argv(flags: Path, sysid: int, port: int, die_after: float = -1.0,
                         refuse: str = "-", end: float = 3.0) -> list[str]:
    return [sys.executable, str(STANDINS), "fake-autopilot", str(flags), str(sysid), str(port),
            str(die_after), refuse, str(end)]


def _start_by_hand(group: ProcessGroup, flags: Path, ports: dict[int, int],
                   knobs: dict[int, dict[str, Any]] | None = None) -> None:
    """Stand-in autopilots started "by hand" (for --no-spawn); returns once each has bound
    its GCS port, so the runner's first HEARTBEAT is not lost to a process still starting."""
    knobs = knobs or {}
    procs = {j: group.start(f"hand-{j}", _fake_autopilot_argv(flags, j, port, **knobs.get(j, {})))
             for j, port in ports.items()}  # fmt: skip
    deadline = time.monotonic() + 30
    for j, port in ports.items():
        while True:
            assert procs[j].poll() is None, procs[j].tail()
            with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
                try:
                    probe.bind(("127.0.0.1", port))
                except OSError:
                    break  # taken: the stand-in is up
            assert time.monotonic() < deadline, f"stand-in {j} never bound port {port}"
            time.sleep(0.05)


def _two_vehicles() -> Scenario:
    sc = load_scenario(REFERENCE)
    return dataclasses.replace(  # the stand-ins' "plant" simulates about 3 s
        sc, vehicles=sc.vehicles[:2], formation=FormationSpec(1.0, ((1, 2, 4.0),)), duration=3.0
    )


def _run(tmp_path: Path, launcher: FakeLauncher, run_cls: type[Run] = Run, **opts: Any) -> Run:
    launcher.flags.mkdir(exist_ok=True)
    options = RunOptions(**{"ports": "auto", "quiet": True, "report": False, **opts})
    return run_cls(_two_vehicles(), tmp_path / "run", options, launcher)


@pytest.mark.e2e
@pytest.mark.skipif(len(os.sched_getaffinity(0)) < 2, reason="needs two CPUs to pin")
def test_a_run_beside_a_pinned_run_is_not_pinned(tmp_path: Path) -> None:
    """While another run holds the machine's CPU layout (here: this test, or another suite's
    pinned run), a pinned run leaves its processes on every CPU and says why; after the run
    the layout is free again."""
    own_cpus = sorted(os.sched_getaffinity(0))
    held = placement.claim_layout()
    assert held != -1, "the temporary directory takes no lock file"
    try:
        run = _run(tmp_path, FakeLauncher(tmp_path / "flags"))
        assert run.execute() == EXIT_OK
    finally:
        if held is not None:
            os.close(held)
    log_text = (tmp_path / "run" / "mission.log").read_text()
    assert "holds this machine's CPU layout: running unpinned" in log_text
    assert "pinned to CPU" not in log_text
    for j in (1, 2):
        assert json.loads((tmp_path / "flags" / f"state-{j}.json").read_text())["cpus"] == own_cpus
    assert run.pinning.layout_fd is None  # nothing held, nothing left to release


@pytest.mark.e2e
def test_run_completes_with_stand_ins(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """The whole runner on stand-ins: every output of the run folder, progress lines (no
    TTY here) and the text summary at the end."""
    own_cpus = os.sched_getaffinity(0)
    run = _run(tmp_path, FakeLauncher(tmp_path / "flags"), quiet=False, report=True)
    assert run.execute() == EXIT_OK
    assert os.sched_getaffinity(0) == own_cpus  # the runner unpins itself after the run
    out = tmp_path / "run"
    assert load_scenario(out / "scenario.yaml") == run.scenario
    for name in ("plant.log", "autopilot-1.log", "autopilot-2.log", "mission.log",
                 "telemetry.csv", "mission.waypoints", *PLOTS):
        assert (out / name).exists(), name
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "completed" and summary["runner"]["mode"] == "spawn"
    assert summary["runner"]["exit_status"] == EXIT_OK
    v1 = summary["vehicles"]["1"]
    assert v1["samples"] > 3 and v1["max_cross_track_m"] == pytest.approx(5.0, abs=0.1)
    text = capsys.readouterr().out
    assert "armed and started every vehicle" in text
    assert "t " in text and "worst |e|" in text  # a progress line
    assert "|e| final" in text and "report in" in text  # the summary table
    state = json.loads((tmp_path / "flags" / "state-1.json").read_text())
    assert state["mission"] == [[0.0, 0.0, 50.0], [3000.0, 0.0, 50.0]]
    assert state["params"]["FORM_DY"] == 10.0 and state["params"]["FORM_G_2"] == 4.0
    assert state["armed"] is True
    # Each vehicle's process ran on the CPUs gcs_tools.run.placement gave it, unless another pinned
    # run on this machine (a second test suite) held the layout: then on all of ours.
    plan = placement.plan(sorted(own_cpus), [1, 2])
    if "holds this machine's CPU layout" in text:
        plan = None
    for j in (1, 2):
        cpus = json.loads((tmp_path / "flags" / f"state-{j}.json").read_text())["cpus"]
        assert cpus == (sorted(plan.autopilots[j]) if plan else sorted(own_cpus))
    tlog = mavutil.mavlink_connection(str(out / "telemetry.tlog"))
    senders = set()
    while (m := tlog.recv_match(type="ATTITUDE")) is not None:
        senders.add(m.get_srcSystem())
    assert senders == {1, 2}
    assert run.procs is not None and not any(process_alive(p.pid) for p in run.procs.processes)


@pytest.mark.e2e
def test_run_reports_a_process_that_dies(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    run = _run(tmp_path, FakeLauncher(tmp_path / "flags", die_after=0.2))
    # The plant stand-in waits for a file the dying vehicle never writes; the run must not.
    assert run.execute() == EXIT_FAILED
    err = capsys.readouterr().err
    assert "autopilot-2 exited unexpectedly (exit code 3)" in err
    assert "fake autopilot 2 crashing" in err
    assert run.procs is not None and not any(process_alive(p.pid) for p in run.procs.processes)


@pytest.mark.e2e
def test_run_names_a_vehicle_that_does_not_come_up(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # Vehicle 1's stand-in comes up within the timeout even on a busy machine; 2 never does.
    run = _run(tmp_path, FakeLauncher(tmp_path / "flags", mute=2), heartbeat_timeout=5.0)
    assert run.execute() == EXIT_FAILED
    assert "no HEARTBEAT from vehicle(s) 2 within 5 s" in capsys.readouterr().err
    assert run.procs is not None and not any(process_alive(p.pid) for p in run.procs.processes)


class _InterruptedRun(Run):
    signal_to_send = signal.SIGINT

    def record(self, procs: ProcessGroup) -> None:
        if self.signal_to_send == signal.SIGINT:
            threading.Timer(0.2, _thread.interrupt_main).start()
        else:
            threading.Timer(0.2, os.kill, (os.getpid(), self.signal_to_send)).start()
        super().record(procs)


class _TerminatedRun(_InterruptedRun):
    signal_to_send = signal.SIGTERM


@pytest.mark.e2e
@pytest.mark.parametrize(
    ("cls", "code"), [(_InterruptedRun, EXIT_SIGINT), (_TerminatedRun, EXIT_SIGTERM)]
)
def test_run_stops_everything_on_a_signal(tmp_path: Path, cls: type[Run], code: int) -> None:
    # The vehicles never write their start flags' partner file, so the plant would wait.
    launcher = FakeLauncher(tmp_path / "flags")
    launcher.plant = lambda *a: SLEEPER  # type: ignore[method-assign]
    run = _run(tmp_path, launcher, cls)
    assert run.execute() == code
    assert run.procs is not None and not any(process_alive(p.pid) for p in run.procs.processes)
    assert signal.getsignal(signal.SIGTERM) == signal.SIG_DFL  # handler restored


PLOTS = ("plot_cross_track.png", "plot_velocity.png", "plot_xy.png", "plot_depth.png",
         "plot_formation.png", "plot_overview.png")


@pytest.mark.e2e
@pytest.mark.parametrize(("refuse", "words"), [
    ("mission", "vehicle 2: mission upload refused: MAV_MISSION_UNSUPPORTED_FRAME "
                "(Mission refused: frame unsupported)"),
    ("param", "vehicle 2: set FORM_UD = 2 refused: still 0 (FORM_UD: 2 outside [0, 1])"),
])  # fmt: skip
def test_run_names_a_refused_upload_or_parameter(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], refuse: str, words: str
) -> None:
    """A refusal names the vehicle, the step and the vehicle's reason; everything stops;
    the logs stay; exit 1."""
    run = _run(tmp_path, FakeLauncher(tmp_path / "flags", refuse=refuse), report=True)
    assert run.execute() == EXIT_FAILED
    err = capsys.readouterr().err
    assert f"configure failed: {words}; stopping every process" in err
    assert run.procs is not None and not any(process_alive(p.pid) for p in run.procs.processes)
    out = tmp_path / "run"
    assert words in (out / "mission.log").read_text()
    assert all((out / f"{n}.log").exists() for n in ("plant", "autopilot-1", "autopilot-2"))
    assert not (out / "summary.json").exists()  # nothing was recorded: no report


@pytest.mark.e2e
def test_json_mode_prints_only_the_summary_on_stdout(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    run = _run(tmp_path, FakeLauncher(tmp_path / "flags"), quiet=False, json=True, report=True)
    assert run.execute() == EXIT_OK
    captured = capsys.readouterr()
    assert json.loads(captured.out) == json.loads((tmp_path / "run" / "summary.json").read_text())
    assert "armed and started" in captured.err and "|e| final" in captured.err


@pytest.mark.e2e
def test_no_plots_writes_the_csv_and_summary_only(tmp_path: Path) -> None:
    """--no-plots (RunOptions.plots): telemetry.csv and summary.json, no PNG."""
    run = _run(tmp_path, FakeLauncher(tmp_path / "flags"), report=True, plots=False)
    assert run.execute() == EXIT_OK
    out = tmp_path / "run"
    summary = json.loads((out / "summary.json").read_text())
    assert summary["vehicles"] and "plots" not in summary
    assert (out / "telemetry.csv").stat().st_size > 0
    assert not list(out.glob("*.png"))


@pytest.mark.e2e
def test_attach_mode_with_stand_ins(tmp_path: Path) -> None:
    """--no-spawn: vehicles started by someone else; the run ends when their telemetry
    reaches the duration and stays there; nothing is started or stopped."""
    alloc = PortAllocator()
    ports = {1: alloc.udp(), 2: alloc.udp()}
    flags = tmp_path / "flags"
    flags.mkdir()
    with ProcessGroup(tmp_path) as by_hand:
        _start_by_hand(by_hand, flags, ports)
        sc = _two_vehicles()
        options = RunOptions(spawn=False, quiet=True,
                             vehicles=tuple((j, "127.0.0.1", p) for j, p in ports.items()))
        run = Run(sc, tmp_path / "run", options)
        # EXIT_OK: it ended at the telemetry's end (a run that stalls fails after STALL_TIMEOUT);
        # how long that took is the machine's business.
        assert run.execute() == EXIT_OK
        assert all(p.poll() is None for p in by_hand.processes)  # left running
    out = tmp_path / "run"
    assert not (out / "plant.log").exists()
    summary = json.loads((out / "summary.json").read_text())
    assert summary["runner"]["mode"] == "attach"
    assert summary["sim_time_s"] == pytest.approx(3.0, abs=0.3)
    assert summary["runner"]["gcs"] == {str(j): f"127.0.0.1:{p}" for j, p in ports.items()}


@pytest.mark.e2e
def test_attach_mode_names_a_vehicle_that_stops(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    alloc = PortAllocator()
    ports = {1: alloc.udp(), 2: alloc.udp()}
    flags = tmp_path / "flags"
    flags.mkdir()
    with ProcessGroup(tmp_path) as by_hand:
        _start_by_hand(by_hand, flags, ports, {1: {"end": 1e3}, 2: {"die_after": 0.2, "end": 1e3}})
        sc = dataclasses.replace(_two_vehicles(), duration=1e3)
        options = RunOptions(spawn=False, quiet=True, loss_timeout=2.0,
                             vehicles=tuple((j, "127.0.0.1", p) for j, p in ports.items()))
        assert Run(sc, tmp_path / "run", options).execute() == EXIT_FAILED
    err = capsys.readouterr().err
    assert (f"vehicle 2 (127.0.0.1:{ports[2]}): nothing received for 2 s, not even a "
            "HEARTBEAT: its autopilot stopped or the link is down") in err
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["status"].startswith("failed during record: vehicle 2")  # partial report


@pytest.mark.e2e
def test_attach_mode_ctrl_c_ends_the_run_with_a_report(tmp_path: Path) -> None:
    alloc = PortAllocator()
    ports = {1: alloc.udp(), 2: alloc.udp()}
    flags = tmp_path / "flags"
    flags.mkdir()
    with ProcessGroup(tmp_path) as by_hand:
        _start_by_hand(by_hand, flags, ports, {1: {"end": 1e3}, 2: {"end": 1e3}})
        sc = dataclasses.replace(_two_vehicles(), duration=1e3)
        options = RunOptions(spawn=False, quiet=True,
                             vehicles=tuple((j, "127.0.0.1", p) for j, p in ports.items()))
        assert _InterruptedRun(sc, tmp_path / "run", options).execute() == EXIT_SIGINT
        assert all(p.poll() is None for p in by_hand.processes)  # not ours to stop
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["status"] == "interrupted during record"
    assert summary["vehicles"]["1"]["samples"] > 0


def test_plant_that_reached_the_duration_is_the_end_not_a_failure(tmp_path: Path) -> None:
    """The plant exits 0 at the duration; the record loop may see that exit in its process
    check, after its own poll of the plant said running (a race a loaded machine hit). That is
    the normal end; any other exit code of the plant still fails the run."""
    loss = LossPolicy("abort", print, CpuPinning(print))
    with ProcessGroup(tmp_path) as group:
        plant = group.start("plant", [sys.executable, "-c", "pass"])
        plant.popen.wait(timeout=30)
        loss.check_processes(group, plant)  # no ProcessExited
        plant.stopping = True  # as record() marks it after the run
        plant = group.start("plant-2", [sys.executable, "-c", "raise SystemExit(3)"])
        plant.popen.wait(timeout=30)
        with pytest.raises(ProcessExited, match="plant-2 exited unexpectedly"):
            loss.check_processes(group, plant)

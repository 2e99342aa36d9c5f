"""The benchmark's parts: the in-process closed loop (bench.inprocess), the generated
formations, the process monitor and the transport case (bench/)."""

# ruff: noqa: E402 - bench/ is a folder of the repository, not an installed package

from __future__ import annotations

import dataclasses
import json
import math
import os
import re
import struct
import subprocess
import sys
import time
from pathlib import Path

import pytest

from bench.inprocess import InProcessLoop, quantize_sample
from bench.procmon import ProcessMonitor, kind_of
from bench.scenarios import formation
from comms.hil import SensorSample
from scenario.loader import load_scenario, parse_scenario
from tests.helpers import ROOT

# The paper run's figures in SITL (README, tests/e2e/test_e2e_formation.py): the cross-track
# error of vehicles 1, 2, 3 stays under 1 m from 47.4, 38.6, 37.0 s; the formation error stays
# under 0.5 m from 20.9 s. At 40 s vehicles 2 and 3 have settled and vehicle 1 has not.
PAPER_SETTLED_BY_40_S = {1: False, 2: True, 3: True}


def _paper_loop_at_40_s(**controller: float) -> tuple[dict[int, float], float, InProcessLoop]:
    sc = load_scenario(ROOT / "scenarios" / "paper-fig3.4.yaml")
    if controller:
        sc = dataclasses.replace(sc, controller=dataclasses.replace(sc.controller, **controller))
    loop = InProcessLoop(sc)
    result = loop.run(40.0)
    assert result.steps == 4000 and result.n_vehicles == 3
    errors = {v.sysid: math.hypot(v.pstate.e_y, v.pstate.e_z) for v in loop.vehicles}
    along = [v.pstate.xi for v in loop.vehicles]  # x_j - D_xj: equal in formation
    return errors, max(along) - min(along), loop


def test_inprocess_loop_closes_the_loop_like_the_sitl():
    """The paper's scenario for 40 s in one process, against the SITL's figures: the same
    vehicles have settled on their lines (and only those), the formation has closed."""
    errors, spread, loop = _paper_loop_at_40_s()
    settled = {j: e < 1.0 for j, e in errors.items()}
    assert settled == PAPER_SETTLED_BY_40_S, errors
    assert errors[1] < 3.0, errors  # 20-35 m at t = 0, 1 m at 47.4 s
    assert spread < 0.5, spread
    assert all(v.running for v in loop.vehicles)


@pytest.mark.parametrize("detuned", [{"lookahead": 40.0}, {"lookahead": 10.0}, {"k_psi": 0.1}])
def test_inprocess_loop_tells_detuned_gains_apart(detuned):
    """The check above can fail: with twice or half the paper's lookahead Delta (20 m), or a
    yaw gain k_psi 35 times too small, the vehicles' errors at 40 s are not the SITL's."""
    errors, spread, _ = _paper_loop_at_40_s(**detuned)
    assert ({j: e < 1.0 for j, e in errors.items()} != PAPER_SETTLED_BY_40_S
            or errors[1] >= 3.0 or spread >= 0.5), errors


def test_quantize_sample_rounds_like_mavlink_float32():
    s = SensorSample(7, (0.1, 1e-9, 3000.123456), (1.0, 0.0, 0.0, 1e-8), (2.0, 0.3, 0.7),
                     (0.01, 0.02, 0.03), (0.0, 0.0, -9.81))
    q = quantize_sample(s)
    assert q.time_usec == 7
    f32 = struct.Struct("<f")
    assert q.pos[0] == f32.unpack(f32.pack(0.1))[0] != 0.1
    assert q.specific_force[2] == f32.unpack(f32.pack(-9.81))[0]


def test_generated_formations_are_valid_scenarios():
    for n in (1, 2, 3, 10, 30):
        sc = parse_scenario(formation(n, 30.0))
        assert sc.ids == tuple(range(1, n + 1))
        assert len({v.offset for v in sc.vehicles}) == n  # every vehicle its own place
        if n > 2:  # a ring: every vehicle has exactly two neighbours
            for j in sc.ids:
                assert sum(1 for i in sc.ids if sc.formation.weight(j, i) > 0) == 2


def test_process_kinds():
    assert kind_of(["python", "-m", "plant_sim", "--scenario", "x"]) == "plant"
    assert kind_of(["python", "-m", "autopilot", "--sysid", "2"]) == "autopilot"
    assert kind_of(["python", "-m", "bench.inprocess", "s.yaml"]) == "inprocess"
    assert kind_of(["python", "/r/gcs_tools/mission.py", "s.yaml"]) == "gcs"
    assert kind_of([]) == "other"


@pytest.mark.skipif(not (Path("/proc") / str(os.getpid()) / "status").exists(),
                    reason="no /proc here: the process monitor reports nothing, by design")
def test_process_monitor_sees_a_child_and_its_peak_memory():
    code = "import time; b = b'x' * (64 * 1024 * 1024); time.sleep(0.6)"
    parent = subprocess.Popen([sys.executable, "-c", "import subprocess, sys; "
                               f"subprocess.run([sys.executable, '-c', {code!r}])"])
    mon = ProcessMonitor(parent.pid, period=0.05).start()
    parent.wait(timeout=30)
    time.sleep(0.1)
    mon.stop()
    assert len(mon.samples) >= 2  # the root and its child
    child = [s for s in mon.samples.values() if s.pid != parent.pid]
    assert max(s.hwm_kb for s in child) > 60 * 1024  # the 64 MB buffer


def test_transport_case_runs_the_plant_against_echo_autopilots(tmp_path):
    """bench's ``transport`` case: the real plant in lockstep with bench.echo_autopilot
    stand-ins over real sockets; every step is answered and every process has exited."""
    from bench.__main__ import PAPER, transport_run

    res = transport_run(PAPER, tmp_path, ["--duration", "2"])
    assert "error" not in res, res
    stats = json.loads((tmp_path / "plant.log").read_text().split(" stats ", 1)[1].splitlines()[0])
    assert stats["steps"] == 200 and stats["vehicles"] == 3
    assert stats["bad_packets"] == 0 and stats["wrong_sender"] == 0
    assert res["realtime_factor"] > 1.0  # lockstep: as fast as the machine allows


def test_paced_lockstep_never_runs_faster_than_max_speed(tmp_path):
    """plant_sim --max-speed K: still lockstep (every step answered), at most K x real time."""
    from bench.__main__ import PAPER, transport_run

    res = transport_run(PAPER, tmp_path, ["--duration", "3", "--max-speed", "10"])
    assert "error" not in res, res
    stats = json.loads((tmp_path / "plant.log").read_text().split(" stats ", 1)[1].splitlines()[0])
    assert stats["steps"] == 300
    # The bound is the claim; how close a loaded machine gets to it is make bench's business.
    assert 0.0 < res["realtime_factor"] <= 10.05, res


def test_phase_timers_report_every_process_kind(capsys):
    """python -m bench.phases --cpu: the real mission with CPU-time timers in its children and
    in its own ground station; every timer of the three kinds counted calls (and no process is
    left behind: mission.py stops them)."""
    from bench.phases import main

    assert main(["--duration", "3", "--cpu"]) == 0
    out = capsys.readouterr().out
    assert "mean CPU time per call:" in out
    assert "autopilot (3 processes):" in out and "plant_sim (1 process):" in out
    assert "gcs (1 process):" in out
    rows = [re.match(r"^\s*(.+?)\s+(\d+) calls\s+([\d.]+) us per call$", line)
            for line in out.splitlines() if "us per call" in line]
    # 24, the medium's deliver and settle, five of its pieces, five pieces of the laws' step
    assert len(rows) == 36 and all(rows)
    calls = {m.group(1): int(m.group(2)) for m in rows}
    assert all(float(m.group(3)) > 0.0 for m in rows)
    assert calls["laws and coordination (on_sensors)"] >= 300  # 3 s at 100 Hz
    assert calls["integrate one step (all vehicles, in settle)"] == 300


def test_bench_prints_and_writes_the_paper_cases(tmp_path):
    """python -m bench --quick on the paper case with and without pinning (15 s each: the
    figures, not the timing, are under test): one JSON object on stdout and in --out, the
    machine named, each case's figures and the pinning ratio."""
    out = tmp_path / "bench.json"
    proc = subprocess.run(
        [sys.executable, "-m", "bench", "--quick", "--paper-duration", "15", "--cases",
         "paper,paper-nopin", "--out", str(out)], cwd=ROOT, capture_output=True, text=True,
        timeout=300)
    assert proc.returncode == 0, proc.stderr
    printed = json.loads(proc.stdout)
    assert printed == json.loads(out.read_text())
    assert printed["machine"]["cores"] >= 1 and printed["machine"]["python"]
    for case in ("paper", "paper-nopin"):
        res = printed["cases"][case]
        assert res["failed"] == 0, res
        assert res["sim_s"] == 15.0 and res["realtime_factor"] > 1.0
        assert res["cycle_median_us"] > 0 and res["rss_mb"]["autopilot"] > 0
    assert printed["cases"]["paper-nopin"]["variant"]["args"] == ["--no-pin"]
    assert printed["pinned_speedup"] == pytest.approx(
        printed["cases"]["paper-nopin"]["wall_s"] / printed["cases"]["paper"]["wall_s"],
        abs=0.01)


@pytest.mark.parametrize("value", ["0", "-5", "nan", "inf"])
def test_bad_paper_duration_is_refused(value, capsys):
    from bench.__main__ import parse_args

    with pytest.raises(SystemExit) as exc:
        parse_args(["--paper-duration", value])
    assert exc.value.code == 2
    assert "--paper-duration must be a number of seconds > 0" in capsys.readouterr().err


def test_paper_duration_defaults():
    from bench.__main__ import parse_args

    assert parse_args([]).paper_duration is None  # the scenario's own 300 s
    assert parse_args(["--quick"]).paper_duration == 60.0
    assert parse_args(["--quick", "--paper-duration", "15"]).paper_duration == 15.0


def test_codec_case_times_both_codecs():
    """bench's codec case (the timing that used to be a wall-clock bound in the suite): a
    figure per direction and codec, each a positive number of microseconds."""
    from bench.codec import codec_timing

    res = codec_timing()
    assert set(res) == {"encode_us", "decode_us", "pymavlink_encode_us", "pymavlink_decode_us"}
    assert all(isinstance(v, float) and 0.0 < v < 1e4 for v in res.values()), res


def test_bench_against_a_baseline_tree_and_the_cost_of_a_run(tmp_path):
    """--baseline runs every case in another checkout too, taking turns (here this same tree,
    so both sides must give figures of the same kind), and the cost case splits a run's CPU
    into a fixed part and a part per vehicle-step from two runs of different lengths."""
    out = tmp_path / "bench.json"
    proc = subprocess.run(
        [sys.executable, "-m", "bench", "--repeat", "1", "--paper-duration", "12", "--cases",
         "cost,transport", "--baseline", str(ROOT), "--out", str(out)], cwd=ROOT,
        capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    printed = json.loads(proc.stdout)
    for side in (printed["cases"], printed["baseline"]["cases"]):
        cost = side["cost"]
        assert cost["failed"] == 0, cost
        assert cost["sim_s"] == [1.0, 12.0]
        assert cost["cpu_s_long"] > cost["cpu_s_short"] > 0.0
        assert 0.0 < cost["fixed_cpu_s"] < cost["cpu_s_short"]
        assert 0.0 < cost["cpu_per_vehicle_step_ms"] < 10.0
        by_kind = cost["fixed_cpu_s_by_kind"]
        assert set(by_kind) == {"plant", "autopilot", "gcs"}
        assert sum(by_kind.values()) == pytest.approx(cost["fixed_cpu_s"], abs=0.01)
        assert sum(cost["cpu_per_vehicle_step_ms_by_kind"].values()) == pytest.approx(
            cost["cpu_per_vehicle_step_ms"], abs=0.005)
        assert side["transport"]["failed"] == 0 and side["transport"]["wall_s"] > 0.0
    versus = printed["versus_baseline"]
    for key in ("cost", "transport"):
        before, after, ratio = versus[key]["wall_s"]
        assert ratio == pytest.approx(after / before, abs=1e-3)
    assert versus["cost"]["fixed_cpu_s"][0] == printed["baseline"]["cases"]["cost"]["fixed_cpu_s"]


def test_the_trees_measured_are_byte_compiled_first(tmp_path, monkeypatch):
    """A baseline worktree has no .pyc files, and with PYTHONDONTWRITEBYTECODE set nothing
    writes them: bench compiles both trees' packages itself before it measures them."""
    from bench.__main__ import byte_compile

    monkeypatch.setenv("PYTHONDONTWRITEBYTECODE", "1")
    (tmp_path / "laws").mkdir()
    (tmp_path / "laws" / "law.py").write_text("X = 1\n")
    (tmp_path / "notes").mkdir()  # not a package of the project: left alone
    (tmp_path / "notes" / "n.py").write_text("Y = 2\n")
    assert byte_compile(tmp_path)
    assert [p.name for p in (tmp_path / "laws" / "__pycache__").iterdir()] == [
        f"law.{sys.implementation.cache_tag}.pyc"]
    assert not (tmp_path / "notes" / "__pycache__").exists()


def test_pingpong_probe_prints_both_transports_on_both_layouts():
    proc = subprocess.run([sys.executable, "-m", "bench.pingpong", "--rounds", "200"], cwd=ROOT,
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout)
    for key in ("udp_two_cpus", "udp_one_cpu", "unix_two_cpus", "unix_one_cpu"):
        assert 0.0 < out[key]["wall_us"] < 100000.0
        assert out[key]["parent_cpu_us"] >= 0.0
    assert out["cpus"] >= 1

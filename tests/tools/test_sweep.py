"""The sweep (gcs_tools.sweeps: sweep, task, cluster, stats): planning, validation
before anything starts, statistics and the report, resuming, progress; two tiny real runs in
parallel on this machine, then the same command again (resumed). The Dask cluster, a killed
worker and SIGTERM: tests/tools/test_sweep_cluster.py."""

from __future__ import annotations

import csv
import io
import json
import subprocess
import sys

import numpy as np
import pytest
import yaml

from gcs_tools.sweeps import stats, sweep, task
from gcs_tools.sweeps.cluster import Progress
from scenario.loader import parse_scenario
from tests.helpers import ROOT
from tests.helpers.e2e import lean_pair

PAPER = ROOT / "scenarios" / "paper-fig3.4.yaml"


def _base() -> dict:
    return yaml.safe_load((ROOT / "scenarios" / "paper-fig3.4.yaml").read_text())


def test_plan_is_the_product_of_values_and_seeds():
    sets = [sweep.parse_set("comms.loss.p=0,0.3"), sweep.parse_set("speed=1.5,2")]
    specs = sweep.plan(_base(), sets, seeds=3)
    assert len(specs) == 2 * 2 * 3
    assert len({s.tag for s in specs}) == len(specs)
    assert len({s.scenario["name"] for s in specs}) == len(specs)  # own Zenoh fleet each
    combos = {(dict(s.values)["comms.loss.p"], dict(s.values)["speed"], s.seed) for s in specs}
    assert len(combos) == 12
    for s in specs:
        sc = parse_scenario(s.scenario)
        assert sc.comms.loss.model == "bernoulli"  # switched from 'none' by setting p
        assert sc.comms.loss.p == dict(s.values)["comms.loss.p"]
        assert sc.speed == dict(s.values)["speed"]
        assert sc.comms.seed == s.seed


def test_setting_a_loss_field_on_model_none_says_what_it_changes(tmp_path, capsys):
    base = _base()
    assert base["comms"]["loss"]["model"] == "none"
    note = sweep.implied_changes(base, [sweep.parse_set("comms.loss.p=0,0.3")])
    assert note and "comms.loss.model=bernoulli" in note[0] and "comms.loss.p" in note[0]
    chosen = [sweep.parse_set("comms.loss.p=0.1"), sweep.parse_set("comms.loss.model=bernoulli")]
    assert sweep.implied_changes(base, chosen) == []  # the user chose the model
    assert sweep.implied_changes(base, [sweep.parse_set("speed=1,2")]) == []
    # said before anything starts (here a refused window stops the sweep right after)
    code, out, _ = _main(capsys, tmp_path, "--set", "comms.loss.p=0.1", "--duration", "30",
                         "--window", "20")
    assert code == 2 and "every run sets comms.loss.model=bernoulli" in out


def test_set_key_paths_and_values():
    data = {"vehicles": [{"id": 1, "start": {"u": 0.5}}]}
    sweep.set_key(data, "vehicles.0.start.u", 1.25)
    sweep.set_key(data, "comms.latency", 0.5)
    assert data["vehicles"][0]["start"]["u"] == 1.25
    assert data["comms"] == {"latency": 0.5}
    assert sweep.parse_set("a.b=1,0.5,x") == ("a.b", [1, 0.5, "x"])
    with pytest.raises(ValueError):
        sweep.parse_set("nokey")


def test_invalid_combination_starts_nothing(tmp_path):
    proc = subprocess.run(
        [sys.executable, "-m", "gcs_tools.sweep", str(PAPER),
         "--set", "comms.loss.p=0,7", "--out", str(tmp_path / "out")],
        cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    assert "comms.loss.p" in proc.stderr
    assert not (tmp_path / "out").exists()


def _main(capsys, tmp_path, *argv: str) -> tuple[int, str, str]:
    code = sweep.main([str(PAPER), "--out", str(tmp_path / "out"), *argv])
    got = capsys.readouterr()
    return code, got.out, got.err


def test_unknown_key_is_reported_once_and_nothing_starts(tmp_path, capsys):
    code, _, err = _main(capsys, tmp_path, "--set", "comms.los.p=0.1,0.2", "--seeds", "3")
    assert code == 2
    assert err.count("unknown key") == 1, err  # six runs, one message
    assert "every run, 6" in err and "nothing started" in err
    assert not (tmp_path / "out").exists()
    code, _, err = _main(capsys, tmp_path, "--set", "vehicles.7.start.u=1")
    assert code == 2 and "vehicles.7.start.u" in err and "nothing started" in err


def test_bad_value_of_some_runs_names_them(tmp_path, capsys):
    code, _, err = _main(capsys, tmp_path, "--set", "comms.loss.p=0.1,2,3")
    assert code == 2
    assert err.count("comms.loss.p") == 2  # two different refusals, each once
    assert "1 of 3 runs: 001-p-2" in err and "1 of 3 runs: 002-p-3" in err


@pytest.mark.parametrize("argv", [["--seeds", "0"], ["--seeds", "-2"], ["--jobs", "0"],
                                  ["--duration", "0"], ["--cluster", "localhost:8786"]])
def test_bad_options_are_refused(tmp_path, argv, capsys):
    with pytest.raises(SystemExit) as e:
        sweep.main([str(PAPER), "--out", str(tmp_path / "out"), *argv])
    assert e.value.code == 2
    assert argv[0] in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


def test_window_longer_than_half_the_run_is_refused_with_the_reason(tmp_path, capsys):
    code, _, err = _main(capsys, tmp_path, "--duration", "30", "--window", "60")
    assert code == 2
    assert "longer than half the shortest run (30 s)" in err
    assert "--window 15 or less, or --window auto" in err
    code, _, err = _main(capsys, tmp_path, "--set", "duration=40,100", "--window", "30")
    assert code == 2 and "half the shortest run (40 s)" in err
    assert not (tmp_path / "out").exists()


def test_window_auto_says_what_it_chose(tmp_path):
    def chose(duration: float | None, window: str = "auto") -> sweep.Checked:
        specs = sweep.plan(yaml.safe_load(PAPER.read_text()), [], None)
        return sweep.check(specs, PAPER, window, duration)

    short = chose(30.0)
    assert short.window == 15.0 and not short.problems
    assert "last 15 s" in short.window_note and "30 s" in short.window_note
    assert chose(None).window == 60.0  # the paper's 300 s run: at most 60 s
    assert chose(30.0, "15").window == 15.0 and not chose(30.0, "15").window_note
    assert chose(30.0, "0").problems and chose(30.0, "soon").problems
    assert chose(None).cpus_per_run == 4  # three AUVs and the plant


def _row(p: float, seed: int, e: float, f: float, status: object = 0) -> dict:
    return {"run": f"r{p}-{seed}", "comms.loss.p": p, "speed": 1.5, "seed": seed,
            "exit_status": status, "final_cross_track_m": e, "formation_error_m": f,
            "formation_speed_m_s": 1.5 + 0.01 * seed}


def test_summary_percentiles_and_success_rate():
    rows = [_row(0.0, k, 0.1 * k, 0.05 * k) for k in range(1, 11)]
    rows += [_row(0.5, 1, 0.2, 0.6), _row(0.5, 2, 0.2, 0.1), _row(0.5, 3, None, None, 1),
             _row(0.5, 4, 1.5, 0.1)]
    summary = stats.summarize(rows, ["comms.loss.p"])
    assert [s["comms.loss.p"] for s in summary] == [0.0, 0.5]
    a, b = summary
    f = [0.05 * k for k in range(1, 11)]
    assert a["formation_error_m_median"] == pytest.approx(np.median(f))
    assert a["formation_error_m_p5"] == pytest.approx(np.percentile(f, 5))
    assert a["formation_error_m_p95"] == pytest.approx(np.percentile(f, 95))
    # Success: |e| < 1 m and formation error < 0.5 m: seeds 1..9 (e 0.1..0.9; f < 0.5)
    assert a["success_rate"] == pytest.approx(0.9)
    assert a["runs"] == 10 and a["finished"] == 10
    # Second group: f 0.6 fails, the crashed run fails (and has no figures), e 1.5 fails.
    assert b["success_rate"] == pytest.approx(0.25) and b["runs"] == 4 and b["finished"] == 3
    assert b["final_cross_track_m_median"] == pytest.approx(0.2)
    assert b["loss_ratio_median"] is None


def test_report_tables_and_plots(tmp_path):
    rows = [{**_row(p, k, 0.1 * k, 0.1 * k + p), "speed": u}
            for p in (0.0, 0.3) for u in (1.5, 2.0) for k in (1, 2, 3)]
    rows.append({**_row(0.3, 4, None, None, "not run"), "speed": 2.0})
    keys = ["comms.loss.p", "speed"]
    summary = stats.summarize(rows, keys)
    assert len(summary) == 4
    stats.write_summary(summary, tmp_path / "sweep_summary.csv")
    back = list(csv.DictReader(open(tmp_path / "sweep_summary.csv")))
    assert float(back[0]["formation_error_m_median"]) == pytest.approx(0.2)
    assert stats.band_plot(summary, keys, "formation_error_m", tmp_path / "band.png")
    assert stats.heatmap(summary, keys, "success_rate", tmp_path / "heat.png")
    assert not stats.heatmap(summary, keys[:1], "success_rate", tmp_path / "no.png")
    assert not stats.band_plot(summary, keys, "loss_ratio", tmp_path / "none.png")
    stats.write_report(tmp_path / "r.md", command="python -m gcs_tools.sweep x",
                             where="here", keys=keys, rows=rows, summary=summary, window=15.0,
                             plots=["band.png", "heat.png"], wall_s=36.0, ran=12, skipped=0)
    md = (tmp_path / "r.md").read_text()
    assert "| comms.loss.p | speed | runs | finished | success |" in md
    assert "| 0 | 1.5 | 3 | 3 | 100% | 0.2 [0.11, 0.29] |" in md  # e, f = 0.1 .. 0.3
    assert "| 0.3 | 2 | 4 | 3 | 25% |" in md  # f = 0.4, 0.5, 0.6 and a run that did not run
    assert "![band.png](band.png)" in md and "last 15 s" in md
    assert "1200 runs per hour" in md and "| r0.3-4 | not run |" in md
    assert (tmp_path / "band.png").stat().st_size > 1000
    assert (tmp_path / "heat.png").stat().st_size > 1000


def test_plot_limits_do_not_magnify_seed_noise():
    lo, hi = stats.honest_limits([6.64501, 6.64509])  # 1e-4 m on a 6.6 m error
    assert hi - lo >= 0.2 * 6.645 and lo < 6.64501 and hi > 6.64509
    assert stats.honest_limits([0.0, 0.5]) == pytest.approx((-0.025, 0.525))
    lo, hi = stats.honest_limits([0.0, 0.0])
    assert lo < 0.0 < hi


def test_resume_takes_only_complete_runs_of_the_same_sweep(tmp_path):
    specs = sweep.plan(yaml.safe_load(PAPER.read_text()), [sweep.parse_set("speed=1.5,1.8,2")],
                       None)
    args = ["--duration", "10"]
    scenarios = sweep.check(specs, PAPER, "auto", 10.0).scenarios
    for spec, status in zip(specs, (0, 0, 1), strict=True):
        run_dir = tmp_path / "runs" / spec.tag
        run_dir.mkdir(parents=True)
        (run_dir / "telemetry.tlog").write_bytes(b"x")
        sweep.save_row(run_dir, {"run": spec.tag, "exit_status": status},
                       sweep.fingerprint(scenarios[spec.tag], args), 5.0)

    def complete(mission_args: list[str]) -> set[str]:
        return set(sweep.completed(specs, tmp_path, mission_args, 5.0, scenarios))

    assert complete(args) == {specs[0].tag, specs[1].tag}
    assert complete(["--duration", "20"]) == set()  # other runs
    (tmp_path / "runs" / specs[1].tag / "telemetry.tlog").unlink()  # not complete any more
    assert complete(args) == {specs[0].tag}


def test_runs_carry_their_resolved_scenario(tmp_path):
    """A waypoint file next to the base scenario is read before the runs go anywhere: the
    scenario a worker gets stands alone (no shared file system needed)."""
    base = yaml.safe_load(PAPER.read_text())
    (tmp_path / "line.waypoints").write_text(
        "QGC WPL 110\n0\t1\t1\t16\t0\t0\t0\t0\t0\t0\t0\t1\n"
        "1\t0\t1\t16\t0\t0\t0\t0\t0\t500\t5\t1\n")
    base["path"] = "line.waypoints"
    (tmp_path / "s.yaml").write_text(yaml.safe_dump(base))
    specs = sweep.plan(base, [sweep.parse_set("speed=1.5,2")], None)
    checked = sweep.check(specs, tmp_path / "s.yaml", "auto", None)
    assert not checked.problems
    for spec in specs:
        resolved = checked.scenarios[spec.tag]
        assert isinstance(resolved["path"], list) and len(resolved["path"]) == 2
        assert parse_scenario(yaml.safe_load(yaml.safe_dump(resolved))).speed == dict(
            spec.values)["speed"]


def test_run_folder_travels_as_tar_gz(tmp_path):
    src = tmp_path / "run"
    (src / "sub").mkdir(parents=True)
    (src / "telemetry.tlog").write_bytes(bytes(range(256)) * 10)
    (src / "sub" / "plot.png").write_bytes(b"png")
    task.unpack(task.pack(src), tmp_path / "back")
    assert (tmp_path / "back" / "telemetry.tlog").read_bytes() == bytes(range(256)) * 10
    assert (tmp_path / "back" / "sub" / "plot.png").read_bytes() == b"png"


def test_progress_plain_lines_off_a_terminal():
    out = io.StringIO()
    progress = Progress(total=4, done=1, stream=out)
    progress.update("001", True, "exit 0")
    progress.update("002", False, "exit 1")
    lines = out.getvalue().splitlines()
    assert lines[0].startswith("sweep: 2/4 done, 0 failed, ETA ")
    assert lines[1].startswith("sweep: 3/4 done, 1 failed, ETA ") and "(002: exit 1)" in lines[1]


@pytest.mark.e2e
def test_two_tiny_runs_in_parallel_then_resumed(tmp_path):
    """Two 6 s runs of a two-vehicle cut of the paper scenario at once (loss 0 and 0.5,
    --no-plots): one CSV row each, the loss shows in the figures, the sweep's plot is written,
    the runs drew none, and no run pinned its processes. The same command again runs nothing;
    with one run's folder incomplete, runs only that one."""
    out = tmp_path / "sweep"
    argv = [sys.executable, "-m", "gcs_tools.sweep", str(lean_pair(tmp_path)),
            "--set", "comms.loss.p=0,0.5", "--jobs", "2", "--duration", "6", "--window", "3",
            "--plot", "loss_ratio", "--no-plots", "--out", str(out)]
    proc = subprocess.run(argv, cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    rows = list(csv.DictReader(open(out / "sweep.csv")))
    assert [float(r["comms.loss.p"]) for r in rows] == [0.0, 0.5]
    for r in rows:
        assert r["exit_status"] == "0"
        assert float(r["final_cross_track_m"]) > 0.0  # the vehicles start 20-35 m off
        # 6 s is all approach: no end-window figures, and the row says why
        assert r["formation_speed_m_s"] == "" and r["formation_error_m"] == ""
        assert r["unsettled"].startswith("not settled by the end; the end window starts at t = ")
        assert r["unsettled"].endswith(": no end-window figures")
        assert (out / "runs" / r["run"] / "telemetry.tlog").stat().st_size > 0
        assert (out / "runs" / r["run"] / "telemetry.csv").stat().st_size > 0
        assert not list((out / "runs" / r["run"]).glob("*.png"))  # --no-plots reached it
        # Parallel runs are not pinned to CPUs (each would pin its plant to the same one).
        assert "pinned to CPU" not in (out / "runs" / r["run"] / "mission.log").read_text()
    if rows[0]["loss_ratio"]:  # summary.json figures (gcs_tools.results.report), when written
        assert float(rows[0]["loss_ratio"]) == 0.0
        assert 0.3 < float(rows[1]["loss_ratio"]) < 0.7
    assert (out / "sweep_loss_ratio.png").stat().st_size > 1000
    for r in rows:
        assert r["attempts"] == "1" and r["worker"] and float(r["wall_s"]) > 0
    tlogs = {r["run"]: (out / "runs" / r["run"] / "telemetry.tlog").stat().st_mtime_ns
             for r in rows}

    again = subprocess.run(argv, cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert again.returncode == 0, again.stdout + again.stderr
    assert "all 2 runs already complete" in again.stdout
    assert "2 of 2 run(s) had not settled when the end window (3 s) starts" in proc.stderr
    assert list(csv.DictReader(open(out / "sweep.csv"))) == rows
    (out / "runs" / rows[1]["run"] / sweep.ROW_FILE).unlink()  # as if interrupted
    third = subprocess.run(argv, cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert third.returncode == 0, third.stdout + third.stderr
    assert "1 already complete there, skipped" in third.stdout
    after = {r["run"]: (out / "runs" / r["run"] / "telemetry.tlog").stat().st_mtime_ns
             for r in rows}
    assert after[rows[0]["run"]] == tlogs[rows[0]["run"]]
    assert after[rows[1]["run"]] != tlogs[rows[1]["run"]]
    saved = json.loads((out / "runs" / rows[1]["run"] / sweep.ROW_FILE).read_text())
    assert saved["row"]["exit_status"] == 0


def test_default_jobs_are_half_the_cores_but_at_least_two():
    assert [sweep.default_jobs(n) for n in (1, 2, 3, 4, 16)] == [2, 2, 2, 2, 8]
    assert sweep.parse_args(["s.yaml", "--out", "o"]).jobs is None  # balanced_jobs, later
    assert sweep.parse_args(["s.yaml", "--out", "o", "--jobs", "5"]).jobs == 5


def test_the_last_round_runs_whole_when_half_again_as_many_at_once_make_it_shorter():
    on_2 = [sweep.balanced_jobs(runs, cores=2) for runs in range(1, 11)]
    # 3 runs: one round of 3, not 2 + 1 alone; 5: 3 + 2, not 2 + 2 + 1; 7: 2 (3 + 3 + 1 is
    # no shorter).
    assert on_2 == [1, 2, 3, 2, 3, 2, 2, 2, 3, 2]
    # 16 cores (8 at once): 9 runs in one round, 17 in two of 9; 13 stay 8 + 5 (12 + 1 is
    # longer).
    assert [sweep.balanced_jobs(r, cores=16) for r in (8, 9, 12, 13, 17, 40)] == [
        8, 9, 12, 8, 9, 8]

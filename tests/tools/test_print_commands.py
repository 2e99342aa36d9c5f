"""``mission.py S --print-commands --ports auto`` prints lines that work pasted as
printed on a shared machine: the plant gets the same --duration, and the attach line names each
vehicle's GCS port (not the contract ports some other run may own)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from tests.helpers.e2e import ROOT, SCENARIOS
from tests.helpers.proctree import descendants, gone_within, kill_all

pytestmark = [pytest.mark.e2e, pytest.mark.timeout(240)]


def _print(*extra: str) -> list[str]:
    res = subprocess.run([sys.executable, str(ROOT / "gcs_tools" / "mission.py"),
                          str(SCENARIOS / "paper-fig3.4.yaml"), "--print-commands", *extra],
                         cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stderr
    return res.stdout.strip().splitlines()


def test_attach_line_names_the_printed_ports_and_duration():
    lines = _print("--ports", "auto", "--duration", "7")
    plant, *autopilots, attach = lines
    assert "--duration 7" in plant and "--duration 7" in attach
    for j, line in enumerate(autopilots, 1):
        gcs = line.split("--gcs-port ")[1].split()[0]
        assert f"--vehicle {j}=127.0.0.1:{gcs}" in attach
    assert "14540" not in attach


def test_printed_commands_run_the_scenario_pasted_as_printed(tmp_path: Path):
    lines = _print("--ports", "auto", "--duration", "5")
    # The plant exits at the duration; the autopilots serve until stopped (as a user would).
    script = "\n".join([*lines[:-1], lines[-1] + f" --out {tmp_path / 'run'} --quiet",
                        "rc=$?", "kill $(jobs -p)", "wait", "exit $rc"])
    # "python" as printed: the environment's python first on PATH
    env = {**os.environ, "PATH": str(Path(sys.executable).parent) + os.pathsep
           + os.environ.get("PATH", "")}
    shell = subprocess.Popen(["bash", "-c", script], cwd=ROOT, env=env, stdout=subprocess.PIPE,
                             stderr=subprocess.STDOUT, text=True, start_new_session=True)
    seen = set()
    try:
        out, _ = shell.communicate(timeout=180)
    except subprocess.TimeoutExpired:
        seen = descendants(shell.pid)
        os.killpg(shell.pid, signal.SIGTERM)
        out, _ = shell.communicate(timeout=30)
        kill_all(gone_within(seen, 10.0))
        raise AssertionError(f"the pasted commands did not finish:\n{out}") from None
    assert shell.returncode == 0, out
    assert (tmp_path / "run" / "telemetry.csv").exists(), out
    rows = (tmp_path / "run" / "telemetry.csv").read_text().splitlines()
    t_last = max(float(r.split(",")[0]) for r in rows[1:])
    assert 4.5 <= t_last < 5.0  # the plant ran the printed duration, not the scenario's 300 s

"""bench.phases' timeline: the plant's cycles sorted by what happened in them."""

from __future__ import annotations

import json
from pathlib import Path

from bench import phases


def _write(folder: Path, module: str, pid: int, starts: dict[str, list[int]]) -> None:
    (folder / f"{module}.{pid}.json").write_text(
        json.dumps({"module": module, "timers": {}, "starts": starts}))


def test_cycles_are_sorted_by_what_happened_in_them(tmp_path: Path) -> None:
    us = 1000  # ns
    # Five cycles starting every 300 us but the third (a delivery) and fourth (telemetry) long.
    cycle_starts = [0, 300 * us, 600 * us, 1100 * us, 1500 * us, 1800 * us]
    _write(tmp_path, "plant_sim", 1, {
        "send the states": cycle_starts,
        "  the fates of the step (Relay.step)": [650 * us],
    })
    _write(tmp_path, "autopilot", 2, {"      frame, batch and send them": [1200 * us]})
    _write(tmp_path, "autopilot", 3, {})
    lines = phases.timeline(tmp_path)
    assert lines[0].startswith("cycles by what happened in them (5 cycles, mean 360 us, "
                               "plain median 300 us)")
    rows = {line.split("  ")[1].strip(): line for line in lines[1:]}
    assert set(rows) == {"plain", "records out", "telemetry out"}
    assert "3 cycles" in rows["plain"] and "adds    0.0 us" in rows["plain"]
    assert "1 cycles" in rows["records out"] and "mean    500" in rows["records out"]
    assert "adds   40.0 us" in rows["records out"]  # (500 - 300) / 5
    assert "adds   20.0 us" in rows["telemetry out"]  # (400 - 300) / 5


def test_no_cycles_no_table(tmp_path: Path) -> None:
    _write(tmp_path, "plant_sim", 1, {})
    assert phases.timeline(tmp_path) == ["timeline: no cycles recorded"]

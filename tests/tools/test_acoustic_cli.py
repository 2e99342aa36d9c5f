"""The link-budget command and the acoustic study's command line:
``python -m comms.acoustic --reach`` needs no ``--range``; ``--scenario`` takes the scenario's
``comms.max_range``; ``gcs_tools.acoustic_study --help`` explains ``--scenario``."""

from __future__ import annotations

import json

import pytest

from comms.acoustic.__main__ import main
from comms.acoustic.physics import reach_m
from comms.config import AcousticConfig
from gcs_tools.sweeps import acoustic_study
from tests.helpers import ROOT

SCENARIO = ROOT / "scenarios" / "acoustic-physics.yaml"  # comms.max_range: 1500


def _out(capsys, *argv: str) -> list[dict]:
    assert main(list(argv)) == 0
    return [json.loads(line) for line in capsys.readouterr().out.splitlines()]


def test_reach_alone(capsys) -> None:
    (row,) = _out(capsys, "--reach")
    assert row["reach_m"] == pytest.approx(reach_m(AcousticConfig()))
    assert row["max_range_m"] == row["reach_m"]  # no max range given: the reach bounds it


def test_scenario_max_range_is_used(capsys) -> None:
    *rows, reach = _out(capsys, "--scenario", str(SCENARIO), "--range", "1000,2000", "--reach")
    assert reach["max_range_m"] == 1500.0 and reach["reach_m"] > 1500.0
    assert [r["beyond_max_range"] for r in rows] == [False, True]
    (reach,) = _out(capsys, "--scenario", str(SCENARIO), "--reach", "--max-range", "900")
    assert reach["max_range_m"] == 900.0
    (row,) = _out(capsys, "--range", "100")
    assert "beyond_max_range" not in row  # no max range: nothing to say


def test_neither_range_nor_reach_is_refused(capsys) -> None:
    with pytest.raises(SystemExit) as e:
        main([])
    assert e.value.code == 2
    assert "give --range M1,M2,... or --reach" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["--reach", "--max-range", "-3"])
    assert "max_range" in capsys.readouterr().err


def test_acoustic_study_help_explains_scenario(capsys) -> None:
    with pytest.raises(SystemExit):
        acoustic_study.parse_args(["--help"])
    text = capsys.readouterr().out
    block = text[text.index("--scenario SCENARIO  "):text.index("--scales SCALES  ")]
    assert "base scenario" in block and "acoustic-physics.yaml" in block

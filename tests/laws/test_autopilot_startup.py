"""The autopilot imports its own navigation filter (autopilot.ins, with the ardupilotmega
MAVLink dialect for the DVL's messages) only for ``navigation: ins``: they were a tenth of
every autopilot's start-up, and a run starts one per vehicle (bench/README.md)."""

from __future__ import annotations

import subprocess
import sys

from autopilot.__main__ import _navigation
from tests.helpers import ROOT
from tests.helpers.e2e import SCENARIOS

_LAZY = ("autopilot.ins", "autopilot.nav_filter", "comms.navlink",
         "pymavlink.dialects.v20.ardupilotmega")


def test_the_autopilot_starts_without_its_navigation_filter() -> None:
    probe = ("import sys, autopilot.__main__ as m; "
             f"print(sorted(n for n in {_LAZY!r} if n in sys.modules))")
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True,
                         timeout=60, cwd=ROOT, check=True).stdout
    assert out.strip() == "[]"


def test_the_filter_comes_with_navigation_ins_only() -> None:
    assert _navigation(None) is None
    assert _navigation(str(SCENARIOS / "paper-fig3.4.yaml")) is None
    ins = _navigation(str(SCENARIOS / "survey-ins-low-cost.yaml"))
    assert type(ins).__name__ == "Ins" and type(ins).__module__ == "autopilot.ins"

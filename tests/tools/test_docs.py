"""The documentation says what the code does: docs/INTERFACES.md gives the modes of
the identity the vehicles declare (PX4's, not ArduSub's 3 = AUTO / 19 = MANUAL), and the README
is a newcomer's page that links the reference pages it no longer holds."""

from __future__ import annotations

import re

from pymavlink.dialects.v20 import common as M

from comms.flight_modes import AUTOPILOT, FlightMode
from tests.helpers import ROOT


def test_interfaces_gives_the_modes_the_vehicles_declare() -> None:
    text = (ROOT / "docs" / "INTERFACES.md").read_text()
    assert AUTOPILOT == M.MAV_AUTOPILOT_PX4
    assert "ArduSub's numbers" not in text and "19 = MANUAL" not in text
    for mode in FlightMode:
        main, sub = mode.value
        named = (f"{mode.name} = main {main}" + (f" / sub {sub}" if sub else ""))
        assert named in text, named
    assert "main << 16 | sub << 24" in text
    assert FlightMode.MISSION.custom_mode == 4 << 16 | 4 << 24


def test_docs_links_resolve() -> None:
    """Every relative link of README.md and docs/*.md names a file that exists."""
    for page in [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]:
        for target in re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", page.read_text()):
            if "://" in target or target.startswith("mailto:"):
                continue
            assert (page.parent / target).exists(), f"{page.name}: {target}"


def test_readme_is_a_newcomers_page_that_links_the_rest() -> None:
    """The README is short enough for a newcomer to find that navigation is ideal, where the
    parameters are documented and fleet's timeout, and links the pages that hold the rest."""
    text = (ROOT / "README.md").read_text()
    assert len(text.splitlines()) < 120
    for words in ("make demo", "make test", "make clients", "docs/img/paper-fig3.4-overview.png",
                  "](docs/parameters.md)", "navigation: ins", "--hold-timeout",
                  "gcs_tools/mission.py SCENARIO"):
        assert words in text, words
    # the reference material it held lives on in docs/ pages it links
    moved = {"gcs-tools.md": "## Your own ground station", "protocols.md": "## The clock",
             "scenarios.md": "## Scenario files", "sweeps.md": "## Sweeps and Monte-Carlo runs",
             "acoustic.md": "# The acoustic channel from physics",
             "troubleshooting.md": "## When things go wrong", "development.md": "## Tests",
             "currents-and-turns.md": "**Integral LOS**", "run-folder.md": "mavsummarize.py"}
    for page, heading in moved.items():
        assert f"](docs/{page})" in text, page
        assert heading in (ROOT / "docs" / page).read_text(), (page, heading)

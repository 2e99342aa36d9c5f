"""Suite-wide test settings.

Every test has a time limit (pytest-timeout; ``timeout`` in pyproject.toml, 300 s), so a hang
fails fast with a traceback. End-to-end tests (marker ``e2e``: real processes, a whole mission)
get 600 s unless they set their own ``@pytest.mark.timeout``: on a loaded machine a run takes
several times its quiet wall time.

The end-to-end tests are collected first: under pytest-xdist each worker then starts on the
long runs and the suite ends on short tests, instead of one worker finishing a four-minute run
alone while the other has nothing left to do.

``paper_run`` is one mission.py run of the paper's scenario, shared by the tests that check
it (the formation, the run folder and report, the MAVSDK comparison): the same run whoever
asks, as runs are functions of their scenario and seed. Its users carry
``@pytest.mark.xdist_group("paper_run")`` so that ``--dist loadgroup`` (make test) sends them
to one worker and the run happens once; without it, each worker runs it once.

Likewise a test that uses a module-scoped fixture (a vehicle or a fleet started once for its
module) joins the xdist group of its module, unless it has a group already: otherwise
``--dist loadgroup`` spreads the module's tests over the workers and each starts the fixture's
processes again.
"""

from __future__ import annotations

import os

import pytest

from comms import busy_wait

# Every process of the suite is single-threaded numerics: OpenBLAS's thread pool only costs
# start-up CPU (~0.13 s per process here), and the suite starts hundreds of processes.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
# make test runs three missions at once on two CPUs: a process that busy-waits for its answer
# (comms.busy_wait) takes the CPU the process it waits for needs. Off, as
# gcs_tools.sweep turns it off for parallel runs (three concurrent 60 s paper runs here: 28
# CPU-s against 31-33 with the default budgets, alternated).
for _name, _value in busy_wait.OFF.items():
    os.environ.setdefault(_name, _value)

E2E_TIMEOUT = 600.0


def _uses_a_module_fixture(item: pytest.Item) -> bool:
    info = getattr(item, "_fixtureinfo", None)  # pytest's own record of the test's fixtures
    if info is None:
        return False
    return any(defs and defs[-1].scope == "module" for defs in info.name2fixturedefs.values())


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    for item in items:
        if item.get_closest_marker("e2e") and item.get_closest_marker("timeout") is None:
            item.add_marker(pytest.mark.timeout(E2E_TIMEOUT))
        if item.get_closest_marker("xdist_group") is None and _uses_a_module_fixture(item):
            item.add_marker(pytest.mark.xdist_group(item.module.__name__))
    items.sort(key=lambda item: item.get_closest_marker("e2e") is None)  # stable: e2e first


@pytest.fixture(scope="session")
def paper_run(tmp_path_factory: pytest.TempPathFactory):
    """tests.helpers.e2e.PaperRun of ``mission.py scenarios/paper-fig3.4.yaml --duration 150
    --json`` (with its plots and progress lines), run once per test session (per worker under
    xdist)."""
    from tests.helpers.e2e import PAPER_RUN_DURATION, run_paper

    return run_paper(tmp_path_factory.mktemp("paper-run"), PAPER_RUN_DURATION)

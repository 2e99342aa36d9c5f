"""The plant process starts without scipy and still loads its kernels from numba's cache
(plant_sim.jit_startup: numba's BLAS probe would import scipy.linalg, ~0.3 s CPU a start)."""

from __future__ import annotations

import os
import subprocess

import pytest

from tests.helpers.e2e import SCENARIOS
from tests.helpers.faults import free_port, plant_argv


def _held_plant() -> subprocess.CompletedProcess[str]:
    """A real ``python -m plant_sim`` that never hears a vehicle: it sends its held t = 0 state
    (the first kernel call, navigation_rows) and gives up after 0.2 s. ``-X importtime`` lists
    every module it imported on stderr; NUMBA_DEBUG_CACHE says where its kernels came from."""
    argv = plant_argv(SCENARIOS / "paper-fig3.4.yaml", {j: free_port() for j in (1, 2, 3)},
                      "--hold-timeout", "0.2")
    argv[1:1] = ["-X", "importtime"]
    return subprocess.run(argv, capture_output=True, text=True, timeout=60,
                          env={**os.environ, "NUMBA_DEBUG_CACHE": "1"})


@pytest.mark.timeout(120)
def test_plant_starts_without_scipy_linalg_and_loads_kernels_from_cache():
    res = _held_plant()
    if "data loaded from" not in res.stdout:  # a stale cache (fresh clone, edited kernel):
        res = _held_plant()  # the first run compiled and saved it
    assert res.returncode == 3, res.stderr  # the hold timeout: it got past its first state
    imported = [line.split("|")[-1].strip() for line in res.stderr.splitlines()
                if line.startswith("import time:")]
    assert "plant_sim.dynamics" in imported and "numba.np.arraymath" in imported
    assert not [m for m in imported if m.startswith("scipy.linalg")]
    loaded = [line for line in res.stdout.splitlines() if "data loaded from" in line]
    assert any("navigation_rows" in line for line in loaded), res.stdout
    assert "data saved to" not in res.stdout  # nothing compiled: the cache served it

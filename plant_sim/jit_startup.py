"""Cheaper numba start-up for the plant process: numba's BLAS probe without scipy.

The first call of any numba kernel, even one loaded from the on-disk cache, initialises
numba's CPU target (``numba.core.cpu.CPUContext.load_additional_registries``), which imports
``numba.np.arraymath``. That module asks at import time whether a BLAS exists
(``_HAVE_BLAS = _check_blas()``, numba 0.6x) by importing ``scipy.linalg.cython_blas``, which
drags in all of scipy.linalg: about a third of a second of CPU, in every plant start (the
test suite starts the plant ~60 times). The answer only selects how numba compiles
``np.dot``-style inner products (``_get_inner_prod``); the plant's kernels
(plant_sim.dynamics, plant_sim.sensors) use no BLAS or LAPACK routine at all, so for them the
answer changes nothing: the same machine code, loaded from the same cache.

:func:`skip_blas_probe` therefore imports ``numba.np.arraymath`` once with numba's probe
answering "no BLAS" (without importing scipy), then puts the probe back. Only the plant's
entry point (``python -m plant_sim``) calls it; a process that imports plant_sim as a library
(tests, bench, a notebook that also uses numba's np.dot) keeps numba's own behaviour.
tests/laws/test_plant_startup.py checks that the plant's kernels then load from the cache
without importing scipy.linalg.
"""

from __future__ import annotations

import sys


def _no_blas() -> None:
    raise ImportError("BLAS probe skipped by plant_sim.jit_startup: the plant's kernels use none")


def skip_blas_probe() -> bool:
    """Import ``numba.np.arraymath`` with its BLAS probe answering "none"; False (doing
    nothing) if it was imported already, when the probe has run, or if this numba has no such
    probe (tests/laws/test_plant_startup.py then fails: scipy.linalg is back)."""
    if "numba.np.arraymath" in sys.modules:
        return False
    try:
        from numba.np import linalg  # arraymath binds linalg.ensure_blas on import
    except ImportError:  # another numba layout: its own start-up, merely slower
        return False
    probe = getattr(linalg, "ensure_blas", None)
    if probe is None:
        return False
    linalg.ensure_blas = _no_blas
    try:
        import numba.np.arraymath  # noqa: F401  (sets _HAVE_BLAS once, here)
    finally:
        linalg.ensure_blas = probe  # anything compiled later that needs BLAS still gets it
    return True

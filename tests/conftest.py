"""Suite-wide test settings.

Every test has a time limit (pytest-timeout; ``timeout`` in pyproject.toml, 300 s), so a hang
fails fast with a traceback. End-to-end tests (marker ``e2e``: real processes, a whole mission)
get 600 s unless they set their own ``@pytest.mark.timeout``: on a loaded machine a run takes
several times its quiet wall time.
"""

from __future__ import annotations

import pytest

E2E_TIMEOUT = 600.0


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    for item in items:
        if item.get_closest_marker("e2e") and item.get_closest_marker("timeout") is None:
            item.add_marker(pytest.mark.timeout(E2E_TIMEOUT))

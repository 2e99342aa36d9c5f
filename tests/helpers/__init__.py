"""Helpers shared by the test modules (imported as ``tests.helpers.<module>``).

- ``e2e``: start ``mission.py`` on a scenario and read its run folder.
- ``faults``: a process harness with logs, a raw MAVLink GCS, free ports, small waits.
- ``mavfuzz``: malformed and hostile MAVLink corpora.
- ``standins``: a fake vehicle (the autopilot's side of the GCS protocols) and the stand-in
  plant and autopilot processes the mission runner's tests launch (run as a script).
"""

import os
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[2]
"""The repository root (the folder holding ``pyproject.toml``)."""


def first_heartbeat(link: Any, timeout: float) -> Any:
    """The vehicle's HEARTBEAT once a ground-station link (gcs_tools.link.client.VehicleLink)
    has one, as the runner waits for it (``link.last_heartbeat``), within ``timeout`` wall s."""
    deadline = time.monotonic() + timeout
    while link.last_heartbeat is None:
        if time.monotonic() > deadline:
            raise AssertionError(f"vehicle {link.sysid}: no HEARTBEAT within {timeout:g} s")
        time.sleep(0.01)
    return link.last_heartbeat


def process_alive(pid: int) -> bool:
    """Whether process ``pid`` exists and is not an unreaped zombie."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:
        return Path(f"/proc/{pid}/stat").read_text().split(")")[-1].split()[0] != "Z"
    except OSError:
        return False

"""Generated formations for the benchmark's ``scale`` and ``realtime`` cases."""

from __future__ import annotations

from typing import Any

from scenario.defaults import MAX_VEHICLES

COLUMNS = 5  # vehicles side by side in one row of the formation
SPACING = 10.0  # m between neighbours, along-track and cross-track


def formation(n: int, duration: float, name: str | None = None) -> dict[str, Any]:
    """A scenario dict of ``n`` vehicles (1..MAX_VEHICLES) on one straight line at 50 m depth.

    Rows of up to COLUMNS vehicles SPACING apart (D_y), rows SPACING apart along the track
    (D_x), all at the path's depth (D_z = 0). Each vehicle starts a few metres off its place
    (along-track -3..+3 m, cross-track -6..+6 m and -4..+4 m in depth) at 1 m/s, so the laws
    have something to do. The links form a ring (j with j+1, n with 1; a chain for n = 2):
    connected, and each vehicle has two neighbours whatever n is, so the per-vehicle
    coordination load stays the same as n grows.
    """
    if not 1 <= n <= MAX_VEHICLES:
        raise ValueError(f"n must be in 1..{MAX_VEHICLES}")
    rows = (n + COLUMNS - 1) // COLUMNS
    vehicles = []
    for k in range(n):
        row, col = divmod(k, COLUMNS)
        d_x = SPACING * (rows - 1 - row)
        d_y = SPACING * (col - (min(COLUMNS, n) - 1) / 2)
        vehicles.append({
            "id": k + 1,
            "offset": [d_x, d_y, 0.0],
            "start": {"along": d_x + 3.0 * ((k % 3) - 1),
                      "cross_track": [6.0 * ((k % 5) - 2) / 2, 4.0 * ((k % 3) - 1)],
                      "u": 1.0},
        })
    links = [[k, k + 1, 2.0] for k in range(1, n)]
    if n > 2:
        links.append([n, 1, 2.0])
    return {
        "name": name or f"bench-n{n}",
        "duration": duration,
        "path": [[0.0, 0.0, 50.0], [5000.0, 0.0, 50.0]],
        "speed": 1.5,
        "formation": {"a": 0.5, "links": links},
        "vehicles": vehicles,
    }

"""The plant's separation watch: the true distance of every pair of vehicles, every step.

Only the plant knows where the vehicles are (their navigation may be wrong); so it checks
d_ij(t) = |p_i(t) - p_j(t)| of the true positions (NED, the body origins) for every pair i < j
after every control period. A pair whose distance falls below the limit L =
max(``safety.min_separation``, hull length) starts a *violation*; it ends when the distance is
back above L + HYSTERESIS (so a pair hovering at the limit is one violation, not hundreds). A
violation in which the distance fell below the hull length h (two hulls of length h can touch
only when their centres are closer than h) is a *collision*. The closest approach of the whole
run (distance, pair, time; at 1 mm resolution, the first time it is reached) is reported once it
has stood for CLOSEST_HOLD of simulated time (one report per local minimum, not one per step on
the way down) and is CLOSEST_DROP below the last one told (a formation settling onto its design
distance is not news every second), and at the end, exactly.

Pure: :meth:`SeparationWatch.update` takes the time and the positions and returns the reports
(comms.safety_text.SafetyText) to send; plant_sim.server logs them and sends each as a
STATUSTEXT to the pair's vehicles, which relay it to the GCS; :meth:`SeparationWatch.summary` is
summary.json's ``safety`` as the plant saw it (it logs it at the end as ``safety {json}``).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import common as M

from comms.safety_text import SafetyText
from plant_sim import dynamics as dyn
from scenario.defaults import HULL_LENGTH
from scenario.model import Scenario

HYSTERESIS = 0.1  # m above the limit before a violation ends
SMALL_FLEET_PAIRS = 45  # up to 10 vehicles the pairs are checked in plain floats
CLOSEST_HOLD = 1.0  # simulated s a new closest approach must stand before it is reported
CLOSEST_DROP = 0.01  # during the run, only a closest approach 1 % below the last one told


@dataclass
class _Episode:
    start: float
    min_d: float
    t_min: float
    collision: bool = False


class SeparationWatch:
    """Every pair's true distance against ``limit`` (m) and the hull length ``hull`` (m)."""

    def __init__(self, ids: list[int], limit: float, hull: float = HULL_LENGTH) -> None:
        self.ids = list(ids)
        self.limit = max(limit, hull)
        self.min_separation = limit
        self.hull = hull
        n = len(self.ids)
        self._i, self._j = np.triu_indices(n, 1)
        self._pairs = list(zip(self._i.tolist(), self._j.tolist(), strict=True))
        self._open: dict[int, _Episode] = {}  # pair index -> its violation
        self.violations: list[dict[str, Any]] = []
        self.closest: tuple[float, int, float] | None = None  # (d, pair index, t)
        self._closest_told: tuple[float, int, float] | None = None

    @classmethod
    def for_scenario(cls, sc: Scenario) -> SeparationWatch:
        return cls([v.id for v in sc.vehicles], sc.min_separation)

    def _pair(self, k: int) -> tuple[int, int]:
        a, b = self.ids[int(self._i[k])], self.ids[int(self._j[k])]
        return (a, b) if a < b else (b, a)

    def update(self, t: float, pos: np.ndarray) -> list[SafetyText]:
        """The reports of the positions ``pos`` ((N, 3), NED m, in ``ids`` order) at time t (s)."""
        if not self._pairs:
            return []
        d2 = self._distances_sq(pos)
        out: list[SafetyText] = []
        k = min(range(len(d2)), key=d2.__getitem__)
        if self.closest is None or round(math.sqrt(d2[k]), 3) < round(self.closest[0], 3):
            self.closest = (math.sqrt(d2[k]), k, t)  # a new low at the texts' 1 mm resolution
        elif self._closest_news(CLOSEST_DROP) and t - self.closest[2] >= CLOSEST_HOLD:
            out.append(self._tell_closest())
        limit2 = self.limit * self.limit
        if d2[k] < limit2:  # the closest pair is the first to cross: nothing to do otherwise
            for k in (k for k in range(len(d2)) if d2[k] < limit2):
                dk = math.sqrt(d2[k])
                ep = self._open.get(k)
                if ep is None:
                    ep = self._open[k] = _Episode(t, dk, t)
                    out.append(SafetyText("start", self._pair(k), dk, t, limit=self.limit))
                elif round(dk, 3) < round(ep.min_d, 3):  # at 1 mm, the first time (closest)
                    ep.min_d, ep.t_min = dk, t
                if dk < self.hull and not ep.collision:
                    ep.collision = True
                    out.append(SafetyText("collision", self._pair(k), dk, t))
        if self._open:
            apart2 = (self.limit + HYSTERESIS) ** 2
            for k in [k for k in self._open if d2[k] >= apart2]:
                out.append(self._close(k, t))
        return out

    def _distances_sq(self, pos: np.ndarray) -> list[float]:
        """Squared distance of every pair: plain floats for a few vehicles (numpy's per-call
        overhead dominates: bench/README.md, "The separation watch"), numpy for many."""
        if len(self._pairs) > SMALL_FLEET_PAIRS:
            diff = pos[self._i] - pos[self._j]
            return np.einsum("ij,ij->i", diff, diff).tolist()
        rows = pos.tolist()
        out = []
        for a, b in self._pairs:
            p, q = rows[a], rows[b]
            dx, dy, dz = p[0] - q[0], p[1] - q[1], p[2] - q[2]
            out.append(dx * dx + dy * dy + dz * dz)
        return out

    def step(self, t: float, states: np.ndarray, final: bool = False) -> list[SafetyText]:
        """:meth:`update` with the plant's states (N, STATE_SIZE) at time t, or at the end
        (``final``) :meth:`finish`."""
        return self.finish(t) if final else self.update(t, true_positions(states))

    def _closest_news(self, drop: float = 0.0) -> bool:
        """A closest approach not told yet, lower than the last one told by more than the
        fraction ``drop`` of it. ``closest`` moves only for a lower distance at the texts' 1 mm
        resolution (the first time a distance is reached counts), so the plant's summary and
        the one the GCS makes from the texts name the same pair and time."""
        if self.closest is None or self.closest == self._closest_told:
            return False
        told = self._closest_told
        return told is None or self.closest[0] < (1.0 - drop) * told[0]

    def _tell_closest(self) -> SafetyText:
        assert self.closest is not None
        self._closest_told = self.closest
        d, k, t = self.closest
        return SafetyText("closest", self._pair(k), d, t)

    def _close(self, k: int, t: float) -> SafetyText:
        ep = self._open.pop(k)
        pair = self._pair(k)
        self.violations.append({"pair": list(pair), "start_s": round(ep.start, 3),
                                "end_s": round(t, 3), "min_m": round(ep.min_d, 3),
                                "t_min_s": round(ep.t_min, 3), "collision": ep.collision})
        return SafetyText("end", pair, ep.min_d, ep.t_min, t_end=t)

    def finish(self, t: float) -> list[SafetyText]:
        """End of the run at time t: close the open violations, tell the closest approach."""
        out = [self._close(k, t) for k in list(self._open)]
        if self._closest_news():
            out.append(self._tell_closest())
        return out

    def summary(self) -> dict[str, Any]:
        """``safety`` of summary.json as the plant saw it (docs/safety.md)."""
        d, k, t = self.closest if self.closest is not None else (math.nan, -1, math.nan)
        return {
            "min_separation_m": round(d, 3) if k >= 0 else None,
            "pair": list(self._pair(k)) if k >= 0 else None,
            "t_s": round(t, 3) if k >= 0 else None,
            "violations": list(self.violations),
            "limit_m": self.limit,
            "hull_m": self.hull,
            "collisions": sum(v["collision"] for v in self.violations),
        }


def true_positions(states: np.ndarray) -> np.ndarray:
    """(N, 3) true NED positions from the plant's (N, STATE_SIZE) states."""
    return states[:, dyn.IX:dyn.IZ + 1]


def log_level(r: SafetyText) -> int:
    """The plant log's level of a report: a collision an error, a violation a warning."""
    return {"collision": logging.ERROR, "start": logging.WARNING}.get(r.kind, logging.INFO)


def severity(r: SafetyText) -> int:
    """The STATUSTEXT severity of a report (MAV_SEVERITY)."""
    return {"collision": M.MAV_SEVERITY_CRITICAL,
            "start": M.MAV_SEVERITY_WARNING}.get(r.kind, M.MAV_SEVERITY_INFO)

"""summary.json's ``safety``: the true separation of the vehicles, from the plant's reports.

The plant watches the true distance of every pair (plant_sim.separation) and reports each
violation, collision and closest approach as a STATUSTEXT that the vehicles relay to the GCS
(comms.safety_text); the tlog holds them, so the figures here are the truth, not the vehicles'
navigation. Each report reaches the GCS once per vehicle of its pair: the same report twice is
one report.

``safety``: ``min_separation_m``, ``pair`` [i, j], ``t_s``: the closest approach of the run;
``violations``: one entry per time a pair came closer than the limit (``pair``, ``start_s``,
``end_s`` (null: still closer at the end of the telemetry), ``min_m``, ``t_min_s``,
``collision``: closer than the hull length); ``limit_m`` (``safety.min_separation``, at least the
hull length), ``hull_m``, ``collisions``. None when the tlog has no report of the plant (a tlog
of another recorder that missed the STATUSTEXTs); with one vehicle there is no pair.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

from comms.safety_text import SafetyText, parse
from scenario.defaults import HULL_LENGTH
from scenario.model import Scenario


def reports(texts: Iterable[tuple[float, int, int, str]]) -> list[SafetyText]:
    """The plant's separation reports among (wall, sysid, severity, text), each once, in order."""
    seen: set[SafetyText] = set()
    out: list[SafetyText] = []
    for _wall, _sysid, _severity, text in texts:
        r = parse(text)
        if r is not None and r not in seen:
            seen.add(r)
            out.append(r)
    return out


def safety_summary(texts: Iterable[tuple[float, int, int, str]],
                   sc: Scenario) -> dict[str, Any] | None:
    """``safety`` of summary.json (module docstring) from the tlog's STATUSTEXTs."""
    limit = max(sc.min_separation, HULL_LENGTH)
    base: dict[str, Any] = {"min_separation_m": None, "pair": None, "t_s": None,
                            "violations": [], "limit_m": limit, "hull_m": HULL_LENGTH,
                            "collisions": 0}
    if len(sc.vehicles) < 2:
        return base
    rs = reports(texts)
    if not rs:
        return None
    best = min(rs, key=lambda r: (r.distance, r.t))
    base.update(min_separation_m=best.distance, pair=list(best.pair), t_s=best.t)
    open_: dict[tuple[int, int], dict[str, Any]] = {}
    violations: list[dict[str, Any]] = []
    for r in sorted(rs, key=lambda r: r.t_end if r.kind == "end" else r.t):
        if r.kind == "start":
            v = {"pair": list(r.pair), "start_s": r.t, "end_s": None, "min_m": r.distance,
                 "t_min_s": r.t, "collision": False}
            open_[r.pair] = v
            violations.append(v)
        elif r.kind == "collision" and r.pair in open_:
            open_[r.pair]["collision"] = True
        elif r.kind == "end":
            v = open_.pop(r.pair, None)
            if v is None:  # its start was not received: the end report says the rest
                v = {"pair": list(r.pair), "start_s": None, "collision": False}
                violations.append(v)
            v.update(end_s=r.t_end, min_m=r.distance, t_min_s=r.t)
    base["violations"] = violations
    base["collisions"] = sum(bool(v["collision"]) for v in violations)
    return base


def safety_status(status: str, safety: dict[str, Any] | None) -> str:
    """``completed`` becomes ``completed with N separation violations`` (N > 0), with the
    collisions among them; any other status is kept as it is."""
    n = len(safety["violations"]) if safety else 0
    if not n or not status.startswith("completed"):
        return status
    c = safety["collisions"] if safety else 0
    what = f"completed with {n} separation violation{'s' if n != 1 else ''}"
    if c:
        what += f" ({c} collision{'s' if c != 1 else ''})"
    return what + status[len("completed"):]


def format_safety(safety: dict[str, Any] | None) -> str | None:
    """The summary's line about the separation, or None without one."""
    if safety is None or safety.get("min_separation_m") is None:
        return None
    i, j = safety["pair"]
    n = len(safety["violations"])
    return (f"  safety: closest approach {safety['min_separation_m']:.2f} m (vehicles {i}-{j} "
            f"at t = {safety['t_s']:.1f} s); {n} separation violation{'s' if n != 1 else ''} "
            f"(limit {safety['limit_m']:g} m), {safety['collisions']} collision"
            f"{'s' if safety['collisions'] != 1 else ''}")


def separation_alert(texts: Iterable[str]) -> str:
    """mission.py's status-line note of the plant's reports so far ('' without a violation):
    ``SEPARATION: 2 violations, 1 collision``."""
    rs = [r for r in (parse(x) for x in set(texts)) if r is not None]  # each once
    n = sum(r.kind == "start" for r in rs)
    c = sum(r.kind == "collision" for r in rs)
    if not n:
        return ""
    return (f"SEPARATION: {n} violation{'s' if n != 1 else ''}"
            + (f", {c} collision{'s' if c != 1 else ''}" if c else ""))

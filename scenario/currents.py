"""The scenario's ``ocean`` section and the checks a current must pass.

``ocean.current: [n, e, d]`` is a constant current (NED m/s, as before); ``ocean.gauss_markov``
a varying one (scenario.model.GaussMarkov, integrated by plant_sim.ocean), not both. A current as
fast as the slowest speed the formation may command (speed - formation.a) is refused: the vehicles
could not hold their lines in it. With integral LOS the gains must also leave room: Caharija et
al. (IEEE TCST 2016) need the speed through the water above V_max + sigma.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from comms.config import ConfigError
from scenario import checks as C
from scenario.model import GaussMarkov, Point, Scenario


def parse_ocean(data: Mapping[str, Any]) -> tuple[Point, GaussMarkov | None]:
    """(constant current, Gauss-Markov current or None) of a scenario mapping."""
    ocean = C.section(data, "ocean", "ocean", ("current", "gauss_markov"))
    current = C.point(ocean["current"], "ocean.current") if "current" in ocean else (0.0, 0.0, 0.0)
    if "gauss_markov" not in ocean:
        return current, None
    if any(current):
        raise ConfigError("ocean.current", "give a constant current or ocean.gauss_markov, "
                          "not both")
    key = "ocean.gauss_markov"
    section = C.section(ocean, "gauss_markov", key, GaussMarkov.__dataclass_fields__)

    def nonneg(v: Any, k: str) -> float:
        return C.number(v, k, lo=0.0)

    checks: dict[str, C.Check] = {
        "speed": nonneg, "speed_sigma": nonneg, "speed_max": nonneg,
        "direction": C.number, "direction_sigma": nonneg,
        "vertical": C.number, "vertical_sigma": nonneg,
        "time_constant": C.positive,
        "seed": lambda v, k: C.integer(v, k, 0, 2**32 - 1),
    }
    gm = C.fields(GaussMarkov, section, key, checks)
    if gm.speed > gm.speed_max:
        raise ConfigError(f"{key}.speed", f"mean speed {gm.speed:g} m/s above speed_max "
                          f"{gm.speed_max:g} m/s")
    return current, gm


def check_current(sc: Scenario) -> None:
    """Refuse a current the vehicles cannot hold their lines in (the key named is the
    current's), and integral gains that leave no room for it."""
    gm = sc.ocean_gauss_markov
    key = "ocean.gauss_markov.speed_max" if gm is not None else "ocean.current"
    v_max = sc.max_current()
    slowest = sc.speed - sc.formation.a
    if v_max >= slowest:
        raise ConfigError(key, f"a current of up to {v_max:.3g} m/s is not slower than the "
                          f"slowest speed the formation may command (speed - formation.a = "
                          f"{slowest:.3g} m/s): the vehicles could not hold their lines; lower "
                          "the current or raise speed")
    ctl = sc.controller
    if ctl.guidance == "ilos":
        for name in ("sigma_y", "sigma_z"):
            sigma = getattr(ctl, name)
            if v_max + sigma >= slowest:
                raise ConfigError(f"controller.{name}", f"{sigma:g} m/s too large: integral LOS "
                                  f"needs current ({v_max:.3g}) + sigma below speed - "
                                  f"formation.a = {slowest:.3g} m/s (Caharija et al. 2016)")

"""The scenario's MAVLink parameters for each vehicle: what a GCS uploads before arming.

Names follow docs/INTERFACES.md; :data:`scenario.defaults.TUNABLES` maps each scenario key
to its parameter.
"""

from __future__ import annotations

from scenario.defaults import BY_KEY
from scenario.model import GUIDANCE, Scenario

UPLOAD_ORDER = (
    "controller.u_min", "controller.u_max", "formation.a", "speed",
    "offset", "links",
    "controller.k_u", "controller.k_theta", "controller.k_q", "controller.k_psi",
    "controller.k_r", "controller.lookahead",
    "controller.sigma_y", "controller.sigma_z", "controller.guidance", "turn_radius",
)  # fmt: skip
"""The speed envelope and the bound a go before u_d, so an autopilot that checks (3.50) on
every set sees consistent values."""


def scenario_value(sc: Scenario, key: str) -> float:
    """The value of a :data:`~scenario.defaults.TUNABLES` key (``speed``, ``formation.a``,
    ``turn_radius``, ``controller.<name>``) in the resolved scenario, as its parameter holds
    it (``controller.guidance``: its index in scenario.model.GUIDANCE)."""
    if key == "speed":
        return sc.speed
    if key == "formation.a":
        return sc.formation.a
    if key == "turn_radius":
        return sc.turn_radius
    if key == "controller.guidance":
        return float(GUIDANCE.index(sc.controller.guidance))
    section, name = key.split(".")
    assert section == "controller", key
    return float(getattr(sc.controller, name))


def vehicle_parameters(sc: Scenario, sysid: int) -> list[tuple[str, float]]:
    """The autopilot parameters of vehicle ``sysid``, in upload order (:data:`UPLOAD_ORDER`).

    FORM_D* are the vehicle's offset (D_x, D_y, D_z); FORM_G_i is gamma_ji, 0 when unlinked.
    """
    spec = sc.vehicle_spec(sysid)
    params: list[tuple[str, float]] = []
    for key in UPLOAD_ORDER:
        if key == "offset":
            params += [("FORM_DX", spec.offset[0]), ("FORM_DY", spec.offset[1]),
                       ("FORM_DZ", spec.offset[2])]
        elif key == "links":
            params += [(f"FORM_G_{i}", sc.formation.weight(sysid, i))
                       for i in sc.ids if i != sysid]
        else:
            params.append((BY_KEY[key].param, scenario_value(sc, key)))
    return params

"""Linkage graph of the coordination law (3.51) and the conditions the paper puts on it.

gamma_ji >= 0 are the linkage weights, gamma_ij = gamma_ji, gamma_ii = 0 (Section 3.5). Theorem 3.5
needs the zero eigenvalue of the Laplacian Gamma = diag(sum_j gamma_ij) - [gamma_ij] to be simple.
For a symmetric non-negative weight matrix its multiplicity equals the number of connected
components of the graph (Godsil & Royle, Algebraic Graph Theory, 2001, Lemma 13.1.1), so the
condition reads "the linkage graph is connected", and a failure can name the components.
The speed condition (3.50), u_d in [U_min + a, U_max - a], keeps u_c of (3.51) in (U_min, U_max).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence

import numpy as np


def _fmt(x: float) -> str:
    return f"{x:g}"


def gamma_matrix(ids: Sequence[int], links: Iterable[tuple[int, int, float]]) -> np.ndarray:
    """Weight matrix [gamma_ij] in the order of ``ids`` from undirected links (i, j, weight).

    Pairs not listed are 0. Raises ValueError for a duplicate id, a link naming an unknown id,
    or one pair listed twice with different weights. Values are not checked here: see
    :func:`validate_gamma`.
    """
    ids = list(ids)
    if len(set(ids)) != len(ids):
        raise ValueError(f"duplicate vehicle id in {ids}")
    index = {vid: k for k, vid in enumerate(ids)}
    gamma = np.zeros((len(ids), len(ids)))
    seen: dict[tuple[int, int], float] = {}
    for i, j, weight in links:
        for vid in (i, j):
            if vid not in index:
                raise ValueError(f"link ({i}, {j}) names vehicle {vid}, which is not in {ids}")
        pair = (min(i, j), max(i, j))
        if pair in seen and seen[pair] != weight:
            raise ValueError(f"link {pair} listed twice with weights {seen[pair]} and {weight}")
        seen[pair] = weight
        gamma[index[i], index[j]] = weight
        gamma[index[j], index[i]] = weight
    return gamma


def connected_components(gamma: np.ndarray, ids: Sequence[int] | None = None) -> list[list[int]]:
    """Components of the graph with an edge where gamma_ij > 0, as lists of ids (or indices)."""
    n = len(gamma)
    names = list(ids) if ids is not None else list(range(n))
    unvisited = set(range(n))
    components = []
    while unvisited:
        stack = [min(unvisited)]
        unvisited.discard(stack[0])
        component = []
        while stack:
            k = stack.pop()
            component.append(names[k])
            for m in np.flatnonzero(gamma[k] > 0.0).tolist():
                if m in unvisited:
                    unvisited.discard(m)
                    stack.append(m)
        components.append(sorted(component))
    return components


def validate_gamma(gamma: np.ndarray, ids: Sequence[int] | None = None) -> None:
    """Check the conditions of Section 3.5 and Theorem 3.5; ValueError naming the one that fails.

    Vehicles are named by ``ids`` when given, else by matrix index.
    """
    gamma = np.asarray(gamma, dtype=float)
    if gamma.ndim != 2 or gamma.shape[0] != gamma.shape[1]:
        raise ValueError(f"linkage matrix must be square, got shape {gamma.shape}")
    n = gamma.shape[0]
    names = list(ids) if ids is not None else list(range(n))
    if len(names) != n:
        raise ValueError(f"{len(names)} ids for a {n}x{n} linkage matrix")
    if not np.isfinite(gamma).all():
        k, m = np.argwhere(~np.isfinite(gamma))[0]
        raise ValueError(f"linkage weight gamma[{names[k]},{names[m]}] is not finite "
                         f"({gamma[k, m]})")
    if (gamma < 0.0).any():
        k, m = np.argwhere(gamma < 0.0)[0]
        raise ValueError(f"linkage weight gamma[{names[k]},{names[m]}] = {_fmt(gamma[k, m])} "
                         "is negative (the weights must be >= 0)")
    diagonal = np.flatnonzero(np.diag(gamma) != 0.0)
    if diagonal.size:
        k = diagonal[0]
        raise ValueError(f"gamma[{names[k]},{names[k]}] = {_fmt(gamma[k, k])}: "
                         "a vehicle cannot be linked to itself (gamma_ii must be 0)")
    asymmetric = np.argwhere(gamma != gamma.T)
    if asymmetric.size:
        k, m = asymmetric[0]
        raise ValueError(f"linkage is not symmetric: gamma[{names[k]},{names[m]}] = "
                         f"{_fmt(gamma[k, m])} but gamma[{names[m]},{names[k]}] = "
                         f"{_fmt(gamma[m, k])}")
    components = connected_components(gamma, names)
    if len(components) > 1:
        parts = " and ".join("{" + ", ".join(str(v) for v in c) + "}" for c in components)
        raise ValueError(f"linkage graph is disconnected: the zero eigenvalue of the Laplacian "
                         f"Gamma has multiplicity {len(components)}, Theorem 3.5 needs it simple; "
                         f"components {parts}")


def validate_speed(u_d: float, a: float, u_min: float, u_max: float,
                   linked: bool = True) -> None:
    """Condition (3.50): a > 0 and U_min + a <= u_d <= U_max - a; ValueError naming the bound.

    (3.50) keeps the commands u_c = u_d - g(.) of (3.51), which lie in the band
    [u_d - a, u_d + a], inside the envelope. A vehicle with no links (``linked`` False: a lone
    vehicle, every gamma_ji = 0) has g(0) = 0 and commands u_c = u_d, so the band is not used and
    only U_min <= u_d <= U_max is required."""
    for name, value in (("u_d", u_d), ("a", a), ("U_min", u_min), ("U_max", u_max)):
        if not math.isfinite(value):
            raise ValueError(f"{name} must be finite, got {value}")
    if not linked:
        if not u_min <= u_d <= u_max:
            raise ValueError(f"u_d = {_fmt(u_d)} m/s is outside the speed envelope "
                             f"[U_min, U_max] = [{_fmt(u_min)}, {_fmt(u_max)}] m/s "
                             "(3.49; no links: the band of (3.50) is not used)")
        return
    if not a > 0.0:
        raise ValueError(f"a = {_fmt(a)} m/s: (3.50) needs a > 0")
    if u_d < u_min + a:
        raise ValueError(f"u_d = {_fmt(u_d)} m/s is below U_min + a = {_fmt(u_min)} + {_fmt(a)}"
                         f" = {_fmt(u_min + a)} m/s (3.50)")
    if u_d > u_max - a:
        raise ValueError(f"u_d = {_fmt(u_d)} m/s is above U_max - a = {_fmt(u_max)} - {_fmt(a)}"
                         f" = {_fmt(u_max - a)} m/s (3.50)")


Problem = tuple[str, bool]  # (reason, transient)


def check_linkage(own: int, rows: Mapping[int, Mapping[int, float]],
                  fleet: Sequence[int] | None) -> Problem | None:
    """Whether the linkage matrix the rows make passes Section 3.5 / Theorem 3.5.

    rows[i] = {k: gamma_ik} as vehicle i holds it (rows[own] this vehicle's). fleet: the ids
    that must take part (None: the ids that answered and those this vehicle names). Returns
    (reason, transient) for the first failed condition: a named vehicle outside the fleet, a
    vehicle that has not answered yet (transient: it may be starting), an asymmetric pair (this
    vehicle's first), a disconnected graph; else None.
    """
    own_row = rows[own]
    ids = sorted(fleet) if fleet is not None else sorted(set(rows) | set(own_row) | {own})
    for i in sorted(own_row):
        if i not in ids:
            return f"FORM_G_{i}: vehicle {i} is not in the fleet {ids}", False
    missing = [i for i in ids if i not in rows]
    if missing:
        return (f"no linkage row (FORM_G_*) from vehicle(s) {', '.join(map(str, missing))} "
                "over Zenoh yet", True)
    for i, w in sorted(own_row.items()):
        back = rows[i].get(own, 0.0)
        if back != w:
            return (f"linkage not symmetric: FORM_G_{i} = {w:g} here but vehicle {i} has "
                    f"FORM_G_{own} = {back:g}"), False
    gamma = np.array([[rows[i].get(k, 0.0) for k in ids] for i in ids])
    try:
        validate_gamma(gamma, ids)
    except ValueError as e:
        return str(e), False
    return None

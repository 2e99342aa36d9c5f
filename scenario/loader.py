"""Scenario files: load, validate and resolve every default.

A scenario is a YAML mapping; ``scenarios/paper-fig3.4.yaml`` is the reference and
its comments explain every key.  Only ``path``, ``speed`` and ``vehicles`` are
required.  Every error is a :class:`comms.config.ConfigError` naming the full key
path, e.g. ``vehicles[2].start.cross_track: expected 2 numbers, got 3`` (list
indices count from 0, as in the YAML list).

Defaults (:mod:`scenario.defaults`; Section 3.6 of the paper where it gives a value):

- ``name``: the file stem; ``duration`` 300 s; ``vehicle`` remus100 (Prestero 2001);
  ``control_rate`` 100 Hz, in [10, 1000];
- ``origin`` {lat 63.44, lon 10.40, alt 0.0};
- ``path``: a list of [north, east, down] points (m), or the name of a QGC WPL 110
  waypoint file relative to the scenario file (:func:`load_waypoint_file`);
- ``formation`` {a 1.0, links: the complete graph with gamma_ij = 4 (the paper's)};
- ``controller`` {k_u 10, k_theta 3, k_q 50, k_psi 3.5, k_r 50 (the paper's gains of
  (3.17), (3.19)/(3.22), (3.37)/(3.40)), lookahead Delta 20 m, u_min 0.5, u_max 3.0
  (the speed envelope (U_min, U_max) of (3.49)), guidance ``los`` (the paper's (3.16); ``ilos``:
  integral LOS, laws.ilos) with integral gains sigma_y 0.5, sigma_z 0.5 m/s (ilos only)};
- per vehicle: ``offset`` [0, 0, 0], ``start`` {along 0, cross_track [0, 0], u 0.5};
- ``turn_radius``: radius (m) of the turn arcs at level corners (scenario.turns: a default
  from the vehicle and the formation, or 0, sharp corners);
- ``comms``: see :func:`comms.config.parse_comms`; ``ocean`` {current [0, 0, 0] (constant, NED
  m/s), or ``gauss_markov`` {speed 0.3, speed_sigma 0.05, speed_max 0.4, direction 90,
  direction_sigma 10, vertical 0, vertical_sigma 0, time_constant 300, seed 1}
  (scenario.currents, plant_sim.ocean)};
  ``sensors`` {noise false, seed 1}.

The linkage (Section 3.5, Theorem 3.5) and the speed condition (3.50) are checked here with
the functions the autopilot checks them with (laws.linkage). ``python -m scenario FILE``
prints the resolved scenario or the error (exit 2).
"""

from __future__ import annotations

import dataclasses
import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import yaml

from comms.acoustic.mac import check_tdma
from comms.config import ConfigError, LinkConfig, parse_comms
from geometry.geodesy import Origin
from geometry.path import above_surface, segment_problem
from laws.linkage import validate_gamma, validate_speed
from laws.nominal_model import NominalModel
from scenario import checks as C
from scenario.currents import check_current, parse_ocean
from scenario.defaults import (
    CONTROL_RATE,
    DURATION,
    LINK_WEIGHT,
    MAX_VEHICLES,
    MIN_SEPARATION,
    ORIGIN_ALT,
    ORIGIN_LAT,
    ORIGIN_LON,
    VEHICLE,
    default,
)
from scenario.model import (
    GUIDANCE,
    Controller,
    FormationSpec,
    Link,
    Point,
    Scenario,
    Start,
    VehicleSpec,
)
from scenario.sensors import check_navigation, parse_navigation, parse_seabed, parse_sensors
from scenario.separation import separation_problem
from scenario.turns import default_turn_radius, sharp_corner_note, turn_radius_problem
from scenario.waypoints import WaypointFileError, read_wpl, to_ned

VEHICLE_MODELS = ("remus100",)
# MISSION_ITEM_INT carries local x/y as int32 of metres * 1e4 (MAVLink common.xml).
MAX_HORIZONTAL = (2**31 - 1) / 1e4
NAME_RE = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]*")  # also a directory name and a Zenoh key chunk
DEFAULT_ORIGIN = Origin(ORIGIN_LAT, ORIGIN_LON, ORIGIN_ALT)


TOP_KEYS = (
    "name", "duration", "vehicle", "control_rate", "origin", "path", "speed", "formation",
    "controller", "vehicles", "comms", "ocean", "sensors", "autopilot", "turn_radius", "safety",
    "navigation", "seabed",
)  # fmt: skip
REQUIRED = ("path", "speed", "vehicles")


def _default_name(source: str) -> str:
    stem = Path(source).stem if source and not source.startswith("<") else "scenario"
    name = re.sub(r"[^A-Za-z0-9._-]+", "-", stem).lstrip("-._")
    return name or "scenario"


def _parse_name(value: Any) -> str:
    if not isinstance(value, str) or not NAME_RE.fullmatch(value):
        raise ConfigError(
            "name",
            f"expected letters, digits, '.', '_' or '-' (starting with a letter or digit), "
            f"got {C.describe(value)}",
        )
    return value


def _parse_origin(data: Mapping[str, Any]) -> Origin:
    section = C.section(data, "origin", "origin", ("lat", "lon", "alt"))
    checks: dict[str, C.Check] = {
        "lat": lambda v, k: C.number(v, k, lo=-90.0, hi=90.0),
        "lon": lambda v, k: C.number(v, k, lo=-180.0, hi=180.0),
        "alt": C.number,
    }
    return C.fields(Origin, section, "origin", checks, DEFAULT_ORIGIN)


def load_waypoint_file(name: str, key: str, base_dir: Path, origin: Origin) -> tuple[Point, ...]:
    """``path: FILE``: the waypoints of a QGC WPL 110 file as local NED points.

    ``FILE`` is relative to the scenario file's folder. Every line is a waypoint, item 0
    included (it is not taken as ArduPilot's home position: MAVProxy's ``wp load`` uploads
    it too, so the file means the same mission either way); global items are converted on
    the scenario's ``origin`` as the autopilot converts them. See
    :mod:`scenario.waypoints`. The checks of :func:`_check_path` then apply unchanged.
    """
    file = Path(name) if Path(name).is_absolute() else base_dir / name
    try:
        items = read_wpl(file)
    except OSError as e:
        raise ConfigError(key, f"cannot read waypoint file {str(file)!r}: "
                          f"{e.strerror or e}") from None
    except WaypointFileError as e:
        raise ConfigError(key, f"waypoint file {str(file)!r}: {e}") from None
    except UnicodeDecodeError as e:
        raise ConfigError(key, f"waypoint file {str(file)!r} is not a text (UTF-8) file: byte "
                          f"{e.start} cannot be decoded (a binary file?)") from None
    points = to_ned(items, origin)
    return tuple((float(n), float(e), float(d)) for n, e, d in points)


def _check_path(points: Sequence[Point], key: str) -> None:
    """Every segment must have a path frame (geometry.path.segment_problem: the rule the
    autopilot applies to an uploaded mission), and fit a MISSION_ITEM_INT."""
    if len(points) < 2:
        raise ConfigError(key, f"expected at least 2 waypoints, got {len(points)}")
    for k, p in enumerate(points):
        for c in (0, 1):
            if abs(p[c]) > MAX_HORIZONTAL:
                raise ConfigError(
                    f"{key}[{k}][{c}]",
                    f"{p[c]:g} m is beyond the +-{MAX_HORIZONTAL:.0f} m a MISSION_ITEM_INT carries",
                )
    k = above_surface(points)
    if k is not None:
        raise ConfigError(f"{key}[{k}]", f"down {points[k][2]:g} m < 0 is above the sea surface "
                          "(an AUV path lies at or below it: down >= 0)")
    for k in range(1, len(points)):
        problem = segment_problem(points[k - 1], points[k])
        if problem == "zero-length":
            raise ConfigError(f"{key}[{k}]", f"zero-length segment from {key}[{k - 1}] "
                              "(same point twice)")
        if problem == "vertical":
            raise ConfigError(f"{key}[{k}]", f"vertical segment from {key}[{k - 1}] "
                              "(its path frame is undefined)")


def _parse_path(value: Any, base_dir: Path, origin: Origin) -> tuple[Point, ...]:
    if isinstance(value, str):
        points = load_waypoint_file(value, "path", base_dir, origin)
    else:
        items = C.sequence(value, "path")
        points = tuple(C.point(p, f"path[{k}]") for k, p in enumerate(items))
    _check_path(points, "path")
    return points


MAX_SIGMA = 5.0  # m/s: an integral LOS gain beyond this is a typo (Caharija et al. need sigma < U)


def _guidance(value: Any, key: str) -> str:
    if value not in GUIDANCE:
        raise ConfigError(key, f"expected one of {', '.join(GUIDANCE)}, got {C.describe(value)}")
    return str(value)


def _sigma(value: Any, key: str) -> float:
    return C.number(value, key, lo=0.0, hi=MAX_SIGMA)


def _parse_controller(data: Mapping[str, Any]) -> Controller:
    names = tuple(Controller.__dataclass_fields__)
    section = C.section(data, "controller", "controller", names)
    checks: dict[str, C.Check] = dict.fromkeys(names, C.positive)
    checks.update(guidance=_guidance, sigma_y=_sigma, sigma_z=_sigma)
    ctl = C.fields(Controller, section, "controller", checks)
    if ctl.u_max <= ctl.u_min:
        key = "controller.u_max" if "u_max" in section else "controller.u_min"
        raise ConfigError(key, f"need u_min < u_max, got u_min {ctl.u_min:g}, u_max {ctl.u_max:g}")
    return ctl


def _parse_start(value: Any, key: str) -> Start:
    section = C.mapping(value, key, ("along", "cross_track", "u"))
    checks: dict[str, C.Check] = {
        "along": C.number,
        "cross_track": lambda v, k: C.vector(v, k, 2),
        "u": C.number,
    }
    return C.fields(Start, section, key, checks)


def _parse_vehicles(data: Mapping[str, Any]) -> tuple[VehicleSpec, ...]:
    items = C.sequence(data["vehicles"], "vehicles")
    if not 1 <= len(items) <= MAX_VEHICLES:
        raise ConfigError("vehicles", f"expected 1..{MAX_VEHICLES} vehicles, got {len(items)}")
    vehicles: list[VehicleSpec] = []
    where: dict[int, int] = {}
    for n, item in enumerate(items):
        key = f"vehicles[{n}]"
        section = C.mapping(item, key, ("id", "offset", "start"))
        if "id" not in section:
            raise ConfigError(f"{key}.id", "required")
        sysid = C.integer(section["id"], f"{key}.id", 1, MAX_VEHICLES)
        if sysid in where:
            raise ConfigError(f"{key}.id", f"duplicate id {sysid} (also vehicles[{where[sysid]}])")
        where[sysid] = n
        offset = (0.0, 0.0, 0.0)
        if "offset" in section:
            offset = C.point(section["offset"], f"{key}.offset")
        start = _parse_start(section.get("start", {}), f"{key}.start")
        vehicles.append(VehicleSpec(sysid, offset, start))
    return tuple(vehicles)


def _parse_links(value: Any, ids: Sequence[int]) -> tuple[Link, ...]:
    items = C.sequence(value, "formation.links")
    links: list[Link] = []
    seen: dict[frozenset[int], tuple[int, float]] = {}
    for n, item in enumerate(items):
        key = f"formation.links[{n}]"
        triple = C.sequence(item, key)
        if len(triple) != 3:
            raise ConfigError(key, f"expected [i, j, weight], got {len(triple)} values")
        i = C.integer(triple[0], f"{key}[0]", 1, MAX_VEHICLES)
        j = C.integer(triple[1], f"{key}[1]", 1, MAX_VEHICLES)
        w = C.number(triple[2], f"{key}[2]", lo=0.0)
        for c, v in ((0, i), (1, j)):
            if v not in ids:
                raise ConfigError(f"{key}[{c}]", f"no vehicle with id {v} (ids: {list(ids)})")
        if i == j:
            raise ConfigError(key, f"a vehicle cannot link to itself (gamma_ii = 0), got {i}")
        pair = frozenset((i, j))
        if pair in seen:
            first, w0 = seen[pair]
            if w == w0:
                problem = f"duplicate pair {i}-{j} (first in formation.links[{first}])"
            else:
                problem = (
                    f"asymmetric weights for pair {i}-{j}: {w:g} here, {w0:g} in "
                    f"formation.links[{first}] (gamma_ij = gamma_ji)"
                )
            raise ConfigError(key, f"{problem}; give each pair once")
        seen[pair] = (n, w)
        links.append((i, j, w))
    return tuple(links)


def _parse_formation(data: Mapping[str, Any], ids: Sequence[int]) -> FormationSpec:
    section = C.section(data, "formation", "formation", ("a", "links"))
    a = C.positive(section["a"], "formation.a") if "a" in section else default("formation.a")
    if "links" in section:
        links = _parse_links(section["links"], ids)
    else:
        ordered = sorted(ids)
        links = tuple(
            (i, j, LINK_WEIGHT) for n, i in enumerate(ordered) for j in ordered[n + 1 :]
        )
    formation = FormationSpec(a, links)
    if len(ids) > 1:
        try:
            validate_gamma(formation.gamma(ids), list(ids))
        except ValueError as e:
            raise ConfigError("formation.links", str(e)) from None
    return formation


def _parse_autopilot(data: Mapping[str, Any]) -> tuple[tuple[str, float], ...]:
    """``autopilot: {nominal: {FIELD: value}}``: the autopilots' nominal-model overrides."""
    section = C.section(data, "autopilot", "autopilot", ("nominal",))
    nominal = section.get("nominal", {})
    fields = sorted(f.name for f in dataclasses.fields(NominalModel) if f.init)
    nominal = C.mapping(nominal, "autopilot.nominal", fields)
    out = tuple((k, C.number(v, f"autopilot.nominal.{k}")) for k, v in sorted(nominal.items()))
    try:
        dataclasses.replace(NominalModel(), **dict(out))
    except ValueError as e:
        raise ConfigError("autopilot.nominal", str(e)) from None
    return out


def parse_scenario(data: Any, source: str = "<scenario>") -> Scenario:
    """Validate a scenario mapping (as loaded from YAML) and fill in every default.

    ``source`` is the file it came from: its stem is the default name and its folder the
    base of relative file names.
    """
    top = C.mapping(data, "scenario", TOP_KEYS, prefix="")
    for name in REQUIRED:
        if name not in top:
            raise ConfigError(name, "required")
    name = _parse_name(top["name"]) if "name" in top else _default_name(source)
    duration = C.positive(top["duration"], "duration") if "duration" in top else DURATION
    vehicle = top.get("vehicle", VEHICLE)
    if vehicle not in VEHICLE_MODELS:
        models = ", ".join(VEHICLE_MODELS)
        raise ConfigError("vehicle", f"expected one of {models}, got {C.describe(vehicle)}")
    control_rate = (
        C.number(top["control_rate"], "control_rate", lo=10.0, hi=1000.0)
        if "control_rate" in top
        else CONTROL_RATE
    )
    origin = _parse_origin(top)
    path = _parse_path(top["path"], Path(source).parent, origin)
    speed = C.positive(top["speed"], "speed")
    controller = _parse_controller(top)
    nominal = _parse_autopilot(top)
    los = dataclasses.replace(NominalModel(), **dict(nominal)).los_condition_problem(
        controller.lookahead)
    if los is not None:  # the autopilot would refuse to arm: say it before anything starts
        raise ConfigError("controller.lookahead", f"lookahead {los}")
    vehicles = _parse_vehicles(top)
    ids = [v.id for v in vehicles]
    formation = _parse_formation(top, ids)
    try:
        # A lone vehicle (no links) commands u_d itself: the band of (3.50) is the formation's.
        validate_speed(speed, formation.a, controller.u_min, controller.u_max,
                       linked=bool(formation.links))
    except ValueError as e:
        raise ConfigError("speed", str(e)) from None
    comms = parse_comms(top.get("comms"), "comms")
    check_tdma(comms, len(ids))  # acoustic TDMA slots must hold a frame + its delay
    current, gauss_markov = parse_ocean(top)
    sc = Scenario(
        name=name,
        duration=duration,
        vehicle=vehicle,
        control_rate=control_rate,
        origin=origin,
        path=path,
        speed=speed,
        formation=formation,
        controller=controller,
        vehicles=vehicles,
        comms=comms,
        ocean_current=current,
        sensors=parse_sensors(top),
        nominal=nominal,
        ocean_gauss_markov=gauss_markov,
        navigation=parse_navigation(top),
        seabed_depth=parse_seabed(top),
    )
    check_navigation(sc.navigation, sc.sensors, sc.seabed_depth, max(p[2] for p in path))
    check_current(sc)
    sc = dataclasses.replace(sc, turn_radius=_turn_radius(top, sc),
                             min_separation=_parse_safety(top))
    return _check_separation(sc, fallback="turn_radius" not in top)


def _turn_radius(top: Mapping[str, Any], sc: Scenario) -> float:
    if "turn_radius" not in top:
        return default_turn_radius(sc)
    radius = C.number(top["turn_radius"], "turn_radius", lo=0.0)
    problem = turn_radius_problem(sc, radius)
    if problem is not None:
        raise ConfigError("turn_radius", problem)
    return radius


def _parse_safety(top: Mapping[str, Any]) -> float:
    """``safety: {min_separation: M}`` (m, >= 0; 0: no planned check, collisions still
    reported); default MIN_SEPARATION."""
    section = C.section(top, "safety", "safety", ("min_separation",))
    if "min_separation" not in section:
        return MIN_SEPARATION
    return C.number(section["min_separation"], "safety.min_separation", lo=0.0)


def _check_separation(sc: Scenario, fallback: bool) -> Scenario:
    """Refuse planned paths closer than safety.min_separation (scenario.separation); note a
    default turn radius that fell back to sharp corners (scenario.turns.sharp_corner_note)."""
    note = sharp_corner_note(sc) if fallback else None
    problem = separation_problem(sc)
    if problem is not None:
        key, text = problem
        raise ConfigError(key, text + (f" ({note})" if note else ""))
    return dataclasses.replace(sc, notes=(note,)) if note else sc


class _StrictLoader(yaml.SafeLoader):
    """SafeLoader that refuses a key given twice (PyYAML silently keeps the last)."""


class _FastStrictLoader(getattr(yaml, "CSafeLoader", yaml.SafeLoader)):  # type: ignore[misc]
    """:class:`_StrictLoader` on libyaml's parser (when PyYAML has it): a scenario in a tenth
    of the CPU (every process of a run reads it; the autopilot its fleet files too). A file it
    refuses is parsed again by :class:`_StrictLoader`, whose messages the errors quote."""


def _construct_mapping(loader: _StrictLoader, node: yaml.MappingNode) -> dict[Any, Any]:
    loader.flatten_mapping(node)
    result: dict[Any, Any] = {}
    for key_node, value_node in node.value:
        key = loader.construct_object(key_node, deep=True)
        if key in result:
            raise ConfigError(str(key), f"given twice (line {key_node.start_mark.line + 1})")
        result[key] = loader.construct_object(value_node, deep=True)
    return result


for _loader in (_StrictLoader, _FastStrictLoader):
    _loader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _construct_mapping)


def _read(path: Path) -> Any:
    """The YAML data of a scenario file (ConfigError naming the file on any problem)."""
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as e:
        raise ConfigError(str(path), f"cannot read: {e.strerror or e}") from None
    except UnicodeDecodeError as e:
        raise ConfigError(str(path), f"not a text (UTF-8) file: byte {e.start} cannot be "
                          "decoded (a binary file?)") from None
    try:
        data = _load_strict(text)
    except yaml.YAMLError as e:
        raise ConfigError(str(path), f"not valid YAML: {e}") from None
    if data is None:
        raise ConfigError(str(path), "empty file (expected a mapping with path, speed, vehicles)")
    return data


def _load_strict(text: str) -> Any:
    """The YAML data of ``text`` (safe: no arbitrary objects; a key given twice is a
    ConfigError); yaml.YAMLError with the pure-Python parser's message if it is not YAML."""
    try:
        return yaml.load(text, Loader=_FastStrictLoader)
    except yaml.YAMLError:
        return yaml.load(text, Loader=_StrictLoader)  # raises again, in the familiar words


def read_data(path: str | Path) -> Any:
    """The YAML data of a scenario file, not checked yet (ConfigError naming the file if it
    cannot be read or parsed): for a tool that edits a scenario before checking it."""
    return _read(Path(path))


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario YAML file (ConfigError on any problem, also I/O)."""
    path = Path(path)
    return parse_scenario(_read(path), str(path))


def navigation_of(path: str | Path) -> tuple[str, dict[str, Any]]:
    """(``navigation``, the file's data) of a scenario file: "ideal" (also for a file that is
    not a mapping: its loader says why) or "ins" (ConfigError if the key is bad)."""
    top = _read(Path(path))
    if not isinstance(top, dict):
        return "ideal", {}
    return parse_navigation(top), top


def load_fleet(path: str | Path) -> tuple[LinkConfig, tuple[int, ...]]:
    """The ``comms`` section and the vehicle ids of a scenario file, checked as
    :func:`parse_scenario` checks them; the other sections are not required (a file with
    only ``vehicles`` and ``comms`` describes a fleet's links). What an autopilot reads."""
    top = C.mapping(_read(Path(path)), "scenario", TOP_KEYS, prefix="")
    vehicles = _parse_vehicles(top) if "vehicles" in top else ()
    comms = parse_comms(top.get("comms"), "comms")
    check_tdma(comms, len(vehicles))
    return comms, tuple(v.id for v in vehicles)

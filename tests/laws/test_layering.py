"""The package diagram, checked: who may import whom (transitively), and no import cycles.

The rules (docs/architecture.md has the diagram and the reasons):

    geometry                      (ground floor: imports nothing of the project)
    laws       -> geometry        (ground floor: the paper's mathematics)
    comms      -> geometry        (transport; nothing above it)
    scenario   -> geometry, laws, comms
    plant_sim  -> geometry, laws, comms, scenario      (never the autopilot or the tools)
    autopilot  -> geometry, laws, comms, scenario      (never the plant or the tools)
    gcs_tools  -> geometry, laws, comms, scenario      (never the plant's or autopilot's code)
    bench      -> everything (the harnesses that wire both sides together)

"Imports" counts every import statement of a module (also inside functions and under
TYPE_CHECKING) and is transitive: a plant module that imports a scenario module that imports
the autopilot breaks the rule too. Found by reading the source (ast), not by importing it.
"""

from __future__ import annotations

import ast
import textwrap
from collections.abc import Iterable, Mapping
from pathlib import Path

import pytest

from tests.helpers import ROOT

GROUND = {"geometry"}
ALLOWED: dict[str, set[str]] = {
    "geometry": set(),
    "laws": {"geometry"},
    "comms": {"geometry"},
    "scenario": {"geometry", "laws", "comms"},
    "plant_sim": {"geometry", "laws", "comms", "scenario"},
    "autopilot": {"geometry", "laws", "comms", "scenario"},
    "gcs_tools": {"geometry", "laws", "comms", "scenario"},
    "bench": {"geometry", "laws", "comms", "scenario", "plant_sim", "autopilot", "gcs_tools"},
}
PACKAGES = tuple(ALLOWED)

Graph = dict[str, set[str]]


def module_files(root: Path, packages: Iterable[str]) -> dict[str, Path]:
    """Dotted module name -> file, for every .py file of the packages under ``root``."""
    out = {}
    for pkg in packages:
        for f in sorted((root / pkg).rglob("*.py")):
            parts = list(f.relative_to(root).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts.pop()
            out[".".join(parts)] = f
    return out


def _imported_names(tree: ast.AST, module: str, is_package: bool) -> Iterable[str]:
    """Every dotted name an import statement in ``tree`` names: ``import a.b`` gives a.b,
    ``from a import b`` gives a and a.b (b may be a module or a name), relative ones resolved."""
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield alias.name
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = module.split(".") if is_package else module.split(".")[:-1]
                base = base[: len(base) - (node.level - 1)]
                prefix = ".".join(base + ([node.module] if node.module else []))
            else:
                prefix = node.module or ""
            yield prefix
            for alias in node.names:
                yield f"{prefix}.{alias.name}"


def import_graph(root: Path, packages: Iterable[str] = PACKAGES) -> Graph:
    """module -> the project modules it imports directly (a name that is not a module of
    the project, e.g. a function, counts as its module)."""
    files = module_files(root, packages)
    graph: Graph = {}
    for module, path in files.items():
        tree = ast.parse(path.read_text(encoding="utf-8"), str(path))
        targets = set()
        for name in _imported_names(tree, module, path.name == "__init__.py"):
            while name and name not in files:
                name = name.rpartition(".")[0]
            if name and name != module:
                targets.add(name)
        graph[module] = targets
    return graph


def _package(module: str) -> str:
    return module.split(".")[0]


def layering_violations(graph: Mapping[str, set[str]],
                        allowed: Mapping[str, set[str]] = ALLOWED) -> list[str]:
    """Each module that reaches (transitively) a module of a package its own may not import,
    with the chain that gets there."""
    problems = []
    for start in sorted(graph):
        own = _package(start)
        ok = allowed.get(own, set()) | {own}
        parent: dict[str, str] = {start: ""}
        stack = [start]
        while stack:
            m = stack.pop()
            for t in sorted(graph.get(m, ())):
                if t in parent:
                    continue
                parent[t] = m
                if _package(t) not in ok:
                    chain = [t]
                    while parent[chain[-1]]:
                        chain.append(parent[chain[-1]])
                    problems.append(f"{start} reaches {t}: {' -> '.join(reversed(chain))}")
                    continue
                stack.append(t)
    return problems


def import_cycles(graph: Mapping[str, set[str]]) -> list[list[str]]:
    """The strongly connected components with more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    on_stack: set[str] = set()
    stack: list[str] = []
    cycles: list[list[str]] = []
    counter = 0

    def visit(v: str) -> None:
        nonlocal counter
        index[v] = low[v] = counter
        counter += 1
        stack.append(v)
        on_stack.add(v)
        for w in graph.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                cycles.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return cycles


# -- the repository -------------------------------------------------------------------------


@pytest.fixture(scope="module")
def graph() -> Graph:
    return import_graph(ROOT)


def test_every_package_is_checked(graph: Graph) -> None:
    found = {p.parent.name for p in ROOT.glob("*/__init__.py")} - {"tests"}
    assert found <= set(PACKAGES), f"packages without a layering rule: {found - set(PACKAGES)}"
    assert {_package(m) for m in graph} == set(PACKAGES)
    # The graph sees real edges (a check that finds no imports would pass anything).
    assert "scenario.loader" in graph["autopilot.formation"]
    assert "geometry.path" in graph["plant_sim.world"]


def test_packages_import_only_what_their_layer_allows(graph: Graph) -> None:
    assert layering_violations(graph) == []


def test_no_two_modules_import_each_other(graph: Graph) -> None:
    assert import_cycles(graph) == []


# -- the vehicle keeps a modem, the simulated world the medium (issue 23) ---------------------
SIMULATOR_ONLY = ("comms.link_model", "comms.acoustic", "comms.medium", "plant_sim")
"""What decides a packet's fate (the link models, the acoustic physics, the medium): the
simulated world's, never the vehicle's."""
VEHICLE_SIDE = ("autopilot", "comms.modem", "comms.schedule", "comms.bus", "comms.payload")


def simulator_imports(graph: Mapping[str, set[str]]) -> list[str]:
    """Each vehicle-side module (an autopilot module, the modem, its MAC, its bus, the packet
    format) that imports a link model, acoustic physics or the medium directly."""
    return sorted(f"{m} imports {t}" for m, targets in graph.items()
                  if m.startswith(VEHICLE_SIDE) for t in targets
                  if t.startswith(SIMULATOR_ONLY))


def test_the_vehicle_imports_no_link_model_nor_acoustic_physics(graph: Graph) -> None:
    assert simulator_imports(graph) == []
    # the fates are decided where the true positions are: the medium uses the link models
    assert {"comms.link_model", "comms.acoustic.link"} <= graph["comms.medium"]
    assert "comms.medium" in graph["plant_sim.medium_link"]


def test_the_vehicle_import_check_can_fail(tmp_path) -> None:
    root = _tree(tmp_path, {
        "autopilot/formation.py": "from comms.acoustic.physics import LinkBudget\n",
        "comms/acoustic/physics.py": "LinkBudget = None\n",
        "comms/modem.py": "import comms.link_model\n",
        "comms/link_model.py": "",
    })
    assert simulator_imports(import_graph(root, ("autopilot", "comms"))) == [
        "autopilot.formation imports comms.acoustic.physics",
        "comms.modem imports comms.link_model"]


# -- the vehicle and its parts ---------------------------------------------------------------
VEHICLE_PARTS = ("autopilot.arming", "autopilot.mission", "autopilot.control_step",
                 "autopilot.link_supervision", "autopilot.client_requests",
                 "autopilot.telemetry_sender")
"""The parts autopilot.vehicle is composed of, each with one job: below the vehicle, and no
part reaches into another's job through the vehicle's module."""


def part_violations(graph: Mapping[str, set[str]]) -> list[str]:
    """Each vehicle part that imports autopilot.vehicle (the whole wires its parts, not the
    other way round), and each part the vehicle does not import."""
    up = [f"{m} imports autopilot.vehicle" for m in VEHICLE_PARTS
          if "autopilot.vehicle" in graph.get(m, set())]
    unused = [f"autopilot.vehicle does not use {m}" for m in VEHICLE_PARTS
              if m not in graph.get("autopilot.vehicle", set())]
    return up + unused


def test_the_vehicle_is_composed_of_its_parts(graph: Graph) -> None:
    assert part_violations(graph) == []
    # the control step is the laws' caller; the vehicle calls no law itself
    assert "laws.cross_track" in graph["autopilot.control_step"]
    assert not {t for t in graph["autopilot.vehicle"] if t.startswith("laws.")} - {
        "laws.linkage", "laws.nominal_model"}  # types only: Problem, NominalModel


def test_the_part_check_can_fail(tmp_path) -> None:
    root = _tree(tmp_path, {
        "autopilot/vehicle.py": "import autopilot.arming\n",
        "autopilot/arming.py": "from autopilot.vehicle import Vehicle\n",
    })
    got = part_violations(import_graph(root, ("autopilot",)))
    assert "autopilot.arming imports autopilot.vehicle" in got
    assert "autopilot.vehicle does not use autopilot.mission" in got


# -- the checker itself, on made-up trees ---------------------------------------------------


def _tree(root: Path, files: Mapping[str, str]) -> Path:
    for name, text in files.items():
        path = root / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(textwrap.dedent(text))
    for pkg in {Path(n).parts[0] for n in files}:
        (root / pkg / "__init__.py").touch()
    return root


def test_checker_finds_the_plant_reaching_the_autopilot_through_a_shared_package(tmp_path):
    root = _tree(tmp_path, {
        "plant_sim/world.py": "from scenario.loader import load\n",
        "scenario/loader.py": "def load():\n    from autopilot.path import X\n",
        "autopilot/path.py": "X = 1\n",
        "comms/bus.py": "from . import payload\nfrom gcs_tools import client\n",
        "comms/payload.py": "",
        "gcs_tools/client.py": "",
    })
    problems = layering_violations(import_graph(root, ("plant_sim", "scenario", "autopilot",
                                                       "comms", "gcs_tools")))
    assert any(p.startswith("plant_sim.world reaches autopilot.path: plant_sim.world -> "
                            "scenario.loader -> autopilot.path") for p in problems), problems
    assert any(p.startswith("scenario.loader reaches autopilot.path") for p in problems)
    assert any(p.startswith("comms.bus reaches gcs_tools.client") for p in problems)
    assert not any(p.startswith("comms.bus reaches comms.payload") for p in problems)


def test_checker_finds_cycles_of_any_length(tmp_path):
    root = _tree(tmp_path, {
        "gcs_tools/plots.py": "from gcs_tools.report import r\n",
        "gcs_tools/report.py": "from gcs_tools import analysis\n",
        "gcs_tools/analysis.py": "import gcs_tools.plots\n",
        "gcs_tools/ok.py": "from gcs_tools.analysis import a\n",
    })
    cycles = import_cycles(import_graph(root, ("gcs_tools",)))
    assert cycles == [["gcs_tools.analysis", "gcs_tools.plots", "gcs_tools.report"]]


def _unlisted(package_dir: Path, dotted: str) -> list[str]:
    """The modules of a package that its ``__init__`` docstring does not name (as
    ``pkg.module``, ``.module`` or ``module.py``)."""
    doc = ast.get_docstring(ast.parse((package_dir / "__init__.py").read_text())) or ""
    return [f.stem for f in sorted(package_dir.glob("*.py"))
            if f.stem not in ("__init__", "__main__")
            and not any(form in doc for form in (f"{dotted}.{f.stem}", f".{f.stem}`",
                                                  f"{f.stem}.py"))]


def test_every_package_lists_its_modules() -> None:
    """docs/architecture.md: each package's __init__ docstring lists its modules, so a reader
    finds their room from the package's first page."""
    missing = {}
    for init in sorted(ROOT.glob("*/**/__init__.py")):
        folder = init.parent
        rel = folder.relative_to(ROOT)
        if rel.parts[0] not in PACKAGES or rel.parts[0] == "tests":
            continue
        unlisted = _unlisted(folder, ".".join(rel.parts))
        if unlisted:
            missing[".".join(rel.parts)] = unlisted
    assert not missing, f"modules missing from their package's __init__ docstring: {missing}"


def test_module_listing_check_finds_an_unlisted_module(tmp_path: Path) -> None:
    pkg = tmp_path / "pkg"
    pkg.mkdir()
    (pkg / "__init__.py").write_text('"""- :mod:`pkg.a`: one; :mod:`.b`: two; ``c.py``."""\n')
    for name in ("a", "b", "c", "d", "__main__"):
        (pkg / f"{name}.py").write_text("")
    assert _unlisted(pkg, "pkg") == ["d"]

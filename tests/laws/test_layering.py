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

Inside gcs_tools, floors again (GCS_ALLOWED): link (the MAVLink client) <- results (what a run
shows) <- run (launching a mission) <- sweeps (many runs); mavproxy (the MAVProxy module)
stands alone. The modules directly in gcs_tools are the documented commands: they only call a
sub-package's main, and nothing imports them.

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


# -- the ground station's floors ------------------------------------------------------------
GCS_ALLOWED: dict[str, set[str]] = {
    "link": set(),
    "results": {"link"},
    "run": {"link", "results"},
    "sweeps": {"link", "results", "run"},
    "mavproxy": set(),
}
"""gcs_tools' sub-packages and the others each may import (a lower floor never imports a higher
one: docs/architecture.md, gcs_tools/__init__.py)."""
COMMANDS = "commands"  # the modules directly in gcs_tools: python -m gcs_tools.NAME and the like


def _gcs_room(module: str) -> str | None:
    """The gcs_tools sub-package of a module, COMMANDS for a module directly in gcs_tools, ""
    for the package itself, None outside gcs_tools."""
    parts = module.split(".")
    if parts[0] != "gcs_tools":
        return None
    if len(parts) == 1:
        return ""
    return parts[1] if parts[1] in GCS_ALLOWED else COMMANDS


def gcs_floor_violations(graph: Mapping[str, set[str]]) -> list[str]:
    """Each import inside gcs_tools that goes up a floor (or sideways to a room it may not
    import), and each import of a command module. Direct imports suffice: if no edge goes up,
    no chain does."""
    problems = []
    for module in sorted(graph):
        room = _gcs_room(module)
        if room is None:
            continue
        targets = graph[module]
        for target in sorted(targets):
            to = _gcs_room(target)
            if to in (None, "") or to == room and room != COMMANDS:
                continue
            if any(t.startswith(target + ".") for t in targets):
                continue  # from gcs_tools.run import ports: said once, as gcs_tools.run.ports
            if to == COMMANDS:
                problems.append(f"{module} imports the command {target}")
            elif room in GCS_ALLOWED and to not in GCS_ALLOWED[room]:
                problems.append(f"{module} ({room}) imports {target} ({to})")
    return problems


def bulky_commands(root: Path) -> list[str]:
    """The command modules directly in gcs_tools that hold more than a docstring, imports,
    ``__all__`` and an ``if __name__ == "__main__":`` block calling a sub-package's main."""
    bulky = []
    for f in sorted((root / "gcs_tools").glob("*.py")):
        if f.name == "__init__.py":
            continue
        for node in ast.parse(f.read_text(encoding="utf-8")).body:
            if isinstance(node, (ast.Import, ast.ImportFrom)):
                continue
            if isinstance(node, ast.Expr) and isinstance(node.value, ast.Constant):
                continue  # the docstring
            if (isinstance(node, ast.Assign) and len(node.targets) == 1
                    and isinstance(node.targets[0], ast.Name) and node.targets[0].id == "__all__"):
                continue
            if isinstance(node, ast.If) and ast.unparse(node.test) == "__name__ == '__main__'" \
                    and len(node.body) == 2 and isinstance(node.body[0], ast.ImportFrom) \
                    and ast.unparse(node.body[1]) == "sys.exit(main())":
                continue
            bulky.append(f"{f.name}:{node.lineno}")
    return bulky


def test_the_ground_station_floors_only_import_down(graph: Graph) -> None:
    assert gcs_floor_violations(graph) == []
    # the graph sees the floors' real edges
    assert "gcs_tools.link.tlog" in graph["gcs_tools.results.analysis"]
    assert "gcs_tools.results.report" in graph["gcs_tools.run.runner"]
    assert "gcs_tools.run.launch" in graph["gcs_tools.sweeps.task"]
    assert graph["gcs_tools.mavproxy.auv"] == {"comms.flight_modes"}
    # every module of gcs_tools is in a floor or is a command
    assert {_gcs_room(m) for m in graph if m.startswith("gcs_tools")} == {
        "", COMMANDS, *GCS_ALLOWED}


def test_the_ground_station_commands_only_call_a_main() -> None:
    assert bulky_commands(ROOT) == []
    assert (ROOT / "gcs_tools" / "mission.py").is_file()  # the docs' python gcs_tools/mission.py


def test_the_floor_check_can_fail(tmp_path: Path) -> None:
    root = _tree(tmp_path, {
        "gcs_tools/link/tlog.py": "def f():\n    from gcs_tools.run import ports\n",
        "gcs_tools/run/ports.py": "from gcs_tools.link.tlog import f\n",
        "gcs_tools/results/report.py": "from gcs_tools.mission import main\n",
        "gcs_tools/mission.py": "from gcs_tools.run import ports\n",
        "gcs_tools/mavproxy/auv.py": "import gcs_tools.link.tlog\n",
        "gcs_tools/sweeps/task.py": "from gcs_tools.results.report import r\n",
    })
    for pkg in ("link", "run", "results", "mavproxy", "sweeps"):
        (root / "gcs_tools" / pkg / "__init__.py").touch()
    assert gcs_floor_violations(import_graph(root, ("gcs_tools",))) == [
        "gcs_tools.link.tlog (link) imports gcs_tools.run.ports (run)",
        "gcs_tools.mavproxy.auv (mavproxy) imports gcs_tools.link.tlog (link)",
        "gcs_tools.results.report imports the command gcs_tools.mission"]
    (root / "gcs_tools" / "mission.py").write_text(
        '"""doc"""\nimport sys\n\ndef main():\n    pass\n')
    (root / "gcs_tools" / "fleet.py").write_text(
        '"""doc"""\nimport sys\n\nif __name__ == "__main__":\n'
        '    from gcs_tools.run.fleet import main\n\n    sys.exit(main())\n')
    assert bulky_commands(root) == ["mission.py:4"]


# -- the vehicle keeps a modem, the simulated world the medium ---------------------------------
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
        "comms/bus.py": "from . import payload\nfrom gcs_tools.link import client\n",
        "comms/payload.py": "",
        "gcs_tools/link/client.py": "",
    })
    problems = layering_violations(import_graph(root, ("plant_sim", "scenario", "autopilot",
                                                       "comms", "gcs_tools")))
    assert any(p.startswith("plant_sim.world reaches autopilot.path: plant_sim.world -> "
                            "scenario.loader -> autopilot.path") for p in problems), problems
    assert any(p.startswith("scenario.loader reaches autopilot.path") for p in problems)
    assert any(p.startswith("comms.bus reaches gcs_tools.link.client") for p in problems)
    assert not any(p.startswith("comms.bus reaches comms.payload") for p in problems)


def test_checker_finds_cycles_of_any_length(tmp_path):
    root = _tree(tmp_path, {
        "gcs_tools/results/plots.py": "from gcs_tools.results.report import r\n",
        "gcs_tools/results/report.py": "from gcs_tools.results import analysis\n",
        "gcs_tools/results/analysis.py": "import gcs_tools.results.plots\n",
        "gcs_tools/results/ok.py": "from gcs_tools.results.analysis import a\n",
    })
    cycles = import_cycles(import_graph(root, ("gcs_tools",)))
    assert cycles == [["gcs_tools.results.analysis", "gcs_tools.results.plots",
                       "gcs_tools.results.report"]]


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

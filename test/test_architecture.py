"""The layering of docs/architecture.md, checked on the source (no imports run).

* no ``walker_sim`` module imports ``walker_dp_controller`` (dependencies point down);
* no import cycles between the package modules (module-level or inside functions);
* the pure core (models, simulator, registry, DP, problems) never imports rclpy;
* one ``walker_dp`` parser, one scalar RK4 and one crossing search in the 1 ms simulator;
* every walker name the tools accept comes from the registry;
* every test module that starts ROS processes runs them one test at a time under xdist.
"""
from __future__ import annotations

import ast
from pathlib import Path

import pytest

from walker_sim import walkers

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("walker_sim", "walker_dp_controller")


def _modules() -> dict:
    out = {}
    for pkg in PACKAGES:
        for p in sorted((ROOT / pkg).rglob("*.py")):
            parts = p.relative_to(ROOT).with_suffix("").parts
            name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
            out[name] = p
    return out


MODULES = _modules()


def _imports(name: str, path: Path) -> set:
    """Every package module that ``name`` imports, anywhere in its source."""
    is_pkg = path.name == "__init__.py"
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = name.split(".") if is_pkg else name.split(".")[:-1]
                base = base[:len(base) - (node.level - 1)]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module
            targets = [mod] + [f"{mod}.{a.name}" for a in node.names]
        else:
            continue
        found.update(t for t in targets if t in MODULES)
    return found - {name}


GRAPH = {name: _imports(name, path) for name, path in MODULES.items()}


def test_the_module_list_is_the_package():
    assert "walker_sim.simulator" in MODULES and "walker_dp_controller.cli" in MODULES
    assert len(MODULES) > 40


def test_walker_sim_never_imports_the_controller_package():
    upward = sorted((m, d) for m, ds in GRAPH.items() if m.startswith("walker_sim")
                    for d in ds if d.startswith("walker_dp_controller"))
    assert upward == []
    for name, path in MODULES.items():
        if name.startswith("walker_sim"):
            assert "import_module(\"walker_dp" not in path.read_text(), name


def test_no_import_cycles():
    # a package importing its own submodules (re-exports) is not a dependency cycle
    edges = {m: {d for d in ds if not d.startswith(m + ".")} for m, ds in GRAPH.items()}
    index, low, stack, on, cycles = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in edges[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                cycles.append(sorted(comp))

    for v in edges:
        if v not in index:
            visit(v)
    assert cycles == []


PURE = ("walker_sim.models", "walker_sim.simulator", "walker_sim.perturbations", "walker_sim.walkers",
        "walker_sim.sim_schedule", "walker_sim.standing_table", "walker_dp_controller.dp",
        "walker_dp_controller.problems", "walker_dp_controller.design", "walker_dp_controller.policy",
        "walker_dp_controller.modes", "walker_dp_controller.closed_loop")


@pytest.mark.parametrize("prefix", PURE)
def test_the_pure_core_never_imports_rclpy(prefix):
    mods = [n for n in MODULES if n == prefix or n.startswith(prefix + ".")]
    assert mods, prefix
    for name in mods:
        tree = ast.parse(MODULES[name].read_text())
        roots = {a.name.split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
        roots |= {n.module.split(".")[0] for n in ast.walk(tree)
                  if isinstance(n, ast.ImportFrom) and n.module and not n.level}
        assert not roots & {"rclpy", "rosgraph_msgs", "sensor_msgs", "geometry_msgs"}, name


def _defs(name: str) -> list:
    """(module, function) of every function definition named ``name`` in the packages."""
    return sorted((m, n.name) for m, p in MODULES.items() for n in ast.walk(ast.parse(p.read_text()))
                  if isinstance(n, ast.FunctionDef) and n.name == name)


def test_one_walker_dp_parser():
    parsers = [m for m, p in MODULES.items() if "ArgumentParser(prog=\"walker_dp\"" in p.read_text()]
    assert parsers == ["walker_dp_controller.cli"]
    for gone in ("torso_cli", "roll_cli"):
        assert f"walker_dp_controller.{gone}" not in MODULES


def test_one_scalar_integrator_and_crossing_search_for_every_simulator():
    assert _defs("rk4") == [("walker_sim.simulator", "rk4")]
    assert _defs("crossing") == [("walker_sim.simulator", "crossing")]
    for gone in ("torso_simulator", "roll_simulator"):
        assert f"walker_sim.{gone}" not in MODULES


def test_every_registered_walker_has_its_model_and_problem_modules():
    for w in walkers.WALKERS.values():
        assert w.model in MODULES and w.problem in MODULES, w.name
        assert w.body in walkers.bodies()
    assert walkers.names() == ("planar", "torso", "torso-vertical", "roll", "leg_mass")


def _top_level_names(path) -> set:
    names = set()
    for node in ast.parse(path.read_text()).body:
        if isinstance(node, (ast.FunctionDef, ast.ClassDef, ast.AsyncFunctionDef)):
            names.add(node.name)
        elif isinstance(node, (ast.Assign, ast.AnnAssign)):
            targets = node.targets if isinstance(node, ast.Assign) else [node.target]
            for t in targets:
                names.update(n.id for n in ast.walk(t) if isinstance(n, ast.Name))
        elif isinstance(node, (ast.Import, ast.ImportFrom)):
            names.update((a.asname or a.name).split(".")[0] for a in node.names)
    return names


@pytest.mark.parametrize("folder", ["benchmarks", "test"])
def test_benchmarks_and_tests_import_only_what_exists(folder):
    """Every ``from walker_* import name`` (also inside functions) names a module or a top-level name."""
    missing = []
    for path in sorted((ROOT / folder).glob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            if not (isinstance(node, ast.ImportFrom) and node.module and not node.level
                    and node.module.split(".")[0] in PACKAGES):
                continue
            if node.module not in MODULES:
                missing.append(f"{path.name}: {node.module}")
                continue
            names = _top_level_names(MODULES[node.module])
            missing += [f"{path.name}: {node.module}.{a.name}" for a in node.names
                        if a.name != "*" and a.name not in names and f"{node.module}.{a.name}" not in MODULES]
    assert missing == []


# what a test module calls to start ROS processes (test/ros_procs.py, test/test_ros_nodes.py)
_STARTS_PROCESSES = ("sim_proc", "controller_proc", "Proc", "exe")


def test_every_test_module_that_starts_ros_processes_is_in_the_one_at_a_time_group():
    """``TEST_WORKERS=2 make test`` runs two xdist workers; ROS tests must not overlap (fixed domains, CPU-timed probes)."""
    missing = []
    for path in sorted((ROOT / "test").glob("test_*.py")):
        tree = ast.parse(path.read_text())
        calls = {n.func.id for n in ast.walk(tree) if isinstance(n, ast.Call) and isinstance(n.func, ast.Name)}
        if not calls & set(_STARTS_PROCESSES):
            continue
        marks = [ast.unparse(m) for n in tree.body if isinstance(n, ast.Assign)
                 and any(getattr(t, "id", "") == "pytestmark" for t in n.targets)
                 for m in (n.value.elts if isinstance(n.value, (ast.List, ast.Tuple)) else [n.value])]
        marked = "pytest.mark.xdist_group('ros')" in marks
        if not marked:
            missing.append(path.name)
    assert not missing, f"add pytestmark = pytest.mark.xdist_group(\"ros\") to {missing}"

"""The layers of the package: every import goes down (or sideways within a layer), none
closes a cycle, no private name crosses a module, and ``import torquemin`` stays light.

The layer order lives here and only here (README, "Architecture", says the same in
words). Imports inside functions count as much as those at module level.
"""

from __future__ import annotations

import ast
import json
import subprocess
import sys
from pathlib import Path

import pytest

import torquemin
from torquemin.core.step import Status
from torquemin.kernels import constants

PACKAGE = Path(torquemin.__file__).parent

#: Bottom up: a module may import from its own layer or any layer below it.
LAYERS: list[set[str]] = [
    {"errors", "_version"},
    {"kernels"},
    {"_optional", "_files", "_threads"},
    {"core"},
    {"robots", "plants", "viz"},
    {"methods"},
    {"simulate"},
    {"scenarios"},
    {"optimal", "sweeps"},
    {"report"},
    {"cli"},
    {""},  # torquemin/__init__.py: the curated API, which nothing inside imports
]

#: What ``import torquemin`` must not load (each is loaded where it is used).
HEAVY = ("matplotlib", "typer", "tqdm", "numba", "pinocchio", "mujoco", "casadi", "dask",
         "distributed", "pyarrow", "daqp")


def module_name(path: Path) -> str:
    parts = list(path.relative_to(PACKAGE.parent).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


MODULES = {module_name(p): p for p in sorted(PACKAGE.rglob("*.py"))}


def layer_of(module: str) -> int:
    top = module.split(".")[1] if "." in module else ""
    for index, names in enumerate(LAYERS):
        if top in names:
            return index
    raise AssertionError(f"{module} is in no layer: add its top-level name to LAYERS")


def resolve(importer: str, node: ast.ImportFrom | ast.Import) -> list[tuple[str, list[str]]]:
    """``(target module, names imported from it)`` of one import statement, for the
    torquemin modules it names (``from pkg import submodule`` targets the submodule)."""
    if isinstance(node, ast.Import):
        return [(a.name, []) for a in node.names if a.name.split(".")[0] == "torquemin"]
    base = node.module or ""
    if node.level:  # relative import
        package = importer if MODULES[importer].name == "__init__.py" else \
            importer.rsplit(".", 1)[0]
        for _ in range(node.level - 1):
            package = package.rsplit(".", 1)[0]
        base = f"{package}.{base}" if base else package
    if base.split(".")[0] != "torquemin":
        return []
    out = []
    plain = []
    for alias in node.names:
        sub = f"{base}.{alias.name}"
        if sub in MODULES:
            out.append((sub, []))
        else:
            plain.append(alias.name)
    if plain:
        out.append((base, plain))
    return out


def import_graph() -> dict[str, list[tuple[str, list[str], int]]]:
    graph = {}
    for name, path in MODULES.items():
        edges = []
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, (ast.Import, ast.ImportFrom)):
                for target, names in resolve(name, node):
                    assert target in MODULES, f"{name}:{node.lineno} imports unknown {target}"
                    edges.append((target, names, node.lineno))
        graph[name] = edges
    return graph


GRAPH = import_graph()


def test_every_module_is_in_a_layer():
    for name in MODULES:
        layer_of(name)


def test_imports_only_go_down_the_layers():
    upward = [f"{name}:{line} imports {target} (layer {layer_of(target)} above "
              f"{layer_of(name)})"
              for name, edges in GRAPH.items() for target, _, line in edges
              if layer_of(target) > layer_of(name)]
    assert not upward, "\n".join(upward)


def test_no_import_cycle():
    """A depth-first search over the module graph (package ``__init__`` files
    re-export their submodules, so an edge to a package's submodule does not also
    count as an edge to the package)."""
    state: dict[str, int] = {}
    stack: list[str] = []
    cycles: list[str] = []

    def visit(node: str) -> None:
        state[node] = 1
        stack.append(node)
        for target, _, _ in GRAPH[node]:
            if target == node:
                continue
            if state.get(target) == 1:
                cycles.append(" -> ".join(stack[stack.index(target):] + [target]))
            elif target not in state:
                visit(target)
        stack.pop()
        state[node] = 2

    for name in GRAPH:
        if name not in state:
            visit(name)
    assert not cycles, "\n".join(cycles)


#: The parts of ``methods/mpc/`` in their order: each imports only those before it.
MPC_PARTS = ("knots", "horizon", "joint_limits", "solve", "nominal", "paths", "method")


def test_the_parts_of_mpc_import_only_those_before_them():
    package = "torquemin.methods.mpc"
    parts = {f"{package}.{part}": index for index, part in enumerate(MPC_PARTS)}
    assert set(parts) == {m for m in MODULES if m.startswith(package + ".")}
    later = [f"{name}:{line} imports {target}" for name, index in parts.items()
             for target, _, line in GRAPH[name]
             if (target == package or parts.get(target, -1) >= index)]
    assert not later, "\n".join(later)


def test_no_private_name_crosses_a_module():
    crossing = [f"{name}:{line} imports {n} from {target}"
                for name, edges in GRAPH.items() for target, names, line in edges
                for n in names if n.startswith("_") and n != "__version__"]
    assert not crossing, "\n".join(crossing)


def test_the_checker_sees_imports_inside_functions():
    """The graph holds function-level imports too: the CLI imports its commands'
    modules inside the commands (so that ``torquemin --help`` stays fast)."""
    assert any(target == "torquemin.report.reproduce" for target, _, _ in GRAPH["torquemin.cli"])


def test_kernel_status_codes_are_the_status_values():
    for status in Status:
        assert getattr(constants, f"STATUS_{status.name}") == int(status)


def test_import_torquemin_loads_no_heavy_dependency():
    code = ("import json, sys, torquemin; "
            f"print(json.dumps([m for m in {list(HEAVY)!r} if m in sys.modules]))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout
    assert json.loads(out) == []


@pytest.mark.parametrize("name", ["simulate", "run_scenario", "load_scenario", "list_scenarios",
                                  "Problem", "Result", "Step", "Status", "Snapshot", "Robot",
                                  "Line", "BangBangLine", "QuinticLine", "Method", "METHODS",
                                  "make_method", "Plant", "make_plant", "metrics", "goal",
                                  "TorqueminError", "UserInputError", "robots", "methods",
                                  "plants"])
def test_public_api(name):
    assert name in torquemin.__all__ and hasattr(torquemin, name)

"""The package's import graph: no cycle, every arrow pointing down, no private name shared.

Read from the source with :mod:`ast`, imports inside functions included (a cycle hidden
in a function is still a cycle: neither module can be understood, or moved, alone).
"""

import ast
from pathlib import Path

import montecarlo

PACKAGE = Path(montecarlo.__file__).parent

LAYERS = (
    ("montecarlo", "montecarlo.errors"),  # the version, the errors a user's input can cause
    ("montecarlo.numerics",),  # kernels both solvers share
    ("montecarlo.model",),  # geometry, tolerance zones, the exact contact and solver
    ("montecarlo.fast",),  # the fast path
    ("montecarlo.mc",),  # studies, sampling, chunks, the audit, yields
    ("montecarlo.io",),  # files in and out
    ("montecarlo.paper",),  # the seed paper's tables and their reproduction
    ("montecarlo.analysis",),  # surfaces, allowable tolerances, decisions
    ("montecarlo.run",),  # running studies
    ("montecarlo.report",),  # the report
    ("montecarlo.bench", "montecarlo.cli", "montecarlo.__main__"),  # the commands
)
"""The package's layers, bottom first: a module imports only from its own layer or below."""


def _name(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _modules() -> dict[str, tuple[Path, ast.Module]]:
    return {
        _name(path): (path, ast.parse(path.read_text(encoding="utf-8")))
        for path in PACKAGE.rglob("*.py")
        if "__pycache__" not in path.parts
    }


def _imports(name: str, path: Path, tree: ast.Module, modules) -> list[tuple[str, list[str]]]:
    """``(module, names)`` of every import of the package in ``tree``, absolute; ``names``
    empty where a module itself is imported."""
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.level >= 1:
            base = package.split(".")
            base = base[: len(base) - (node.level - 1)]
            module = ".".join([*base, *([node.module] if node.module else [])])
            for alias in node.names:
                if f"{module}.{alias.name}" in modules:  # from . import kernels
                    found.append((f"{module}.{alias.name}", []))
                else:
                    found.append((module, [alias.name]))
        elif isinstance(node, ast.ImportFrom) and (node.module or "").startswith("montecarlo"):
            found.append((node.module, [alias.name for alias in node.names]))
    return found


def _graph() -> dict[str, set[str]]:
    modules = _modules()
    return {
        name: {m for m, _ in _imports(name, path, tree, modules) if m in modules and m != name}
        for name, (path, tree) in modules.items()
    }


def _layer(module: str) -> int:
    for rank, members in enumerate(LAYERS):
        if any(module == m or (module.startswith(m + ".") and m != "montecarlo") for m in members):
            return rank
    raise AssertionError(f"{module} is in no layer of LAYERS")


def _cycle(graph: dict[str, set[str]]) -> list[str] | None:
    state: dict[str, int] = {}
    path: list[str] = []

    def visit(node: str) -> list[str] | None:
        state[node] = 1
        path.append(node)
        for nxt in sorted(graph[node]):
            if state.get(nxt) == 1:
                return [*path[path.index(nxt) :], nxt]
            if nxt not in state and (found := visit(nxt)):
                return found
        state[node] = 2
        path.pop()
        return None

    for node in sorted(graph):
        if node not in state and (found := visit(node)):
            return found
    return None


def test_the_cycle_finder_finds_a_cycle():
    assert _cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": set()}) == ["a", "b", "c", "a"]
    assert _cycle({"a": {"b"}, "b": set()}) is None


def test_the_graph_sees_imports_inside_functions_and_of_modules():
    graph = _graph()
    assert "montecarlo.fast.kernels" in graph["montecarlo.fast.solver"]  # from . import kernels
    assert "montecarlo.run.cluster" in graph["montecarlo.run.executors"]  # inside a function
    assert "montecarlo.model.kinematics" in graph["montecarlo.io.cases"]


def test_no_import_cycle_inside_the_package():
    cycle = _cycle(_graph())
    assert cycle is None, " -> ".join(cycle or [])


def test_every_module_is_in_a_layer_and_every_import_points_down():
    up = [
        f"{name} (layer {_layer(name)}) imports {other} (layer {_layer(other)})"
        for name, imported in _graph().items()
        for other in imported
        if _layer(other) > _layer(name)
    ]
    assert not up, up


def test_a_layer_imports_nothing_from_above():
    assert _layer("montecarlo.fast.kernels") > _layer("montecarlo.model.contact")
    assert _layer("montecarlo.cli") == len(LAYERS) - 1
    assert _layer("montecarlo") == 0


def test_no_private_name_is_imported_from_another_module():
    modules = _modules()
    crossings = [
        f"{name} imports {module}.{imported}"
        for name, (path, tree) in modules.items()
        for module, names in _imports(name, path, tree, modules)
        for imported in names
        if imported.startswith("_") and not imported.startswith("__")
    ]
    assert not crossings, crossings


def test_no_private_attribute_of_another_module_is_used():
    modules = _modules()
    crossings = []
    for name, (path, tree) in modules.items():
        imported = {
            m.rpartition(".")[2] for m, names in _imports(name, path, tree, modules) if not names and m in modules
        }
        for node in ast.walk(tree):
            if (
                isinstance(node, ast.Attribute)
                and isinstance(node.value, ast.Name)
                and node.value.id in imported
                and node.attr.startswith("_")
                and not node.attr.startswith("__")
            ):
                crossings.append(f"{name} uses {node.value.id}.{node.attr}")
    assert not crossings, crossings

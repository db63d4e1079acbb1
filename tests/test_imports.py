"""The package's import graph: no cycle, and no private name used outside its module.

Read from the source with :mod:`ast`, imports inside functions included (a cycle hidden
in a function is still a cycle: neither module can be understood, or moved, alone).
"""

import ast
from pathlib import Path

import montecarlo

PACKAGE = Path(montecarlo.__file__).parent


def _modules() -> dict[str, ast.Module]:
    return {path.stem: ast.parse(path.read_text(encoding="utf-8")) for path in PACKAGE.glob("*.py")}


def _imports(tree: ast.Module) -> list[tuple[str, list[str]]]:
    """``(module, names)`` of every relative import of the package in ``tree``."""
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.level == 1:
            if node.module is None:  # from . import x, y
                found += [(alias.name, []) for alias in node.names]
            else:
                found.append((node.module.split(".")[0], [alias.name for alias in node.names]))
    return found


def _graph() -> dict[str, set[str]]:
    modules = _modules()
    return {name: {m for m, _ in _imports(tree) if m in modules and m != name} for name, tree in modules.items()}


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


def test_no_import_cycle_inside_the_package():
    cycle = _cycle(_graph())
    assert cycle is None, " -> ".join(cycle or [])


def test_no_private_name_is_imported_from_another_module():
    crossings = [
        f"{name} imports {module}.{imported}"
        for name, tree in _modules().items()
        for module, names in _imports(tree)
        for imported in names
        if imported.startswith("_") and not imported.startswith("__")
    ]
    assert not crossings, crossings


def test_no_private_attribute_of_another_module_is_used():
    modules = _modules()
    crossings = []
    for name, tree in modules.items():
        imported = {m for m, names in _imports(tree) if not names and m in modules}  # from . import m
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

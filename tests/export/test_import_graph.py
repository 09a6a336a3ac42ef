"""The modules of ``export`` import each other without a cycle, imports inside functions included."""

from __future__ import annotations

import ast
from pathlib import Path

import export

PACKAGE = Path(export.__file__).parent


def imports_of(path: Path) -> set[str]:
    """The ``export.*`` modules ``path`` imports anywhere in its body (top level or in a function)."""
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            found |= {alias.name for alias in node.names if alias.name.startswith("export.")}
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module is not None:
            if node.module == "export":
                found |= {f"export.{alias.name}" for alias in node.names}
            elif node.module.startswith("export."):
                found.add(node.module)
    return found


def graph() -> dict[str, set[str]]:
    modules = {f"export.{path.stem}": path for path in PACKAGE.glob("*.py") if path.stem != "__init__"}
    return {name: imports_of(path) & set(modules) - {name} for name, path in modules.items()}


def cycle(edges: dict[str, set[str]]) -> list[str] | None:
    """One import cycle as a path of module names (first = last), or None."""
    state: dict[str, str] = {}

    def visit(node: str, path: list[str]) -> list[str] | None:
        state[node] = "open"
        for target in sorted(edges[node]):
            if state.get(target) == "open":
                return [*path[path.index(target) :], target]
            if target not in state and (found := visit(target, [*path, target])):
                return found
        state[node] = "done"
        return None

    for start in sorted(edges):
        if start not in state and (found := visit(start, [start])):
            return found
    return None


def test_the_module_graph_of_export_is_acyclic() -> None:
    edges = graph()
    assert edges["export.build"] >= {"export.arm", "export.controller_cost", "export.domain_check"}
    assert cycle(edges) is None, " -> ".join(cycle(edges) or [])


def test_a_cycle_is_found_through_an_import_inside_a_function(tmp_path: Path) -> None:
    (tmp_path / "a.py").write_text("from export import b\n")
    (tmp_path / "b.py").write_text("def f():\n    from export.a import g\n")
    edges = {f"export.{p.stem}": imports_of(p) for p in (tmp_path / "a.py", tmp_path / "b.py")}
    assert cycle(edges) == ["export.a", "export.b", "export.a"]

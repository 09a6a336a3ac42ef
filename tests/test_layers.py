"""The dependency rule of docs/ARCHITECTURE.md: project imports point down the layers only, and no package
has an import cycle among its modules (imports inside functions count: they only hide a cycle)."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
ALLOWED: dict[str, set[str]] = {
    "controller": set(),
    "sim_stub": set(),
    "training": {"controller", "sim_stub"},
    "export": {"controller"},
    "hil": {"controller", "sim_stub", "training", "export"},
    "evaluation": {"controller", "sim_stub", "training", "export", "hil"},
    "pqlf": {"controller", "sim_stub", "training", "export", "hil", "evaluation"},
}


def _imported_names(tree: ast.AST) -> list[str]:
    """Every absolute module name ``tree`` imports, and ``package.name`` for each ``from package import name``."""
    names: list[str] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names += [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.append(node.module)
            names += [f"{node.module}.{alias.name}" for alias in node.names]
    return names


def _module_name(root: Path, path: Path) -> str:
    parts = path.relative_to(root).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _edges(tree: ast.AST, modules: set[str]) -> set[str]:
    """The modules of ``modules`` that ``tree`` imports. ``from package import submodule`` is an edge to the
    submodule only: the package itself is already being imported as the importer's parent."""
    edges: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            edges.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            submodules = {f"{node.module}.{alias.name}" for alias in node.names} & modules
            edges.update(submodules)
            if len(submodules) < len(node.names):
                edges.add(node.module)
    return edges & modules


def module_graph(root: Path, package: str) -> dict[str, set[str]]:
    """Module → the modules of the same package it imports (anywhere in the file)."""
    files = {_module_name(root, path): path for path in sorted((root / package).rglob("*.py"))}
    return {
        module: _edges(ast.parse(path.read_text(encoding="utf-8")), set(files)) - {module}
        for module, path in files.items()
    }


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One import cycle of ``graph`` as a path that ends where it starts, or None (depth-first search)."""
    state: dict[str, int] = {}  # 1: on the current path, 2: done
    path: list[str] = []

    def visit(node: str) -> list[str] | None:
        state[node], found = 1, None
        path.append(node)
        for nxt in sorted(graph.get(node, ())):
            if state.get(nxt) == 1:
                return [*path[path.index(nxt) :], nxt]
            if nxt not in state and (found := visit(nxt)):
                return found
        path.pop()
        state[node] = 2
        return None

    for start in sorted(graph):
        if start not in state and (cycle := visit(start)):
            return cycle
    return None


def _project_imports(path: Path) -> set[str]:
    """Top-level project packages that ``path`` imports (module level or inside functions)."""
    return {
        name.split(".")[0] for name in _imported_names(ast.parse(path.read_text(encoding="utf-8")))
    } & ALLOWED.keys()


@pytest.mark.parametrize("package", sorted(ALLOWED))
def test_imports_point_down_the_layers(package: str) -> None:
    wrong = {
        str(path.relative_to(ROOT)): sorted(_project_imports(path) - ALLOWED[package] - {package})
        for path in sorted((ROOT / package).rglob("*.py"))
    }
    assert not {file: bad for file, bad in wrong.items() if bad}, "imports against the dependency rule"


@pytest.mark.parametrize("package", sorted(ALLOWED))
def test_no_import_cycle_inside_a_package(package: str) -> None:
    assert find_cycle(module_graph(ROOT, package)) is None


@pytest.mark.parametrize("folder", [*sorted(ALLOWED), "tests"])
def test_no_module_imports_a_main_module(folder: str) -> None:
    """``python -m X`` runs ``X/__main__.py``, a shim over ``X.cli``: importing it would run the command."""
    offenders = [
        f"{path.relative_to(ROOT)}: {name}"
        for path in sorted((ROOT / folder).rglob("*.py"))
        for name in _imported_names(ast.parse(path.read_text(encoding="utf-8")))
        if name.endswith(".__main__") or name == "__main__"
    ]
    assert not offenders


def test_the_cycle_check_finds_a_cycle_hidden_in_a_function(tmp_path: Path) -> None:
    package = tmp_path / "scratch"
    package.mkdir()
    (package / "__init__.py").write_text("")
    (package / "a.py").write_text("from scratch.b import g\n\ndef f():\n    return g()\n")
    (package / "b.py").write_text("def g():\n    from scratch import a\n    return a\n")
    (package / "c.py").write_text("import scratch.a\n")
    assert find_cycle(module_graph(tmp_path, "scratch")) == ["scratch.a", "scratch.b", "scratch.a"]
    (package / "b.py").write_text("def g():\n    return 1\n")
    assert find_cycle(module_graph(tmp_path, "scratch")) is None

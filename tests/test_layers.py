"""The dependency rule of docs/ARCHITECTURE.md: project imports point down the layers only."""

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
    "pqlf": {"controller", "sim_stub", "training", "export", "hil"},
}


def _project_imports(path: Path) -> set[str]:
    """Top-level project packages that ``path`` imports (module level or inside functions)."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            names = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names = [node.module]
        else:
            continue
        found.update(name.split(".")[0] for name in names if name.split(".")[0] in ALLOWED)
    return found


@pytest.mark.parametrize("package", sorted(ALLOWED))
def test_imports_point_down_the_layers(package: str) -> None:
    wrong = {
        str(path.relative_to(ROOT)): sorted(_project_imports(path) - ALLOWED[package] - {package})
        for path in sorted((ROOT / package).rglob("*.py"))
    }
    assert not {file: bad for file, bad in wrong.items() if bad}, "imports against the dependency rule"

"""`pip install .` is the controller and its links: they import and open a link without any extra's package."""

from __future__ import annotations

import ast
import subprocess
import sys
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
EXTRAS_ONLY = ("scipy", "matplotlib", "gymnasium", "dask", "distributed", "onnx", "onnxruntime", "tqdm")
"""Modules that only the extras install: the controller must run without them."""
DISTRIBUTION_OF = {"numpy": "numpy", "serial": "pyserial", "can": "python-can", "cantools": "cantools",
                   "pymavlink": "pymavlink", "cryptography": "cryptography", "mcap": "mcap",
                   "zstandard": "mcap"}  # fmt: skip
"""zstandard comes with mcap (its chunk compression); the trace catches its errors when reading a damaged file."""

BLOCK_AND_RUN = """
import importlib, importlib.abc, pkgutil, sys
BLOCKED = set(sys.argv[1].split(","))

class Block(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in BLOCKED:
            raise ImportError(f"{name} is not installed by `pip install .`")
        return None

sys.meta_path.insert(0, Block())
import controller
for info in pkgutil.walk_packages(controller.__path__, "controller."):
    if not info.name.endswith("__main__"):
        importlib.import_module(info.name)
from controller.links import open_link
link = open_link("can:virtual:pqlf-install-check")
link.close()
print("ok", len(sys.modules))
"""


def test_the_controller_imports_and_opens_a_can_link_without_the_extras() -> None:
    done = subprocess.run([sys.executable, "-c", BLOCK_AND_RUN, ",".join(EXTRAS_ONLY)], capture_output=True,
                          text=True, timeout=120, cwd=ROOT)  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert done.stdout.startswith("ok")


def _third_party_modules(package: Path) -> set[str]:
    """Top-level modules outside the standard library and the project that ``package`` imports anywhere."""
    found: set[str] = set()
    for path in package.rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.Import):
                found.update(alias.name.split(".")[0] for alias in node.names)
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                found.add(node.module.split(".")[0])
    return found - set(sys.stdlib_module_names) - {"controller", "__future__"}


def test_the_base_dependencies_are_what_the_controller_imports() -> None:
    project = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))["project"]
    base = {requirement.split(">")[0].split("=")[0].split("[")[0].strip() for requirement in project["dependencies"]}
    imported = _third_party_modules(ROOT / "controller") - {"onnxruntime"}  # the [onnx] backend, imported lazily
    assert {DISTRIBUTION_OF[module] for module in imported} == base
    assert {"onnx", "train", "paper", "dev"} <= set(project["optional-dependencies"])

"""The README is the user's manual and docs/ the record: short, no commit ids, and every link, path and
``python -m`` command they name exists in the repository."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PAGES = sorted([ROOT / "README.md", ROOT / "CONTRIBUTING.md", *(ROOT / "docs").glob("*.md")])
PACKAGES = ("controller", "sim_stub", "training", "export", "hil", "evaluation", "pqlf")
HISTORY = {"CHANGELOG.md", "RESULTS.md", "PQLF_RECORD.md"}
"""Pages that record figures by the commit they were measured at: commit ids belong there only."""


def test_the_readme_is_a_manual_not_a_notebook() -> None:
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    assert len(text.splitlines()) <= 250
    assert not re.findall(r"\b[0-9a-f]{7,40}\b", text), "commit ids belong in docs/RESULTS.md and the changelog"


@pytest.mark.parametrize("page", PAGES, ids=lambda page: page.name)
def test_every_relative_link_resolves(page: Path) -> None:
    text = page.read_text(encoding="utf-8")
    missing = [
        target
        for target in re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", text)
        if "://" not in target and not target.startswith("mailto:") and not (page.parent / target).exists()
    ]
    assert not missing


@pytest.mark.parametrize("page", PAGES, ids=lambda page: page.name)
def test_every_named_path_and_module_exists(page: Path) -> None:
    text = page.read_text(encoding="utf-8")
    paths = [
        path.rstrip("/")
        for path in re.findall(rf"`((?:{'|'.join(PACKAGES)}|tests|scripts|docs)/[\w/.\-]+)`", text)
        if page.name not in HISTORY
    ]
    modules = re.findall(rf"python -m ((?:{'|'.join(PACKAGES)})(?:\.\w+)*)", text)
    missing = [path for path in paths if not (ROOT / path).exists()]
    missing += [
        module
        for module in modules
        if not (
            ROOT.joinpath(*module.split(".")).with_suffix(".py").exists()
            or (ROOT.joinpath(*module.split(".")) / "__main__.py").exists()
        )
    ]
    assert not missing

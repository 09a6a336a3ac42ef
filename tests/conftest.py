"""Tests write only under their temporary folders: a session that adds or changes a file in the
working tree's build/ fails, naming the files (a test that forgets ``tmp_path`` shows up here)."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest

BUILD = Path(__file__).resolve().parents[1] / "build"


def _snapshot() -> dict[Path, int]:
    if not BUILD.is_dir():
        return {}
    return {path: path.stat().st_mtime_ns for path in BUILD.rglob("*") if path.is_file()}


@pytest.fixture(scope="session", autouse=True)
def _nothing_written_into_the_tree() -> Iterator[None]:
    before = _snapshot()
    yield
    written = sorted(str(p.relative_to(BUILD.parent)) for p, t in _snapshot().items() if before.get(p) != t)
    assert not written, f"tests wrote into the working tree (use tmp_path): {written[:10]}"

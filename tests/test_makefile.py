"""The Makefile is the front door: `make help` must list every target a user can call."""

from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _targets() -> set[str]:
    """Every explicit rule target of the Makefile that a user may type (no variables, no patterns, no files)."""
    names = set()
    for line in (ROOT / "Makefile").read_text().splitlines():
        match = re.match(r"^([a-z][a-z-]*):(?!=)", line)
        if match:
            names.add(match.group(1))
    return names


@pytest.mark.skipif(shutil.which("make") is None, reason="make is not installed")
def test_make_help_lists_every_target() -> None:
    out = subprocess.run(["make", "-s", "help"], cwd=ROOT, capture_output=True, text=True, check=True).stdout
    listed = set(re.findall(r"^\s+make ([a-z-]+)\s", out, flags=re.MULTILINE))
    assert _targets() <= listed, f"targets without a '## ' help text: {sorted(_targets() - listed)}"
    assert listed <= _targets()

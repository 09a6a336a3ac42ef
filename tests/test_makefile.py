"""The Makefile is the front door: `make help` must list every target a user can call."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
from collections.abc import Callable
from pathlib import Path
from typing import Any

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


FAKE_PY = """#!/usr/bin/env bash
# stands in for the venv's python: logs its arguments; `-m training --out D` leaves D/model.json
echo "$*" >> "{log}"
if [ "$2" = training ]; then mkdir -p "$4" && echo '{{}}' > "$4/model.json"; fi
"""


@pytest.fixture
def fake_make(tmp_path: Path) -> Callable[..., tuple[str, list[str]]]:
    """``make`` in the repo with build/, the venv stamp and python redirected under tmp_path."""
    log = tmp_path / "python.log"
    python = tmp_path / "python"
    python.write_text(FAKE_PY.format(log=log))
    python.chmod(0o755)
    stamp = tmp_path / "installed-stamp"
    stamp.touch()  # newer than pyproject.toml: the shared venv is never reinstalled from here

    def make(*args: str) -> tuple[str, list[str]]:
        start = len(log.read_text().splitlines()) if log.exists() else 0
        done = subprocess.run(
            ["make", "-s", f"BUILD={tmp_path / 'build'}", f"STAMP={stamp}", f"PY={python}", *args],
            cwd=ROOT, capture_output=True, text=True, check=True, timeout=60,
        )  # fmt: skip
        calls = log.read_text().splitlines()[start:] if log.exists() else []
        return done.stdout + done.stderr, calls

    return make


def _trained_with(calls: list[str]) -> list[str]:
    return [call for call in calls if call.startswith("-m training")]


@pytest.mark.skipif(shutil.which("make") is None, reason="make is not installed")
def test_a_model_is_remade_for_another_seed_and_reused_for_the_same(fake_make: Callable[..., Any]) -> None:
    model = "build/artifacts/perceptron/model.json"
    _, calls = fake_make("SEED=0", "export")
    assert [c.split("--seed ")[1] for c in _trained_with(calls)] == ["0"]
    _, calls = fake_make("SEED=0", "export")
    assert _trained_with(calls) == [], "the seed-0 model is up to date"
    _, calls = fake_make("SEED=4", "export")
    assert [c.split("--seed ")[1] for c in _trained_with(calls)] == ["4"], f"SEED=4 reused {model}"
    _, calls = fake_make("SEED=0", "export")
    assert [c.split("--seed ")[1] for c in _trained_with(calls)] == ["0"]


@pytest.mark.skipif(shutil.which("make") is None, reason="make is not installed")
def test_make_run_needs_no_debian_packages_and_says_what_it_skipped(fake_make: Callable[..., Any]) -> None:
    out, calls = fake_make("HAVE_ARM=", "run")
    assert (
        "ensure-debs"
        not in subprocess.run(["make", "-n", "run"], cwd=ROOT, capture_output=True, text=True, check=False).stdout
    )
    export = [call for call in calls if call.startswith("-m export")]
    assert export and export[0].endswith("--no-firmware")
    assert "make firmware" in out and "sudo apt-get install -y gcc-arm-none-eabi" in out
    assert any(call.startswith("-m hil") for call in calls)


def _ensure_debs(tmp_path: Path, *args: str) -> subprocess.CompletedProcess[str]:
    """scripts/ensure-debs.sh as a non-root user (an ``id`` that says uid 1000 first on PATH)."""
    fake_bin = tmp_path / "bin"
    fake_bin.mkdir(exist_ok=True)
    (fake_bin / "id").write_text("#!/bin/sh\necho 1000\n")
    (fake_bin / "id").chmod(0o755)
    env = {**os.environ, "PATH": f"{fake_bin}:{os.environ['PATH']}"}
    script = ROOT / "scripts" / "ensure-debs.sh"
    return subprocess.run([str(script), *args], capture_output=True, text=True, env=env, check=False, timeout=30)


@pytest.mark.skipif(shutil.which("dpkg-query") is None, reason="not a Debian system")
def test_missing_debs_as_a_user_give_one_line_with_the_install_command(tmp_path: Path) -> None:
    done = _ensure_debs(tmp_path, "bash", "pqlf-no-such-package")
    assert done.returncode == 0
    assert done.stderr.splitlines() == [
        "pqlf: missing Debian packages: install with: sudo apt-get install -y pqlf-no-such-package"
    ]
    assert _ensure_debs(tmp_path, "--require", "pqlf-no-such-package").returncode == 1
    assert _ensure_debs(tmp_path, "--require", "bash").returncode == 0


@pytest.mark.skipif(shutil.which("make") is None, reason="make is not installed")
def test_make_run_and_make_hil_write_different_reports() -> None:
    def json_of(target: str) -> set[str]:
        dry = subprocess.run(["make", "-n", target], cwd=ROOT, capture_output=True, text=True, check=False).stdout
        return set(re.findall(r"-m hil .*?--json (\S+)", dry.replace("\\\n", " ")))

    assert json_of("run") and json_of("hil") and not json_of("run") & json_of("hil")

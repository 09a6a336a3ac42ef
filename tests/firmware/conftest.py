"""The C controller step built once per session: plain (for ctypes) and under ASan/UBSan."""

from __future__ import annotations

import os
import subprocess
from pathlib import Path

import pytest

from export.controller_sil import build_library


@pytest.fixture(scope="session")
def library(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return build_library(tmp_path_factory.mktemp("controller"))


def sanitizer_env() -> dict[str, str]:
    """What a Python process needs to load an ASan/UBSan-built library through ctypes."""
    runtimes = [
        subprocess.run(["gcc", f"-print-file-name={name}"], capture_output=True, text=True, check=True).stdout.strip()
        for name in ("libasan.so", "libubsan.so")
    ]
    return {
        **os.environ,
        "LD_PRELOAD": ":".join(runtimes),
        "ASAN_OPTIONS": "detect_leaks=0:abort_on_error=0",
        "UBSAN_OPTIONS": "halt_on_error=1:print_stacktrace=1",
    }


@pytest.fixture(scope="session")
def kernel_export(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A briefly trained perceptron, exported (fixed_point.json, pqlf_model.h, the kernel): its folder."""
    from export.pipeline import export_model
    from tests.export.conftest import train_into

    artifacts = tmp_path_factory.mktemp("kernel") / "artifacts"
    model_dir = artifacts / "perceptron"
    model_dir.mkdir(parents=True)
    train_into(model_dir, seed=0, max_epochs=40)
    export_model(model_dir, artifacts)
    return artifacts

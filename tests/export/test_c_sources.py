"""The hand-written C: what firmware copies (export/c/src/) apart from what builds and measures it here."""

from __future__ import annotations

import fnmatch
from pathlib import Path

import pytest

from controller.errors import ExportError
from export.c_codegen import C_FOLDERS, static_names, static_source

ROOT = Path(__file__).resolve().parents[2]
SHIPPED = {
    "pqlf_infer.c",
    "pqlf_infer.h",
    "pqlf_controller.c",
    "pqlf_controller.h",
    "pqlf_controller_internal.h",
    "pqlf_controller_serial.c",
    "pqlf_controller_example.c",
    "pqlf_cmac.c",
    "pqlf_cmac.h",
}


def test_src_holds_exactly_what_firmware_copies_and_no_name_is_in_both_folders() -> None:
    assert set(static_names("src")) == SHIPPED
    harness = set(static_names("harness"))
    assert {"startup.c", "mps2.ld", "host_runner.c", "pqlf_mem.c", "classify_dispatch.h"} <= harness
    assert not harness & SHIPPED


def test_static_source_finds_either_folder_by_name_and_refuses_an_unknown_one() -> None:
    assert "pqlf_step(" in static_source("pqlf_controller.h")
    assert "ENTRY(reset_handler)" in static_source("mps2.ld")
    with pytest.raises(ExportError, match=r"nosuch\.c"):
        static_source("nosuch.c")


def test_package_data_ships_every_c_file() -> None:
    """A non-editable install carries only what pyproject's package-data names."""
    tomllib = pytest.importorskip("tomllib")  # Python 3.11+
    patterns = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))["tool"]["setuptools"]
    globs = patterns["package-data"]["export"]
    for folder in C_FOLDERS:
        for name in static_names(folder):
            relative = f"c/{folder}/{name}"
            assert any(fnmatch.fnmatch(relative, glob) for glob in globs), relative

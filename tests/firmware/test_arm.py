"""The controller step compiles for Cortex-M0 and M4 with the firmware flags, integer only."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from export.arm import arm_compile, float_symbols, section_sizes
from export.controller_codegen import write_controller_sources

pytestmark = pytest.mark.skipif(
    shutil.which("arm-none-eabi-gcc") is None, reason="arm-none-eabi-gcc missing (Debian gcc-arm-none-eabi)"
)


@pytest.mark.parametrize("cpu", ["cortex-m0", "cortex-m4"])
def test_the_step_builds_for_cortex_m_without_floating_point(tmp_path: Path, cpu: str) -> None:
    write_controller_sources(tmp_path)
    objects = [arm_compile(tmp_path, tmp_path, cpu, name) for name in ("pqlf_controller.c", "pqlf_controller_serial.c")]
    arm_compile(tmp_path, tmp_path, cpu, "pqlf_dbc.c")
    arm_compile(tmp_path, tmp_path, cpu, "pqlf_controller_example.c")  # the README's example
    for step in objects:
        assert float_symbols(step) == []
        sizes = section_sizes(step)
        assert sizes["data"] == sizes["bss"] == 0  # no globals: all state is the caller's pqlf_state
        assert sizes["text"] + sizes["rodata"] < 6 * 1024

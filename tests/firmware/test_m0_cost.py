"""Instructions per step on the Cortex-M0 (QEMU microbit): SysTick under -icount, cross-checked by QEMU's trace."""

from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

import pytest

from export.arm import PIL_MACHINES
from export.controller_cost import M0_COST_QEMU_ICOUNT, cost_ticks, prepare, step_instructions

pytestmark = pytest.mark.skipif(
    shutil.which("qemu-system-arm") is None or shutil.which("arm-none-eabi-gcc") is None,
    reason="qemu-system-arm or arm-none-eabi-gcc missing (Debian qemu-system-arm, gcc-arm-none-eabi; make setup)",
)


def traced_steps(elf: Path, log: Path) -> list[int]:
    """Instructions of each ``pqlf_step`` call, from its ``bl`` to the return, counted one per line of
    ``-singlestep -d exec,nochain`` (every executed instruction is its own translation block)."""
    listing = subprocess.run(["arm-none-eabi-objdump", "-d", str(elf)], capture_output=True, text=True).stdout
    call = int(re.search(r"^\s*([0-9a-f]+):\s+\S+ \S+\s+bl\s+[0-9a-f]+ <pqlf_step>", listing, re.M).group(1), 16)
    command = ["qemu-system-arm", "-M", PIL_MACHINES["cortex-m0"], "-nographic", "-semihosting", "-monitor", "none",
               "-serial", "none", "-icount", M0_COST_QEMU_ICOUNT, "-singlestep", "-d", "exec,nochain", "-D", str(log),
               "-kernel", str(elf)]  # fmt: skip
    subprocess.run(command, capture_output=True, timeout=300, check=True)
    counts, start = [], None
    lines = [line for line in log.read_text().splitlines() if line.startswith("Trace ")]
    for index, line in enumerate(lines):
        pc = int(line.split("/")[1], 16)
        if pc == call:
            start = index
        elif pc == call + 4 and start is not None:
            counts.append(index - start)
            start = None
    return counts


def test_the_m0_counts_agree_with_qemus_trace_and_exceed_the_m4s(kernel_export: Path, tmp_path: Path) -> None:
    src = prepare(kernel_export, tmp_path / "src")
    m0 = step_instructions(src, tmp_path / "m0", "cortex-m0")  # raises when a tick's mode is not the one meant
    m4 = step_instructions(src, tmp_path / "m4", "cortex-m4")
    assert "microbit" in m0["method"] and M0_COST_QEMU_ICOUNT in m0["method"]
    traced = traced_steps(tmp_path / "m0" / "pqlf_controller_cost.elf", tmp_path / "exec.log")
    ticks, _ = cost_ticks()
    assert len(traced) == 4 * len(ticks)  # the kernel's replay, the table's, then both on secured frames
    for key, offset in (("ticks", 0), ("ticks_table_policy", len(ticks))):
        for name, row in m0[key].items():
            exact = traced[offset + row["tick"]]
            # SysTick spans the call's argument set-up too: a few instructions and well under 1 % more.
            assert exact <= row["instructions"] <= exact * 1.01 + 25, (key, name, exact, row)
            assert row["instructions"] > m4[key][name]["instructions"]  # Thumb-1: no 32x32->64 multiply, no divide


def test_the_stage_split_adds_up_to_the_step_on_both_cpus(kernel_export: Path, tmp_path: Path) -> None:
    """Frame checks, geometry, policy, executor and output frames account for the whole tick (the marks cost a
    few instructions each); a STOP tick has no geometry nor policy; the kernel's cost is the policy's stage."""
    src = prepare(kernel_export, tmp_path / "src")
    for cpu in ("cortex-m4", "cortex-m0"):
        figures = step_instructions(src, tmp_path / cpu, cpu)
        for key in ("ticks", "ticks_table_policy"):
            for name, row in figures[key].items():
                total = sum(row["stages"].values())
                assert row["instructions"] - 10 <= total <= row["instructions"] * 1.01 + 40, (cpu, key, name, row)
                assert row["stages"]["frame_checks"] > 0 and row["stages"]["output_frames"] > 0
            stop = figures[key]["stop"]["stages"]
            assert stop["geometry"] == stop["policy"] == 0
        kernel, table = figures["ticks"]["blocked"]["stages"], figures["ticks_table_policy"]["blocked"]["stages"]
        assert kernel["policy"] > 5 * table["policy"]
        assert abs(kernel["frame_checks"] - table["frame_checks"]) <= 5  # the same code: SysTick's resolution

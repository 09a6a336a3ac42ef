"""Processor in the loop: the step on QEMU's Cortex-M4, in lockstep over its UART, commands what the model does."""

from __future__ import annotations

import shutil
from dataclasses import replace
from pathlib import Path

import pytest

from controller.errors import LinkError
from controller.loop import ControllerConfig
from controller.policies import TablePolicy
from hil.firmware_pil import QemuStep
from hil.lockstep import run_lockstep
from hil.trial import TrialSpec

pytestmark = pytest.mark.skipif(
    shutil.which("qemu-system-arm") is None or shutil.which("arm-none-eabi-gcc") is None,
    reason="qemu-system-arm or arm-none-eabi-gcc missing (Debian qemu-system-arm, gcc-arm-none-eabi; make setup)",
)


def test_a_pil_trial_commands_what_the_model_commands_tick_by_tick() -> None:
    spec = TrialSpec("free", 50, 1, "serial", step_limit=150, stop_at_goal=False)
    model = run_lockstep(spec, TablePolicy())
    target = run_lockstep(replace(spec, firmware="qemu-m4"), TablePolicy())
    assert target["_commands"] == model["_commands"] and len(model["_commands"]) == 150
    assert {mode for mode, *_ in model["_commands"]} >= {1, 2}  # it drove: goal seeking and avoiding


def test_an_image_that_does_not_answer_is_a_clear_error(tmp_path: Path) -> None:
    bogus = tmp_path / "bogus.elf"
    bogus.write_bytes(b"not an image")
    with pytest.raises(LinkError, match=r"did not answer|stopped listening"):  # at the config or the first tick
        QemuStep(ControllerConfig(goal_ne=(1.0, 1.0)), image=bogus).step_serial(b"", 0)

"""Processor in the loop: the step on QEMU's Cortex-M4 (and Cortex-M0), in lockstep over its UART, commands what
the model does."""

from __future__ import annotations

import shutil
import subprocess
from dataclasses import replace
from pathlib import Path

import pytest

from controller.codecs.can_codec import CanSensorEncoder
from controller.codecs.common import SensorBatch
from controller.errors import LinkError
from controller.firmware import FirmwareStep, Frame
from controller.loop import ControllerConfig
from controller.messages import HeadingReading, PositionFix
from controller.policies import TablePolicy, make_policy
from export.arm import defined_symbols, float_symbols
from hil.firmware.pil import QemuStep, pil_image
from hil.firmware.step import host_library
from hil.lockstep import run_lockstep
from hil.trial import TrialSpec

pytestmark = pytest.mark.skipif(
    shutil.which("qemu-system-arm") is None or shutil.which("arm-none-eabi-gcc") is None,
    reason="qemu-system-arm or arm-none-eabi-gcc missing (Debian qemu-system-arm, gcc-arm-none-eabi; make setup)",
)


@pytest.mark.parametrize("firmware", ["qemu-m4", "qemu-m0"])
def test_a_pil_trial_commands_what_the_model_commands_tick_by_tick(firmware: str) -> None:
    """The step on QEMU's Cortex-M4 (mps2-an386) and Cortex-M0 (microbit) ≡ the Python controller."""
    spec = TrialSpec("free", 50, 1, "serial", step_limit=150, stop_at_goal=False)
    model = run_lockstep(spec, TablePolicy())
    target = run_lockstep(replace(spec, firmware=firmware), TablePolicy())
    assert target["_commands"] == model["_commands"] and len(model["_commands"]) == 150
    assert {mode for mode, *_ in model["_commands"]} >= {1, 2}  # it drove: goal seeking and avoiding


@pytest.mark.parametrize("firmware", ["qemu-m4", "qemu-m0"])
@pytest.mark.parametrize("export_fixture", ["kernel_export", "pqlf_kernel_export"])
def test_a_pil_trial_with_a_kernel_commands_what_the_model_commands(
    export_fixture: str, firmware: str, request: pytest.FixtureRequest
) -> None:
    """The perceptron's or the PQLF Q-network's kernel inside the image ≡ the fixed policy, on the M4 and on the
    M0 (no hardware divide, no DSP: the same fixed-point arithmetic in other instructions)."""
    artifacts: Path = request.getfixturevalue(export_fixture)
    policy = make_policy("fixed", artifacts)
    spec = TrialSpec("random", 100, 1, "serial", step_limit=200, stop_at_goal=False, model_dir=artifacts)
    model = run_lockstep(spec, policy)
    target = run_lockstep(replace(spec, firmware=firmware), policy)
    assert target["_commands"] == model["_commands"] and len(model["_commands"]) == 200
    # The perceptron answers as the table on every input (the export checks it); this Q-network does not.
    table = run_lockstep(spec, TablePolicy())["_commands"]
    assert (target["_commands"] == table) == (export_fixture == "kernel_export")


def test_an_image_that_does_not_answer_is_a_clear_error(tmp_path: Path) -> None:
    bogus = tmp_path / "bogus.elf"
    bogus.write_bytes(b"not an image")
    with pytest.raises(LinkError, match=r"did not answer|stopped listening"):  # at the config or the first tick
        QemuStep(ControllerConfig(goal_ne=(1.0, 1.0)), image=bogus).step_serial(b"", 0)


def test_a_pil_trial_with_the_hrlv_floor_commands_what_the_model_commands() -> None:
    """The floor travels in the configuration the bench sends the image: on the Cortex-M4 as in the model."""
    spec = TrialSpec("regular", 150, 10_004, "serial", step_limit=300, stop_at_goal=False, sonar="hrlv")
    model = run_lockstep(spec, TablePolicy())
    target = run_lockstep(replace(spec, firmware="qemu-m4"), TablePolicy())
    assert target["_commands"] == model["_commands"] and len(model["_commands"]) == 300
    assert model["_commands"] != run_lockstep(replace(spec, sonar="ideal"), TablePolicy())["_commands"]


# --- the Cortex-M0: QEMU microbit (nRF51822) -------------------------------------------------------


def test_the_m0_image_is_an_armv6m_image_for_the_microbit_memory_map() -> None:
    """Built for the M0 (ARMv6-M: Thumb-1 only) and linked at the nRF51's flash and 16 KiB of RAM."""
    image = pil_image(None, "cortex-m0")
    attributes = subprocess.run(["arm-none-eabi-readelf", "-A", str(image)], capture_output=True, text=True).stdout
    assert "Tag_CPU_arch: v6S-M" in attributes and "Tag_THUMB_ISA_use: Thumb-1" in attributes
    symbols = defined_symbols(image)
    assert 0x20000000 <= symbols["state"][0] < symbols["state"][0] + symbols["state"][1] <= 0x20004000
    assert float_symbols(image) == []


def test_each_image_answers_only_on_its_own_board() -> None:
    """The UART drivers differ (CMSDK at 0x40004000, nRF51 at 0x40002000): the M4's image is mute on the microbit."""
    config = ControllerConfig(goal_ne=(1.0, 1.0))
    own = QemuStep(config, firmware="qemu-m0")
    assert own.step_serial(b"", 0)[:2] == b"\xa5\x5a"  # a frame's sync bytes: it answered
    with pytest.raises(LinkError, match=r"did not answer"):
        QemuStep(config, image=pil_image(None, "cortex-m4"), firmware="qemu-m0").step_serial(b"", 0)


def test_an_unknown_pil_target_is_refused() -> None:
    with pytest.raises(ValueError, match=r"qemu-m4, qemu-m0"):
        QemuStep(ControllerConfig(goal_ne=(1.0, 1.0)), firmware="qemu-m3")


def test_a_missing_qemu_or_toolchain_is_a_clear_error(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("PATH", str(tmp_path))  # neither qemu-system-arm nor arm-none-eabi-gcc
    with pytest.raises(LinkError, match=r"qemu-system-arm not found \(Debian package qemu-system-arm"):
        QemuStep(ControllerConfig(goal_ne=(1.0, 1.0)), firmware="qemu-m0")
    with pytest.raises(LinkError, match=r"cannot build the Cortex-M0 image: arm-none-eabi-gcc not found"):
        pil_image.__wrapped__(None, "cortex-m0")


# --- the CAN step on the emulated MCU --------------------------------------------------------------


@pytest.mark.parametrize("firmware", ["qemu-m4", "qemu-m0"])
def test_a_can_pil_trial_commands_what_the_model_commands(firmware: str) -> None:
    """``--link can --firmware qemu-m4|qemu-m0``: pqlf_step on the target, fed the CAN link's frames over the UART."""
    spec = TrialSpec("free", 50, 1, "can", step_limit=150, stop_at_goal=False)
    model = run_lockstep(spec, TablePolicy())
    target = run_lockstep(replace(spec, firmware=firmware), TablePolicy())
    assert target["_commands"] == model["_commands"] and len(model["_commands"]) == 150
    assert {mode for mode, *_ in model["_commands"]} >= {1, 2}


def test_can_frames_of_any_length_reach_the_target_step_as_the_host_step() -> None:
    """The framing carries each frame's length: short, classic, CAN FD sized and empty frames are judged by the
    target's step exactly as by the host's (the same rejections in the status frame, the same decisions)."""
    config = ControllerConfig(goal_ne=(2.0, 1.0))
    host = FirmwareStep(host_library(None), config)
    target = QemuStep(config, firmware="qemu-m0")
    encoder = CanSensorEncoder()
    for k in range(40):
        frames = [Frame(i, d) for i, d in encoder.encode(SensorBatch((300, 40 + k, 300), PositionFix(0.1 * k, 0.0),
                                                                      HeadingReading(0.0)))]  # fmt: skip
        if k % 4 == 1:
            frames[0] = Frame(frames[0].arbitration_id, frames[0].data[:3])
        if k % 4 == 2:
            frames[1] = Frame(frames[1].arbitration_id, frames[1].data + bytes(56))  # 64 bytes: an FD frame
        if k % 4 == 3:
            frames.append(Frame(0x7FF, b""))
        assert target.step(frames, k) == host.step(frames, k), k
        assert bytes(target.decision) == bytes(host.decision), k
    assert host.rejected["dlc"] >= 20


def test_a_tick_larger_than_the_image_buffer_is_refused_not_truncated() -> None:
    target = QemuStep(ControllerConfig(goal_ne=(1.0, 1.0)), firmware="qemu-m4")
    with pytest.raises(LinkError, match="cannot hold this tick"):
        target.step_serial(bytes(5000), 0)
    with pytest.raises(LinkError, match="cannot hold this tick"):
        target.step([Frame(0x100, bytes(8))] * 300, 1)

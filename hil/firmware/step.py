"""``--firmware host`` on the bench: the C step built once per process, then ``controller.firmware``.

The bench builds the step itself (with the kernel of the artefacts folder for the fixed policy), so
``python -m hil --firmware host`` needs no separate build; ``python -m controller --firmware host``
loads the library ``make sil-lib`` built. ``--firmware qemu-m4`` (``qemu-m0``) runs the step on the
emulated Cortex-M4 (Cortex-M0) instead (processor in the loop, ``hil.firmware.pil``).
"""

from __future__ import annotations

import functools
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Final

from controller.errors import ExportError, LinkError
from controller.firmware import FIRMWARE_CHOICES, FirmwareController, integer_config, step_uses_kernel
from controller.firmware import make_controller as make_firmware_controller
from controller.link import Link
from controller.links.can_link import CanLink
from controller.links.serial_link import SerialLink
from controller.loop import Controller, ControllerConfig
from controller.policies import DEFAULT_MODEL_DIR, Policy, TablePolicy
from controller.trace import Trace
from export.controller_sil import build_library
from hil.firmware.pil import PIL_TARGETS, QemuStep
from hil.firmware.pil_batch import RecordedTrial, RecordingStep

BENCH_FIRMWARE: Final = (*FIRMWARE_CHOICES, *PIL_TARGETS)
"""``python -m hil --firmware``: also the step on QEMU's Cortex-M4 or Cortex-M0 (processor in the loop)."""


_RECORDINGS: list[list[RecordedTrial]] = []


@contextmanager
def recording() -> Iterator[list[RecordedTrial]]:
    """Within the block, every host step the bench builds records its ticks (what it was given, what it
    answered) into the list yielded, one :class:`RecordedTrial` per controller (``hil.firmware.pil_batch``)."""
    trials: list[RecordedTrial] = []
    _RECORDINGS.append(trials)
    try:
        yield trials
    finally:
        _RECORDINGS.remove(trials)


@functools.cache
def host_library(kernel_dir: Path | None = None) -> Path:
    """The step as a shared library, built once per process (with the kernel exported to ``kernel_dir``)."""
    return build_library(Path(tempfile.mkdtemp(prefix="pqlf-sil-")), kernel_artifacts=kernel_dir)


def make_controller(
    firmware: str,
    link: Link[Any],
    policy: Policy,
    config: ControllerConfig,
    trace: Trace | None = None,
    model_dir: Path | None = None,
) -> Controller:
    """The Python controller, the C step built here (see ``controller.firmware.make_controller``) or the
    step on the emulated Cortex-M4 or Cortex-M0 (``"qemu-m4"``, ``"qemu-m0"``: CAN or binary serial; the table,
    or the fixed policy with the kernel exported to ``model_dir`` linked in; ``hil.firmware.pil``).

    Raises ``ValueError`` for what the choice cannot run, :class:`LinkError` when it cannot be built or started.
    """
    config = config.for_link(link)  # the sonar floor decided once, for the step on any target
    if firmware == "python":
        return Controller(link, policy, config, trace)
    folder = Path(DEFAULT_MODEL_DIR if model_dir is None else model_dir)
    kernel = None if isinstance(policy, TablePolicy) else (folder if folder.is_dir() else folder.parent).resolve()
    if firmware in PIL_TARGETS:
        if not (isinstance(link, CanLink) or (isinstance(link, SerialLink) and link.format == "binary")):
            raise ValueError(f"--firmware {firmware} runs over --link can or --link serial (the binary protocol)")
        step_uses_kernel(policy)  # the same policies as the host step
        return FirmwareController(link, policy, config, trace, QemuStep(config, kernel_dir=kernel, firmware=firmware))
    try:
        library = host_library(kernel)
    except ExportError as error:
        raise LinkError(f"cannot build the C step: {error}") from error
    controller = make_firmware_controller(firmware, link, policy, config, trace, library)
    if _RECORDINGS and isinstance(controller, FirmwareController):
        recorder = RecordingStep(controller.firmware, bytes(integer_config(config, step_uses_kernel(policy))))
        controller.firmware = recorder
        _RECORDINGS[-1].append(recorder.trial)
    return controller

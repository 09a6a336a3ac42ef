"""``--firmware host`` on the bench: the C step built once per process, then ``controller.firmware``.

The bench builds the step itself (with the kernel of the artefacts folder for the fixed policy), so
``python -m hil --firmware host`` needs no separate build; ``python -m controller --firmware host``
loads the library ``make sil-lib`` built.
"""

from __future__ import annotations

import functools
import tempfile
from pathlib import Path
from typing import Any

from controller.firmware import make_controller as make_firmware_controller
from controller.link import Link
from controller.loop import Controller, ControllerConfig
from controller.policies import DEFAULT_MODEL_DIR, Policy, TablePolicy
from controller.trace import Trace
from export.controller_sil import build_library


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
    """The Python controller, or the C step built here (see ``controller.firmware.make_controller``)."""
    if firmware == "python":
        return Controller(link, policy, config, trace)
    folder = Path(DEFAULT_MODEL_DIR if model_dir is None else model_dir)
    kernel = None if isinstance(policy, TablePolicy) else (folder if folder.is_dir() else folder.parent).resolve()
    return make_firmware_controller(firmware, link, policy, config, trace, host_library(kernel))

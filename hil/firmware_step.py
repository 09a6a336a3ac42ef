"""Software in the loop: the C controller step in place of the Python step, over the same CAN link.

``python -m controller --firmware host ...`` and ``python -m hil --firmware host ...`` use a
:class:`FirmwareController`: the link layer stays Python (python-can receives and sends the raw
frames), and each tick the frames received go to ``pqlf_step`` (``export/c/pqlf_controller.c``,
built for the host by :func:`host_library`), whose STEERING_CMD and CONTROLLER_STATUS frames go out
as they are. The fixed policy runs the exported fixed-point kernel linked into the step; the table
policy the step's own table. The controller's counters are the step's: rejections by reason, stops
by fault flag (``"sonar"``, ``"position"``, ``"heading"``), ticks by mode. The trace has the
decision (mode, class, steering, speed, distance, bearing) but no sensor fields (the step keeps the
sensor state). CAN only: the serial protocol of the step is not written yet.
"""

from __future__ import annotations

import functools
import tempfile
import time
from pathlib import Path
from typing import Any, Final

import can

from controller.errors import LinkError
from controller.link import FaultFlag, Link
from controller.links.can_link import CanLink
from controller.loop import Controller, ControllerConfig
from controller.messages import Mode, SteeringCommand
from controller.policies import DEFAULT_MODEL_DIR, FixedPointPolicy, Policy, TablePolicy
from controller.trace import Trace
from export.controller_sil import FLAG_ERROR, FLAG_EXTENDED, FLAG_REMOTE, FirmwareStep, Frame, build_library

FIRMWARE_CHOICES: Final = ("python", "host")
"""``--firmware``: the Python step (the model) or the C step built for this machine."""
_perf_ns = time.perf_counter_ns
_FAULT_REASONS: Final = ((FaultFlag.SONAR, "sonar"), (FaultFlag.POSITION, "position"), (FaultFlag.HEADING, "heading"))


@functools.cache
def host_library(model_dir: Path | None = None) -> Path:
    """The step as a shared library, built once per process (with the kernel of ``model_dir`` if given)."""
    folder = Path(tempfile.mkdtemp(prefix="pqlf-sil-"))
    return build_library(folder, kernel_artifacts=model_dir)


def kernel_folder(policy: Policy, model_dir: Path) -> Path | None:
    """The artefacts folder whose kernel the step links in for ``policy`` (None: the step's own table).

    Raises ``ValueError`` for a policy the step lacks (only the table and the perceptron's kernel).
    """
    if isinstance(policy, TablePolicy):
        return None
    if isinstance(policy, FixedPointPolicy) and policy.model.n_inputs == 3:
        folder = model_dir if model_dir.is_dir() else model_dir.parent
        return folder.resolve()
    raise ValueError(f"the C step runs the table or the perceptron's fixed-point kernel, not {policy.name!r}")


def make_controller(
    firmware: str,
    link: Link[Any],
    policy: Policy,
    config: ControllerConfig,
    trace: Trace | None = None,
    model_dir: Path | None = None,
) -> Controller:
    """The Python :class:`Controller` (``"python"``) or a :class:`FirmwareController` (``"host"``).

    Raises ``ValueError`` for an unknown choice, a link other than CAN or a policy the step lacks,
    :class:`~controller.errors.ExportError` when the step does not build.
    """
    if firmware == "python":
        return Controller(link, policy, config, trace)
    if firmware != "host":
        raise ValueError(f"--firmware must be one of {', '.join(FIRMWARE_CHOICES)}, got {firmware!r}")
    if not isinstance(link, CanLink):
        raise ValueError(f"--firmware host runs over CAN only (no serial protocol in the step yet), got {link.name}")
    model = kernel_folder(policy, Path(DEFAULT_MODEL_DIR if model_dir is None else model_dir))
    step = FirmwareStep(host_library(model), config, use_kernel=model is not None)
    return FirmwareController(link, policy, config, trace, step)


class FirmwareController(Controller):
    """A :class:`Controller` whose tick is the C step on the link's raw frames (module docstring)."""

    def __init__(
        self, link: CanLink, policy: Policy, config: ControllerConfig, trace: Trace | None, step: FirmwareStep
    ) -> None:
        super().__init__(link, policy, config, trace)
        self.can_link = link
        self.firmware = step

    def tick(self, now_ns: int) -> SteeringCommand:
        """One tick of the C step: receive, step, send the command, then the status. Never raises."""
        started = _perf_ns()
        k = self.tick_count
        out = self.firmware.step(self._receive(), k)
        self.firmware.state.long_loops = self.long_loops
        sent = self._send(out[0])
        self.last_compute_ns = compute_ns = _perf_ns() - started
        if len(out) > 1:
            self._send(out[1])
        command = self._account(k)
        self._finish(k, now_ns, command, sent, compute_ns)
        return command

    def _receive(self) -> list[Frame]:
        link = self.can_link
        link.rx_ticks += 1
        try:
            messages = list(link._receive_raw())  # the raw frames: the step does every check itself
        except LinkError:
            link.rejected["link_error"] += 1
            return []
        return [frame_of(message) for message in messages]

    def _send(self, frame: tuple[int, bytes]) -> bool:
        link = self.can_link
        return link._transmit(lambda: [link._message(frame)])

    def _account(self, k: int) -> SteeringCommand:
        """The step's decision as a command, and its counts in the Controller's counters."""
        decision = self.firmware.decision
        for reason, n in self.firmware.rejected.items():
            self.link.rejected[reason] = n
        mode = Mode(decision.mode)
        reasons = tuple(name for flag, name in _FAULT_REASONS if decision.faults & flag) if mode is Mode.STOP else ()
        self.failsafe.assess(reasons)
        self.last_reason = ",".join(reasons) or mode.name.lower()
        self._policy_class = decision.policy_class
        known = decision.distance_mm >= 0
        self.last_distance_m = decision.distance_mm / 1000 if known else float("nan")
        self._bearing = decision.bearing / 10_000 if known else float("nan")
        return self._command(k, mode, decision.class_id, decision.steering_cdeg, decision.speed_mmps)


def frame_of(message: can.Message) -> Frame:
    """A python-can message as the step's frame."""
    flags = (
        (FLAG_EXTENDED if message.is_extended_id else 0)
        | (FLAG_REMOTE if message.is_remote_frame else 0)
        | (FLAG_ERROR if message.is_error_frame else 0)
    )
    return Frame(message.arbitration_id, bytes(message.data), flags)

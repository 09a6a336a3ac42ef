"""Processor in the loop: the C step on an emulated Cortex-M4 (QEMU mps2-an386) or Cortex-M0 (QEMU
microbit, the nRF51822), in lockstep over its UART.

``python -m hil --firmware qemu-m4 --link serial|can`` (``qemu-m0``: the M0) builds the bare-metal image
(``export.controller_sil.build_pil_image``: the step, the serial protocol,
``export/c/harness/pqlf_controller_pil.c`` and the board's UART driver; for ``--policy fixed`` also the
kernel exported to ``--model``), starts ``qemu-system-arm -M mps2-an386 -icount shift=0 -serial stdio``
(``-M microbit``) and, each tick, sends the bytes the controller's serial link read
(:func:`serial_tick_message`) or the frames its CAN link received (:func:`can_tick_message`, each frame's
length carried) and waits for the image's frames and decision (the message format is in the image's
source). One tick is one UART round trip; ``hil.firmware.pil_batch`` replays recorded trials without.
Instruction counting (``-icount``) makes the emulation deterministic. QEMU missing, an image that does not build
or does not answer within :data:`ANSWER_TIMEOUT_S`: :class:`~controller.errors.LinkError`, with the
reason. The image keeps no rejection counts for the bench (the frames it sends do).
"""

from __future__ import annotations

import functools
import os
import select
import subprocess
import tempfile
import weakref
from collections.abc import Sequence
from pathlib import Path
from typing import Final

from controller.errors import ExportError, LinkError
from controller.firmware import Decision, Frame, integer_config
from controller.loop import ControllerConfig
from export.arm import PIL_MACHINES
from export.controller_sil import build_pil_image
from export.host_c import tool

ANSWER_TIMEOUT_S: Final = 10.0
_DECISION_BYTES: Final = 20
PIL_TARGETS: Final = {"qemu-m4": "cortex-m4", "qemu-m0": "cortex-m0"}
"""``--firmware`` choice → the CPU whose image runs on its QEMU board (``export.arm.PIL_MACHINES``)."""
_NAMES: Final = {"cortex-m4": "Cortex-M4", "cortex-m0": "Cortex-M0"}


@functools.cache
def pil_image(kernel_dir: Path | None = None, cpu: str = "cortex-m4") -> Path:
    """The image for ``cpu`` (with the kernel exported to ``kernel_dir``), built once per process;
    raises :class:`LinkError` when the ARM toolchain fails."""
    try:
        return build_pil_image(Path(tempfile.mkdtemp(prefix="pqlf-pil-")), kernel_artifacts=kernel_dir, cpu=cpu)
    except ExportError as error:
        raise LinkError(f"cannot build the {_NAMES[cpu]} image: {error}") from error


def serial_tick_message(data: bytes) -> bytes:
    """A serial tick for the image: ``'T'``, the length (u16 LE), the bytes read."""
    return b"T" + len(data).to_bytes(2, "little") + data


def can_tick_message(frames: Sequence[Frame]) -> bytes:
    """A CAN tick for the image: ``'F'``, the count (u16 LE), then each frame's id (u32 LE), flags, length
    and data, byte for byte as received (the length carried: a CAN FD frame's 64 bytes fit)."""
    parts = [b"F", len(frames).to_bytes(2, "little")]
    for frame in frames:
        if len(frame.data) > 255:
            raise LinkError(f"a CAN frame of {len(frame.data)} bytes: the PIL framing carries at most 255")
        parts += [frame.arbitration_id.to_bytes(4, "little"), bytes((frame.flags, len(frame.data))), frame.data]
    return b"".join(parts)


def _stop(process: subprocess.Popen[bytes]) -> None:
    if process.poll() is None:
        process.kill()
    process.wait(timeout=5)
    for stream in (process.stdin, process.stdout, process.stderr):
        if stream is not None:
            stream.close()


class QemuStep:
    """The step inside QEMU: one emulated controller, fed one tick per call over its UART (CAN or serial)."""

    def __init__(
        self,
        config: ControllerConfig,
        image: Path | None = None,
        kernel_dir: Path | None = None,
        firmware: str = "qemu-m4",
    ) -> None:
        """The step on ``image`` (default: built here for ``firmware``'s CPU, with the kernel exported
        to ``kernel_dir`` when given, which then decides: the fixed policy) on ``firmware``'s board."""
        if firmware not in PIL_TARGETS:
            raise ValueError(f"no PIL target {firmware!r}: one of {', '.join(PIL_TARGETS)}")
        cpu = PIL_TARGETS[firmware]
        try:
            qemu = tool("qemu-system-arm")
        except ExportError as error:
            raise LinkError(str(error)) from error
        image = image or pil_image(kernel_dir, cpu)
        command = [qemu, "-M", PIL_MACHINES[cpu], "-display", "none", "-monitor", "none", "-semihosting",
                   "-icount", "shift=0", "-serial", "stdio", "-kernel", str(image)]  # fmt: skip
        self.process = subprocess.Popen(command, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        self._finalizer = weakref.finalize(self, _stop, self.process)
        self.decision = Decision()
        self._send(b"C" + bytes(integer_config(config, use_kernel=kernel_dir is not None)))

    def _send(self, data: bytes) -> None:
        stdin = self.process.stdin
        assert stdin is not None
        try:
            stdin.write(data)
            stdin.flush()
        except OSError as error:
            raise LinkError(f"the QEMU image stopped listening: {error}") from error

    def _read(self, count: int) -> bytes:
        stdout = self.process.stdout
        assert stdout is not None
        data = b""
        while len(data) < count:
            ready, _, _ = select.select([stdout], [], [], ANSWER_TIMEOUT_S)
            piece = os.read(stdout.fileno(), count - len(data)) if ready else b""
            if not piece:
                raise LinkError(f"the QEMU image did not answer within {ANSWER_TIMEOUT_S} s")
            data += piece
        return data

    def _decision(self) -> None:
        raw = self._read(_DECISION_BYTES)
        d = self.decision
        d.steering_cdeg, d.speed_mmps, d.distance_mm, d.bearing = (
            int.from_bytes(raw[i : i + 4], "little", signed=True) for i in range(0, 16, 4)
        )
        d.mode, d.class_id, d.faults = raw[16], raw[17], raw[19]
        d.policy_class = int.from_bytes(raw[18:19], "little", signed=True)

    def _answer(self, kind: bytes) -> int:
        """The answer's count field, after its kind; :class:`LinkError` for an error or a stray byte."""
        head = self._read(2)
        if head[:1] == b"E":
            raise LinkError(f"the QEMU image's buffer cannot hold this tick ({head!r})")
        if head[:1] != kind:
            raise LinkError(f"the QEMU image answered {head!r}")
        return head[1]

    def step_serial(self, data: bytes, tick: int) -> bytes:
        """One tick (``tick`` is the image's own count of ticks); its frames out."""
        self._send(serial_tick_message(data))
        out = self._read(self._answer(b"R"))
        self._decision()
        return out

    def step(self, frames: Sequence[Frame], tick: int) -> list[tuple[int, bytes]]:
        """One CAN tick: ``frames`` in; the STEERING_CMD (and the status when due) out as (id, data)."""
        self._send(can_tick_message(frames))
        out = []
        for _ in range(self._answer(b"S")):
            head = self._read(5)
            out.append((int.from_bytes(head[:4], "little"), self._read(head[4])))
        self._decision()
        return out

    @property
    def rejected(self) -> dict[str, int]:
        return {}

    def set_long_loops(self, count: int) -> None:
        """Lockstep has no long loops; the image is not told."""

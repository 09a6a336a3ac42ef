"""PIL in batches: recorded trials replayed on the emulated MCU, one QEMU boot for many trials.

A lockstep PIL trial (``hil.firmware.pil``) pays one UART round trip per tick, one byte per pass of
QEMU's I/O loop. A batch does not wait: the C step's inputs of whole trials, recorded on the host step
(SIL) in closed loop with the plant, are written into one file; the image built with the semihosting
link (``export/c/harness/pil_link_semihost.c``, the same ``pqlf_controller_pil.c`` main) reads it a KiB
per call, re-initialises its ``pqlf_state`` at each trial's ``'C'`` and writes every tick's answer (its
frames and decision). Each answer is compared with the host step's, byte for byte.

Why this is PIL of the closed loop: the plant and the bench are deterministic functions of the commands.
If at every tick the target's frames equal the host step's on the host step's inputs, and the host
step's commands equal the model's, then the target driving the plant would have seen exactly those
inputs and sent exactly those commands, tick for tick (induction on the tick). A differing tick is
counted where it first differs and after.

The image reads no clock, so its answers do not depend on QEMU's timing; ``-icount`` is kept anyway, as
in lockstep, so the emulation is deterministic in every respect.
"""

from __future__ import annotations

import functools
import struct
import subprocess
import tempfile
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Final

from controller.errors import ExportError, LinkError
from controller.firmware import Decision, Frame, Step
from export.arm import PIL_MACHINES
from export.controller_sil import build_pil_image
from export.host_c import tool
from hil.firmware.pil import PIL_TARGETS, can_tick_message, serial_tick_message

BATCH_TIMEOUT_S: Final = 1800.0
_DECISION: Final = struct.Struct("<iiiiBBbB")


def decision_bytes(d: Decision) -> bytes:
    """The decision as the image sends it (``put_decision``)."""
    fields = (d.steering_cdeg, d.speed_mmps, d.distance_mm, d.bearing, d.mode, d.class_id, d.policy_class, d.faults)
    return _DECISION.pack(*fields)


def serial_answer(out: bytes, d: Decision) -> bytes:
    """A serial tick's answer: ``'R'``, the length, the frames, the decision."""
    return b"R" + bytes((len(out),)) + out + decision_bytes(d)


def can_answer(out: Sequence[tuple[int, bytes]], d: Decision) -> bytes:
    """A CAN tick's answer: ``'S'``, the count, each frame's id (u32 LE), length and data, the decision."""
    frames = b"".join(i.to_bytes(4, "little") + bytes((len(data),)) + data for i, data in out)
    return b"S" + bytes((len(out),)) + frames + decision_bytes(d)


@dataclass
class RecordedTrial:
    """One trial of the C step: its configuration (``pqlf_config`` bytes), each tick's message to the image
    and the answer the host step gave."""

    config: bytes
    ticks: list[bytes] = field(default_factory=list)
    answers: list[bytes] = field(default_factory=list)


class RecordingStep:
    """A :class:`~controller.firmware.Step` that passes every tick to ``inner`` and records it (the bench's
    host step, ``hil.firmware.step.recording``)."""

    def __init__(self, inner: Step, config: bytes) -> None:
        self.inner = inner
        self.trial = RecordedTrial(config)
        self.decision = inner.decision  # the same object: the inner step writes it every tick

    @property
    def rejected(self) -> dict[str, int]:
        return self.inner.rejected

    def step(self, frames: Sequence[Frame], tick: int) -> list[tuple[int, bytes]]:
        out = self.inner.step(frames, tick)
        self.trial.ticks.append(can_tick_message(frames))
        self.trial.answers.append(can_answer(out, self.inner.decision))
        return out

    def step_serial(self, data: bytes, tick: int) -> bytes:
        out = self.inner.step_serial(data, tick)
        self.trial.ticks.append(serial_tick_message(data))
        self.trial.answers.append(serial_answer(out, self.inner.decision))
        return out

    def set_long_loops(self, count: int) -> None:
        if count:
            raise LinkError("a recorded trial has long loops: the image is not told of them")
        self.inner.set_long_loops(count)


def split_answers(stream: bytes) -> list[bytes]:
    """The image's output cut into one answer per tick; :class:`LinkError` for an error or a torn answer."""
    answers, at = [], 0
    while at < len(stream):
        kind = stream[at : at + 1]
        if kind == b"E" or len(stream) < at + 2:
            raise LinkError(f"the image could not step a tick (answer {stream[at : at + 2]!r})")
        count, end = stream[at + 1], at + 2
        if kind == b"R":
            end += count
        elif kind == b"S":
            for _ in range(count):
                end += 5 + (stream[end + 4] if end + 4 < len(stream) else 0)
        else:
            raise LinkError(f"the image answered {kind!r} at byte {at}")
        end += _DECISION.size
        if end > len(stream):
            raise LinkError("the image's answers end inside one")
        answers.append(stream[at:end])
        at = end
    return answers


@functools.cache
def batch_image(kernel_dir: Path | None, cpu: str) -> Path:
    """The semihosting image for ``cpu`` (with the kernel of ``kernel_dir``), built once per process."""
    try:
        folder = Path(tempfile.mkdtemp(prefix="pqlf-pil-batch-"))
        return build_pil_image(folder, kernel_artifacts=kernel_dir, cpu=cpu, link="semihosting")
    except ExportError as error:
        raise LinkError(f"cannot build the {cpu} batch image: {error}") from error


def run_batch(trials: Sequence[RecordedTrial], firmware: str, kernel_dir: Path | None = None) -> list[list[bytes]]:
    """Every trial's ticks through one boot of ``firmware``'s image (``qemu-m4``, ``qemu-m0``); each tick's
    answer, per trial. Raises :class:`LinkError` when QEMU is missing, fails or answers short."""
    cpu = PIL_TARGETS[firmware]
    image = batch_image(kernel_dir, cpu)
    try:
        qemu = tool("qemu-system-arm")
    except ExportError as error:
        raise LinkError(str(error)) from error
    with tempfile.TemporaryDirectory(prefix="pqlf-pil-run-") as folder:
        work = Path(folder)
        with (work / "pil_in.bin").open("wb") as f:
            for trial in trials:
                f.write(b"C" + trial.config)
                f.writelines(trial.ticks)
            f.write(b"Q")
        command = [qemu, "-M", PIL_MACHINES[cpu], "-display", "none", "-monitor", "none", "-semihosting",
                   "-icount", "shift=0", "-serial", "null", "-kernel", str(image)]  # fmt: skip
        try:
            done = subprocess.run(command, cwd=work, capture_output=True, timeout=BATCH_TIMEOUT_S, check=False)
        except subprocess.TimeoutExpired as error:
            raise LinkError(f"the {firmware} batch did not finish within {BATCH_TIMEOUT_S} s") from error
        if done.returncode != 0:
            raise LinkError(f"the {firmware} batch failed ({done.returncode}): {done.stdout[-300:]!r}")
        answers = split_answers((work / "pil_out.bin").read_bytes())
    out, at = [], 0
    for trial in trials:
        out.append(answers[at : at + len(trial.ticks)])
        at += len(trial.ticks)
    if at != len(answers):
        raise LinkError(f"the {firmware} batch answered {len(answers)} ticks, not {at}")
    return out


def differing_ticks(trial: RecordedTrial, answers: Sequence[bytes]) -> list[int]:
    """The ticks whose answer on the target differs from the host step's (a missing answer differs)."""
    differ = [k for k, (want, got) in enumerate(zip(trial.answers, answers, strict=False)) if want != got]
    return differ + list(range(min(len(answers), len(trial.answers)), max(len(answers), len(trial.answers))))


def run_parallel(
    trials: Sequence[RecordedTrial], firmware: str, kernel_dir: Path | None = None, instances: int = 2
) -> list[list[bytes]]:
    """:func:`run_batch` over ``instances`` QEMU processes at once, the trials dealt out in contiguous parts."""
    instances = max(1, min(instances, len(trials)))
    size = -(-len(trials) // instances)
    parts = [trials[i : i + size] for i in range(0, len(trials), size)]
    batch_image(kernel_dir, PIL_TARGETS[firmware])  # built once, before the threads
    with ThreadPoolExecutor(len(parts)) as pool:
        results = list(pool.map(lambda part: run_batch(part, firmware, kernel_dir), parts))
    return [answers for part in results for answers in part]

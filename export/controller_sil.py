"""The C controller step on the host (software in the loop): built as a shared library, driven through ctypes.

:func:`build_library` writes the step's sources (``export.controller_codegen``) and compiles them
with the project's strict host flags (``export.host_c``), optionally under ASan/UBSan or with the
fixed-point kernel. :class:`FirmwareStep` is one ``pqlf_state``: CAN frames in, frames out, the
rejection counts by the Python link's reason names. :func:`integer_config` is the one conversion
of a :class:`~controller.loop.ControllerConfig` into the step's integer units.
"""

from __future__ import annotations

import ctypes
from collections.abc import Sequence
from pathlib import Path
from typing import Final, NamedTuple

from controller import goal
from controller.loop import ControllerConfig
from export.controller_codegen import copy_kernel, threshold_cm, write_controller_sources
from export.host_c import compile_host

LIBRARY: Final = "libpqlf_controller.so"
REJECT_REASONS: Final = (
    "error_frame",
    "remote",
    "unknown_id",
    "dlc",
    "checksum",
    "unexpected_type",
    "range",
    "alive_repeat",
    "alive_backwards",
    "alive_late",
)
"""``enum pqlf_reject`` in order: the names ``Link.rejected`` counts them under."""
FLAG_EXTENDED, FLAG_REMOTE, FLAG_ERROR = 0x01, 0x02, 0x04

_I32, _I64, _U8, _U16, _U32, _I8 = (
    ctypes.c_int32,
    ctypes.c_int64,
    ctypes.c_uint8,
    ctypes.c_uint16,
    ctypes.c_uint32,
    ctypes.c_int8,
)


class Frame(NamedTuple):
    """One classic CAN frame as the step sees it."""

    arbitration_id: int
    data: bytes
    flags: int = 0


class CanFrame(ctypes.Structure):
    _fields_ = [("id", _U32), ("flags", _U8), ("dlc", _U8), ("data", _U8 * 8)]


class Config(ctypes.Structure):
    _fields_ = [
        ("goal_mm", _I32 * 2),
        ("arrival_mm", _I32),
        ("threshold_cm", _I32),
        ("stale_ticks", _I32),
        ("min_range_cm", _I32),
        ("max_range_cm", _I32),
        ("workspace_mm", _I32 * 4),
        ("jump_step_mm", _I32),
        ("jump_margin_mm", _I32),
        ("forward_mmps", _I32),
        ("avoid_mmps", _I32),
        ("turn_mmps", _I32),
        ("step_cdeg", _I32),
        ("status_every", _I32),
        ("require_position", _U8),
        ("require_heading", _U8),
        ("arbitrate", _U8),
        ("use_kernel", _U8),
    ]


class _Counter(ctypes.Structure):
    _fields_ = [
        ("due", _I64),
        ("base_at", _I64),
        ("last", _I32),
        ("base", _I32),
        ("run", _I32),
        ("base_backwards", _U8),
        ("present", _U8),
    ]


class State(ctypes.Structure):
    _fields_ = [
        ("config", Config),
        ("alive", _Counter * 3),
        ("rx_ticks", _I64),
        ("range_tick", _I64 * 3),
        ("position_tick", _I64),
        ("good_tick", _I64),
        ("heading_tick", _I64),
        ("position_mm", _I32 * 2),
        ("good_mm", _I32 * 2),
        ("heading", _I32),
        ("previous_cdeg", _I32),
        ("rejected", _U32 * len(REJECT_REASONS)),
        ("rejected_total", _U32),
        ("status_rejected", _U32),
        ("long_loops", _U32),
        ("status_long_loops", _U32),
        ("stop_ticks", _U32),
        ("range_cm", _U16 * 3),
        ("range_ok", _U8 * 3),
        ("position_known", _U8),
        ("position_ok", _U8),
        ("has_good", _U8),
        ("heading_ok", _U8),
        ("arrived", _U8),
    ]


class Decision(ctypes.Structure):
    _fields_ = [
        ("steering_cdeg", _I32),
        ("speed_mmps", _I32),
        ("distance_mm", _I32),
        ("bearing", _I32),
        ("mode", _U8),
        ("class_id", _U8),
        ("policy_class", _I8),
        ("faults", _U8),
    ]


def integer_config(config: ControllerConfig, use_kernel: bool = False) -> Config:
    """``config`` in the step's integer units, converted as the Python model converts it."""
    execution = config.execution()
    limits = config.sensor_limits()
    step = execution.step_cdeg
    n0, e0 = goal.position_mm(config.workspace_ne_m[0], config.workspace_ne_m[2])
    n1, e1 = goal.position_mm(config.workspace_ne_m[1], config.workspace_ne_m[3])
    out = Config()
    out.goal_mm[:] = goal.position_mm(*config.goal_ne)
    out.arrival_mm = goal.to_units(config.arrival_radius_m, goal.MM_PER_M)
    out.threshold_cm = threshold_cm(config.threshold_cm)
    out.stale_ticks, out.min_range_cm, out.max_range_cm = config.stale_ticks, config.min_range_cm, config.max_range_cm
    out.workspace_mm[:] = (n0, n1, e0, e1)
    out.jump_step_mm = goal.to_units(limits.max_speed_mps * limits.period_s, goal.MM_PER_M)
    out.jump_margin_mm = goal.to_units(limits.position_jump_margin_m, goal.MM_PER_M)
    out.forward_mmps, out.avoid_mmps, out.turn_mmps = execution.speeds_mmps
    out.step_cdeg = -1 if step is None else step
    out.status_every = config.status_every_ticks
    out.require_position, out.require_heading = config.require_position, config.require_heading
    out.arbitrate, out.use_kernel = config.arbitrate, use_kernel
    return out


def build_library(out: Path, *, sanitize: bool = False, kernel_artifacts: Path | None = None) -> Path:
    """The step's sources into ``out`` and ``out/libpqlf_controller.so`` built from them.

    With ``kernel_artifacts`` (an export folder) the exported fixed-point kernel is linked in
    (``PQLF_CONTROLLER_KERNEL``). Raises :class:`~controller.errors.ExportError` when gcc fails.
    """
    sources = write_controller_sources(out)
    c_files = [path for path in sources if path.suffix == ".c"]
    if kernel_artifacts is not None:
        c_files = [*(path for path in c_files if path.name != "pqlf_controller.c"), *copy_kernel(kernel_artifacts, out)]
    return compile_host(c_files, out / LIBRARY, include=[out], sanitize=sanitize, shared=True)


class FirmwareStep:
    """One C controller (``pqlf_state``) loaded from a built library."""

    def __init__(self, library: Path, config: ControllerConfig, use_kernel: bool = False) -> None:
        self._lib = lib = ctypes.CDLL(str(library))
        lib.pqlf_step.restype = _U8
        lib.pqlf_step.argtypes = [
            ctypes.POINTER(State),
            ctypes.POINTER(CanFrame),
            _U32,
            _I64,
            ctypes.POINTER(CanFrame),
            ctypes.POINTER(Decision),
        ]
        self.state = State()
        self.decision = Decision()
        self._config = integer_config(config, use_kernel)
        lib.pqlf_init(ctypes.byref(self.state), ctypes.byref(self._config))
        self._out = (CanFrame * 2)()
        self._in = (CanFrame * 64)()

    def step(self, frames: Sequence[Frame], tick: int) -> list[tuple[int, bytes]]:
        """One tick: ``frames`` in; the STEERING_CMD (and the status when due) out as (id, data)."""
        if len(frames) > len(self._in):
            self._in = (CanFrame * len(frames))()
        for slot, frame in zip(self._in, frames, strict=False):
            data = frame.data[:8]
            slot.id, slot.flags, slot.dlc = frame.arbitration_id, frame.flags, min(len(frame.data), 255)
            ctypes.memmove(slot.data, data, len(data))
        count = self._lib.pqlf_step(
            ctypes.byref(self.state), self._in, len(frames), tick, self._out, ctypes.byref(self.decision)
        )
        return [(self._out[i].id, bytes(self._out[i].data)) for i in range(count)]

    @property
    def rejected(self) -> dict[str, int]:
        """Frames rejected so far, by reason (only the reasons that occurred)."""
        return {name: int(n) for name, n in zip(REJECT_REASONS, self.state.rejected, strict=True) if n}

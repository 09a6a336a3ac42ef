"""The C controller step (``export/c/src/pqlf_controller.c``) driven through ctypes: software in the loop.

:class:`FirmwareStep` is one ``pqlf_state`` in a shared library built by ``python -m
export.controller_sil`` (``make sil-lib``): CAN frames (or serial bytes) in, frames out, the
rejection counts by the Python link's reason names. :func:`integer_config` is the one conversion of a
:class:`~controller.loop.ControllerConfig` into the step's integer units.
:class:`FirmwareController` is a :class:`~controller.loop.Controller` whose tick is the C step on a
CAN link's raw frames, or on the bytes a binary serial link read (``--firmware host``): the link
layer stays Python, the step's frames go out as they are. Its counters are the step's: rejections
by reason, stops by fault flag (``"sonar"``, ``"position"``, ``"heading"``), ticks by mode; its trace
has the decision but no sensor fields (the step keeps the sensor state). Not MAVLink, not MaxBotix
ASCII: the step has neither.
"""

from __future__ import annotations

import ctypes
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any, Final, NamedTuple, Protocol

import can

from controller import goal
from controller.codecs import serial_codec
from controller.errors import LinkError
from controller.fixed_point import FixedPointModel
from controller.link import FaultFlag, Link
from controller.links.can_link import CanLink
from controller.links.serial_link import MAIN, Chunk, SerialLink
from controller.loop import Controller, ControllerConfig
from controller.messages import Mode, SteeringCommand
from controller.policies import FixedPointPolicy, Policy, TablePolicy
from controller.security import KEY_BYTES, Key
from controller.trace import Trace

FIRMWARE_CHOICES: Final = ("python", "host")
"""``--firmware``: the Python step (the model) or the C step built for this machine."""
DEFAULT_LIBRARY: Final = Path("build/firmware/sil") / "libpqlf_controller.so"
_perf_ns = time.perf_counter_ns
_FAULT_REASONS: Final = ((FaultFlag.SONAR, "sonar"), (FaultFlag.POSITION, "position"), (FaultFlag.HEADING, "heading"))
"""The fault bits of a STOP as the failsafe's reasons."""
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
    "garbage",
    "truncated",
    "length",
    "unknown_type",
    "field",
    "seq_repeat",
    "seq_backwards",
    "seq_late",
    "unauthenticated",
    "mac",
)
"""``enum pqlf_reject`` in order: the names ``Link.rejected`` counts them under."""
FLAG_EXTENDED, FLAG_REMOTE, FLAG_ERROR, FLAG_FD = 0x01, 0x02, 0x04, 0x08
CAN_FD_BYTES: Final = 16
"""``PQLF_CAN_FD_BYTES``: a frame's data buffer (a secured frame is CAN FD, 16 bytes; a plain one 8)."""
SECURED_SERIAL_EXTRA: Final = 3 + 8
"""A secured serial payload is the plain one, FV bits 8..31 (3 bytes) and CMAC_8 (docs/SECURITY.md)."""
SERIAL_MAX_FRAME: Final = (
    serial_codec.HEADER_LEN
    + max(serial_codec.PAYLOAD_LEN[serial_codec.FrameType.SONAR], serial_codec.PAYLOAD_LEN[serial_codec.FrameType.POSE])
    + SECURED_SERIAL_EXTRA
    + serial_codec.CRC_LEN
    + 1
)
"""``PQLF_SERIAL_SEC_MAX_FRAME``: the held partial frame's buffer (a secured link's frames are the longest)."""
_SERIAL_OUT: Final = 2 * (
    serial_codec.HEADER_LEN
    + serial_codec.PAYLOAD_LEN[serial_codec.FrameType.COMMAND]
    + SECURED_SERIAL_EXTRA
    + serial_codec.CRC_LEN
)
"""``PQLF_SERIAL_SEC_OUT_BYTES``: a step's frames out, secured or not."""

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
    _fields_ = [("id", _U32), ("flags", _U8), ("dlc", _U8), ("data", _U8 * CAN_FD_BYTES)]


class Config(ctypes.Structure):
    _fields_ = [
        ("goal_mm", _I32 * 2),
        ("arrival_mm", _I32),
        ("threshold_cm", _I32),
        ("stale_ticks", _I32),
        ("min_range_cm", _I32),
        ("max_range_cm", _I32),
        ("sonar_floor_cm", _I32),
        ("workspace_mm", _I32 * 4),
        ("jump_step_mm", _I32),
        ("jump_margin_mm", _I32),
        ("forward_mmps", _I32),
        ("avoid_mmps", _I32),
        ("turn_mmps", _I32),
        ("step_cdeg", _I32),
        ("centring_cdeg_per_cm", _I32),
        ("centring_range_cm", _I32),
        ("centring_max_cdeg", _I32),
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
        ("last", _U32),
        ("base", _I32),
        ("run", _I32),
        ("base_backwards", _U8),
        ("present", _U8),
    ]


class CmacContext(ctypes.Structure):
    """``pqlf_cmac_ctx``: the expanded key (it holds the key: never printed, never stored)."""

    _fields_ = [("round_keys", _U32 * 44), ("k1", _U8 * 16), ("k2", _U8 * 16)]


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
        ("accepted", _U32),
        ("range_cm", _U16 * 3),
        ("range_ok", _U8 * 3),
        ("position_known", _U8),
        ("position_ok", _U8),
        ("has_good", _U8),
        ("heading_ok", _U8),
        ("arrived", _U8),
        ("keyed", _U8),
        ("seq", _Counter * 2),
        ("held", _U8 * SERIAL_MAX_FRAME),
        ("n_held", _U8),
        ("tx_fv", _U32),
        ("mac", CmacContext),
    ]


class Freshness(ctypes.Structure):
    """``pqlf_freshness``: the next FV the step sends and, per received frame, the last FV accepted."""

    _fields_ = [
        ("tx_next", _U32),
        ("can_rx", _U32 * 3),
        ("can_rx_accepted", _U8 * 3),
        ("serial_rx", _U32 * 2),
        ("serial_rx_accepted", _U8 * 2),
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
    """``config`` in the step's integer units, converted as the Python model converts it (a sonar floor of
    None, the link's, is 0 here: resolve it first with :meth:`ControllerConfig.for_link`)."""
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
    out.sonar_floor_cm = limits.sonar_floor_cm
    out.workspace_mm[:] = (n0, n1, e0, e1)
    out.jump_step_mm = goal.to_units(limits.max_speed_mps * limits.period_s, goal.MM_PER_M)
    out.jump_margin_mm = goal.to_units(limits.position_jump_margin_m, goal.MM_PER_M)
    out.forward_mmps, out.avoid_mmps, out.turn_mmps = execution.speeds_mmps
    out.step_cdeg = -1 if step is None else step
    out.centring_cdeg_per_cm, out.centring_range_cm = execution.centring_cdeg_per_cm, execution.centring_range_cm
    out.centring_max_cdeg = execution.centring_max_cdeg
    out.status_every = config.status_every_ticks
    out.require_position, out.require_heading = config.require_position, config.require_heading
    out.arbitrate, out.use_kernel = config.arbitrate, use_kernel
    return out


def threshold_cm(threshold: float) -> int:
    """The integer threshold of a float one: for whole-cm ranges, ``r < t`` exactly when ``r < ceil(t)``."""
    whole = int(threshold)
    return whole if whole == threshold else whole + 1


def make_controller(
    firmware: str,
    link: Link[Any],
    policy: Policy,
    config: ControllerConfig,
    trace: Trace | None = None,
    library: Path = DEFAULT_LIBRARY,
) -> Controller:
    """The Python :class:`Controller` (``"python"``) or a :class:`FirmwareController` (``"host"``) on ``library``.

    Raises ``ValueError`` for an unknown choice, a link other than CAN, a policy the step lacks (only
    the table and a fixed-point kernel: the perceptron's or the PQLF Q-network's), a library that is
    missing or was built without the kernel of the fixed policy's model (its model.json sha256).
    """
    config = config.for_link(link)
    if firmware == "python":
        return Controller(link, policy, config, trace)
    if firmware != "host":
        raise ValueError(f"--firmware must be one of {', '.join(FIRMWARE_CHOICES)}, got {firmware!r}")
    if not (isinstance(link, CanLink) or (isinstance(link, SerialLink) and link.format == "binary")):
        what = "MaxBotix ASCII" if isinstance(link, SerialLink) else link.name
        raise ValueError(f"--firmware host runs over CAN or binary serial frames, not {what}")
    use_kernel = step_uses_kernel(policy)
    if not Path(library).is_file():
        raise ValueError(f"no C step at {library}: build it with `make sil-lib` (python -m export.controller_sil)")
    step = FirmwareStep(Path(library), config, use_kernel)
    if use_kernel and not step.has_kernel:
        raise ValueError(f"{library} was built without the kernel: `make sil-lib` builds it with build/artifacts")
    if use_kernel and isinstance(policy, FixedPointPolicy) and step.kernel_model != policy.model.model_sha256:
        raise ValueError(
            f"{library} runs the kernel of model {step.kernel_model[:12] or '?'}, the fixed policy is model "
            f"{policy.model.model_sha256[:12] or '?'}: rebuild it with `python -m export.controller_sil --kernel DIR`"
        )
    return FirmwareController(link, policy, config, trace, step)


def runs_in_step(model: FixedPointModel) -> bool:
    """Whether the C step can call ``model``: the perceptron's three ranges or the PQLF Q-network's five inputs."""
    return model.classifies_ranges or model.has_goal_inputs


def step_uses_kernel(policy: Policy) -> bool:
    """False for the table, True for a fixed-point kernel the step can call; ``ValueError`` for anything else."""
    if isinstance(policy, TablePolicy):
        return False
    if isinstance(policy, FixedPointPolicy) and runs_in_step(policy.model):
        return True
    raise ValueError(f"the C step runs the table or a fixed-point kernel (perceptron, PQLF), not {policy.name!r}")


class Step(Protocol):
    """What :class:`FirmwareController` drives: the C step here (:class:`FirmwareStep`) or on a target."""

    decision: Decision

    @property
    def rejected(self) -> dict[str, int]: ...

    def step(self, frames: Sequence[Frame], tick: int) -> list[tuple[int, bytes]]: ...

    def step_serial(self, data: bytes, tick: int) -> bytes: ...

    def set_long_loops(self, count: int) -> None: ...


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
        lib.pqlf_kernel_model.restype = ctypes.c_char_p
        lib.pqlf_set_goal.restype = ctypes.c_bool
        lib.pqlf_init(ctypes.byref(self.state), ctypes.byref(self._config))
        self._out = (CanFrame * 2)()
        self._serial_out = (_U8 * _SERIAL_OUT)()
        lib.pqlf_step_serial.restype = _U32
        lib.pqlf_step_serial.argtypes = [
            ctypes.POINTER(State),
            ctypes.c_char_p,
            _U32,
            _I64,
            ctypes.POINTER(_U8),
            _U32,
            ctypes.POINTER(Decision),
        ]
        self._in = (CanFrame * 64)()

    def step(self, frames: Sequence[Frame], tick: int) -> list[tuple[int, bytes]]:
        """One tick: ``frames`` in; the STEERING_CMD (and the status when due) out as (id, data)."""
        if len(frames) > len(self._in):
            self._in = (CanFrame * len(frames))()
        for slot, frame in zip(self._in, frames, strict=False):
            data = frame.data[:CAN_FD_BYTES]
            slot.id, slot.flags, slot.dlc = frame.arbitration_id, frame.flags, min(len(frame.data), 255)
            ctypes.memmove(slot.data, data, len(data))
        count = self._lib.pqlf_step(
            ctypes.byref(self.state), self._in, len(frames), tick, self._out, ctypes.byref(self.decision)
        )
        return [(self._out[i].id, bytes(self._out[i].data[: self._out[i].dlc])) for i in range(count)]

    def step_serial(self, data: bytes, tick: int) -> bytes:
        """One tick over the binary serial protocol: ``data`` read since the last tick in, frames out."""
        count = self._lib.pqlf_step_serial(
            ctypes.byref(self.state), data, len(data), tick, self._serial_out, _SERIAL_OUT, ctypes.byref(self.decision)
        )
        return bytes(self._serial_out[:count])

    def set_long_loops(self, count: int) -> None:
        """The loop's long-loop count, reported in the step's next status frame."""
        self.state.long_loops = min(count, 0xFFFFFFFF)

    def set_key(self, key: Key) -> None:
        """Secure the step (``pqlf_set_key``): only authenticated frames in and out from the next tick."""
        material = (_U8 * KEY_BYTES).from_buffer_copy(key.material())
        self._lib.pqlf_set_key(ctypes.byref(self.state), material)
        ctypes.memset(material, 0, KEY_BYTES)

    def clear_key(self) -> None:
        """Back to the plain frames (``pqlf_clear_key``): the expanded key wiped."""
        self._lib.pqlf_clear_key(ctypes.byref(self.state))

    def get_freshness(self) -> Freshness:
        """``pqlf_get_freshness``: what to store to survive a reboot."""
        out = Freshness()
        self._lib.pqlf_get_freshness(ctypes.byref(self.state), ctypes.byref(out))
        return out

    def set_freshness(self, freshness: Freshness) -> None:
        """``pqlf_set_freshness``: restore stored values (after :meth:`set_key`, before the first tick)."""
        self._lib.pqlf_set_freshness(ctypes.byref(self.state), ctypes.byref(freshness))

    def set_goal(self, north_mm: int, east_mm: int) -> bool:
        """``pqlf_set_goal``: False when a coordinate was clamped to the position limit."""
        return bool(self._lib.pqlf_set_goal(ctypes.byref(self.state), _I32(north_mm), _I32(east_mm)))

    @property
    def has_kernel(self) -> bool:
        """Whether the library was built with the fixed-point kernel."""
        return bool(self._lib.pqlf_kernel_linked())

    @property
    def kernel_model(self) -> str:
        """The sha256 of the model.json the linked kernel was exported from ("" without a kernel)."""
        return (self._lib.pqlf_kernel_model() or b"").decode("ascii")

    @property
    def rejected(self) -> dict[str, int]:
        """Frames rejected so far, by reason (only the reasons that occurred)."""
        return {name: int(n) for name, n in zip(REJECT_REASONS, self.state.rejected, strict=True) if n}

    @property
    def accepted(self) -> int:
        """Frames taken so far (``pqlf_state.accepted``): every check passed, the reading used."""
        return int(self.state.accepted)


class FirmwareController(Controller):
    """A :class:`Controller` whose tick is the C step on the link's raw frames (module docstring)."""

    def __init__(
        self,
        link: CanLink | SerialLink,
        policy: Policy,
        config: ControllerConfig,
        trace: Trace | None,
        step: Step,
    ) -> None:
        super().__init__(link, policy, config, trace)
        self.wire = link
        self.firmware = step
        if link.key is not None:  # a secured link: the C step verifies and tags the frames itself
            set_key = getattr(step, "set_key", None)
            if set_key is None:
                raise ValueError(f"{type(step).__name__} does not take a link key: run it on a plain link")
            set_key(link.key)

    def tick(self, now_ns: int) -> SteeringCommand:
        """One tick of the C step: receive, step, send the command, then the status. Never raises."""
        started = _perf_ns()
        k = self.tick_count
        self.firmware.set_long_loops(self.long_loops)
        self.wire.rx_ticks += 1
        units = self._exchange_serial(k) if isinstance(self.wire, SerialLink) else self._exchange_can(k)
        sent = self._send(units[0])
        self.wire.sent += sent  # the command, counted as Link.send_command counts it
        self.last_compute_ns = compute_ns = _perf_ns() - started
        for unit in units[1:]:
            self._send(unit)
        command = self._account(k)
        self._finish(k, now_ns, command, sent, compute_ns)
        return command

    def _exchange_can(self, k: int) -> list[Any]:
        """The raw frames received (the step does every check itself) through the step; its frames out."""
        link = self.wire
        assert isinstance(link, CanLink)
        try:
            messages = list(link._receive_raw())
        except LinkError:
            link.rejected["link_error"] += 1
            messages = []
        link._tap("rx", messages)
        frames = [frame_of(message) for message in messages]
        return [link._message(frame) for frame in self.firmware.step(frames, k)]

    def _exchange_serial(self, k: int) -> list[Any]:
        """The bytes read (the step deframes them) through the step; its COMMAND and STATUS frames out."""
        link = self.wire
        assert isinstance(link, SerialLink)
        try:
            data = link._read_all(link.ports[MAIN])
        except LinkError:
            link.rejected["link_error"] += 1
            data = b""
        link._tap("rx", (data,) if data else ())
        return [Chunk(MAIN, frame) for frame in split_frames(self.firmware.step_serial(data, k))]

    def _send(self, unit: Any) -> bool:
        return self.wire._transmit(lambda: [unit])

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


def split_frames(data: bytes) -> list[bytes]:
    """The step's serial output (whole frames back to back, plain or secured) as one bytes per frame."""
    frames, at = [], 0
    while at < len(data):
        end = at + serial_codec.HEADER_LEN + data[at + 2] + serial_codec.CRC_LEN
        frames.append(data[at:end])
        at = end
    return frames


def frame_of(message: can.Message) -> Frame:
    """A python-can message as the step's frame."""
    flags = (
        (FLAG_EXTENDED if message.is_extended_id else 0)
        | (FLAG_REMOTE if message.is_remote_frame else 0)
        | (FLAG_ERROR if message.is_error_frame else 0)
        | (FLAG_FD if message.is_fd else 0)
    )
    return Frame(message.arbitration_id, bytes(message.data), flags)

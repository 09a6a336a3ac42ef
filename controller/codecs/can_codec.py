"""CAN frames, defined only by ``controller/pqlf.dbc`` and encoded and decoded with cantools.

Pure code: frames are ``(arbitration id, data)`` pairs; nothing here touches a bus.

The DBC (loaded once) holds five 11-bit frames, all DLC 8, all with the same tail:
byte 6 ``AliveCounter`` and byte 7 ``Checksum``.

============  ===================  =====  =========================================
id            frame                from   signals (little endian, DBC units)
============  ===================  =====  =========================================
0x100         SONAR_RANGES         robot  Left, Front, Right: uint16 cm (0xFFFF = none)
0x110         POSITION             robot  North, East: int24, 0.001 m
0x111         HEADING              robot  Heading: int16, 0.0001 rad, ±3.1416
0x200         STEERING_CMD         ctrl   Mode uint8 (VAL_), Case uint8 (VAL_: the
                                          steering table), Steering int16 0.01°,
                                          Speed int16 0.001 m/s
0x210         CONTROLLER_STATUS    ctrl   Mode, Faults (FaultFlag), RejectedFrames,
                                          LongLoops: uint16
============  ===================  =====  =========================================

Checksum: CRC-8/SAE-J1850 (poly 0x1D, init 0xFF, final XOR 0xFF) over the frame id as
two bytes little endian, then every data byte except the checksum byte — so a frame
that arrives under the wrong id fails its checksum too.

Alive counter: +1 per frame of each id, wrapping at 256; the command and status frames
carry the tick's low byte (so the same ticks give the same bytes). The receiver rejects
a counter equal to the last one of that id (``"alive_repeat"``: a frozen or replaying
sender) and accepts a jump, counting it as the event ``"alive_jump"`` (frames lost; the
frame itself is good).

Rejection reasons: ``"unknown_id"`` (not in the DBC, or a 29-bit id), ``"remote"``,
``"error_frame"``, ``"dlc"``, ``"checksum"``, ``"unexpected_type"`` (a frame meant for
the other end), ``"field"`` (Mode or Case outside its value table, unknown fault bits),
``"range"`` (heading or steering outside its limits), ``"alive_repeat"``.
"""

from __future__ import annotations

import functools
import math
from collections import Counter
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Final

import cantools

from controller.codecs.common import (
    UINT16_MAX,
    CounterCheck,
    CounterSource,
    SensorBatch,
    crc8_sae_j1850,
    sonar_readings,
    to_fixed,
    wrap_pi,
)
from controller.errors import FrameError
from controller.link import ControllerStatus, FaultFlag
from controller.messages import HeadingReading, Mode, PositionFix, Reading, SteeringCommand

DBC_PATH: Final = Path(__file__).resolve().parent.parent / "pqlf.dbc"

SONAR_RANGES: Final = "SONAR_RANGES"
POSITION: Final = "POSITION"
HEADING: Final = "HEADING"
STEERING_CMD: Final = "STEERING_CMD"
CONTROLLER_STATUS: Final = "CONTROLLER_STATUS"
SENSOR_FRAMES: Final = (SONAR_RANGES, POSITION, HEADING)
CONTROLLER_FRAMES: Final = (STEERING_CMD, CONTROLLER_STATUS)
ALIVE: Final = "AliveCounter"
CHECKSUM: Final = "Checksum"
_MODES: Final = frozenset(int(mode) for mode in Mode)
_ALL_FAULTS: Final = sum(int(flag) for flag in FaultFlag)


@functools.cache
def database() -> cantools.database.can.Database:
    """The parsed DBC, loaded once.

    Raises ``ValueError`` when it is not a CAN database or a frame lacks the byte-aligned
    8-bit ``AliveCounter`` and ``Checksum`` signals this codec relies on.
    """
    db = cantools.database.load_file(str(DBC_PATH), strict=True)
    if not isinstance(db, cantools.database.can.Database):
        raise ValueError(f"{DBC_PATH} is not a CAN database")
    for message in db.messages:
        for name in (ALIVE, CHECKSUM):
            signal = message.get_signal_by_name(name)
            if signal.length != 8 or signal.start % 8 or signal.is_signed:
                raise ValueError(f"{message.name}.{name} must be an unsigned byte-aligned byte")
    return db


@dataclass(frozen=True)
class _Frame:
    """What the codec needs of one DBC message, looked up once."""

    message: Any
    frame_id: int
    checksum_byte: int

    @classmethod
    def of(cls, name: str) -> _Frame:
        message = database().get_message_by_name(name)
        checksum = message.get_signal_by_name(CHECKSUM)
        return cls(message, message.frame_id, checksum.start // 8)


@functools.cache
def frame(name: str) -> _Frame:
    """The DBC message ``name`` with its id and checksum position; raises ``KeyError`` if unknown."""
    return _Frame.of(name)


@functools.cache
def _frame_by_id(frame_id: int) -> _Frame | None:
    for message in database().messages:
        if message.frame_id == frame_id and not message.is_extended_frame:
            return frame(message.name)
    return None


def frame_id(name: str) -> int:
    """The 11-bit id of DBC message ``name``."""
    return frame(name).frame_id


def checksum(frame_id: int, data: bytes | bytearray, checksum_byte: int = 7) -> int:
    """CRC-8/SAE-J1850 over the id (2 bytes LE) and every data byte but ``checksum_byte``."""
    body = frame_id.to_bytes(2, "little") + bytes(data[:checksum_byte]) + bytes(data[checksum_byte + 1 :])
    return crc8_sae_j1850(body)


# --- encoding -----------------------------------------------------------------------------------


def _raw(message: Any, name: str, value: float) -> int:
    """The raw count of a physical ``value``, rounded; raises ``ValueError`` outside the DBC's limits."""
    signal = message.get_signal_by_name(name)
    scale, offset = float(signal.scale), float(signal.offset)
    lo = math.ceil((signal.minimum - offset) / scale - 1e-9)
    hi = math.floor((signal.maximum - offset) / scale + 1e-9)
    return to_fixed(value - offset, scale, lo, hi, f"{message.name}.{name}")


def encode(name: str, physical: Mapping[str, float], alive: int) -> tuple[int, bytes]:
    """Frame ``name`` with ``physical`` signal values, the alive counter, and its checksum.

    Raises ``ValueError`` for a value outside its DBC limits or a missing signal.
    """
    spec = frame(name)
    raw = {signal: _raw(spec.message, signal, value) for signal, value in physical.items()}
    raw[ALIVE] = alive & 0xFF
    raw[CHECKSUM] = 0
    try:
        data = bytearray(spec.message.encode(raw, scaling=False, strict=True))
    except cantools.database.errors.EncodeError as error:
        raise ValueError(str(error)) from error
    data[spec.checksum_byte] = checksum(spec.frame_id, data, spec.checksum_byte)
    return spec.frame_id, bytes(data)


def encode_command(command: SteeringCommand) -> tuple[int, bytes]:
    """The STEERING_CMD frame (alive = tick mod 256); raises ``ValueError`` when it cannot be carried."""
    if int(command.mode) not in _MODES or command.tick < 0:
        raise ValueError(f"bad mode or tick in {command!r}")
    values = {
        "Mode": int(command.mode),
        "Case": command.class_id,
        "Steering": command.steering_deg,
        "Speed": command.speed_mps,
    }
    return encode(STEERING_CMD, values, command.tick)


def encode_status(status: ControllerStatus) -> tuple[int, bytes]:
    """The CONTROLLER_STATUS frame (counters saturate at 65535); raises ``ValueError`` for a bad mode."""
    if int(status.mode) not in _MODES or status.tick < 0:
        raise ValueError(f"bad mode or tick in {status!r}")
    values = {
        "Mode": int(status.mode),
        "Faults": int(status.faults) & 0xFF,
        "RejectedFrames": min(max(status.rejected_frames, 0), 0xFFFF),
        "LongLoops": min(max(status.long_loops, 0), 0xFFFF),
    }
    return encode(CONTROLLER_STATUS, values, status.tick)


class CanSensorEncoder:
    """Robot side: sensor frames with an alive counter per frame id."""

    def __init__(self) -> None:
        self._alive: CounterSource[str] = CounterSource(256)

    def encode(self, batch: SensorBatch) -> list[tuple[int, bytes]]:
        """SONAR_RANGES (a missing sonar goes as 0xFFFF), POSITION and HEADING for what ``batch`` has.

        Raises ``ValueError`` for a value outside the DBC's limits or not finite.
        """
        frames = []
        if batch.has_ranges:
            left, front, right = batch.ranges_or_invalid()
            values = {"Left": left, "Front": front, "Right": right}
            frames.append(encode(SONAR_RANGES, values, self._alive.next(SONAR_RANGES)))
        if batch.position is not None:
            position: dict[str, float] = {"North": batch.position.north_m, "East": batch.position.east_m}
            frames.append(encode(POSITION, position, self._alive.next(POSITION)))
        if batch.heading is not None:
            heading = batch.heading.heading_rad
            if not math.isfinite(heading):
                raise ValueError(f"heading must be finite, got {heading!r}")
            frames.append(encode(HEADING, {"Heading": wrap_pi(heading)}, self._alive.next(HEADING)))
        return frames


# --- decoding -----------------------------------------------------------------------------------


def check_frame(
    arbitration_id: int,
    data: bytes | bytearray,
    *,
    is_extended: bool = False,
    is_remote: bool = False,
    is_error: bool = False,
) -> tuple[_Frame, dict[str, int]]:
    """The DBC frame and raw signal values of a frame that passes id, DLC and checksum checks.

    Raises :class:`FrameError`: ``"error_frame"``, ``"remote"``, ``"unknown_id"``, ``"dlc"``,
    ``"checksum"``.
    """
    if is_error:
        raise FrameError("error_frame", "CAN error frame")
    if is_remote:
        raise FrameError("remote", f"remote frame 0x{arbitration_id:x}")
    spec = None if is_extended else _frame_by_id(arbitration_id)
    if spec is None:
        raise FrameError("unknown_id", f"id 0x{arbitration_id:x}{' (29-bit)' if is_extended else ''}")
    if len(data) != spec.message.length:
        raise FrameError("dlc", f"{spec.message.name}: DLC {len(data)}, expected {spec.message.length}")
    if data[spec.checksum_byte] != checksum(spec.frame_id, data, spec.checksum_byte):
        raise FrameError("checksum", f"{spec.message.name}: CRC-8 mismatch")
    raw = spec.message.decode(bytes(data), decode_choices=False, scaling=False)
    return spec, {name: int(value) for name, value in raw.items()}


def _physical(spec: _Frame, raw: Mapping[str, int], name: str) -> float:
    """``raw × scale + offset``; ``raw / (1/scale)`` for decimal scales (1.234, not 1.2340000000000002)."""
    signal = spec.message.get_signal_by_name(name)
    inverse = 1.0 / float(signal.scale)
    if abs(inverse - round(inverse)) < 1e-9:
        return raw[name] / round(inverse) + float(signal.offset)
    return float(raw[name] * signal.scale + signal.offset)


class CanSensorDecoder:
    """Controller side: SONAR_RANGES, POSITION and HEADING frames to readings."""

    def __init__(self, events: Counter[str] | None = None) -> None:
        self.events: Counter[str] = events if events is not None else Counter()
        self._alive: CounterCheck[int] = CounterCheck(256, "alive_repeat", "alive_jump", self.events)

    def decode(
        self,
        arbitration_id: int,
        data: bytes | bytearray,
        *,
        is_extended: bool = False,
        is_remote: bool = False,
        is_error: bool = False,
    ) -> list[Reading]:
        """The readings of one frame; raises :class:`FrameError` (see the module docstring)."""
        spec, raw = check_frame(arbitration_id, data, is_extended=is_extended, is_remote=is_remote, is_error=is_error)
        name = spec.message.name
        readings: list[Reading]
        if name == SONAR_RANGES:
            readings = sonar_readings((raw["Left"], raw["Front"], raw["Right"]), None)
        elif name == POSITION:
            readings = [PositionFix(_physical(spec, raw, "North"), _physical(spec, raw, "East"))]
        elif name == HEADING:
            if abs(raw["Heading"]) > 31416:
                raise FrameError("range", f"heading count {raw['Heading']} beyond ±π")
            readings = [HeadingReading(_physical(spec, raw, "Heading"))]
        else:
            raise FrameError("unexpected_type", f"{name} sent to the controller")
        self._alive.check(spec.frame_id, raw[ALIVE])
        if name == SONAR_RANGES:
            self.events["range_invalid"] += sum(1 for key in ("Left", "Front", "Right") if raw[key] == UINT16_MAX)
        return readings


class CanCommandDecoder:
    """Robot side: STEERING_CMD and CONTROLLER_STATUS frames (tick = the alive counter, mod 256)."""

    def __init__(self, events: Counter[str] | None = None) -> None:
        self.events: Counter[str] = events if events is not None else Counter()
        self._alive: CounterCheck[int] = CounterCheck(256, "alive_repeat", "alive_jump", self.events)

    def decode(
        self,
        arbitration_id: int,
        data: bytes | bytearray,
        *,
        is_extended: bool = False,
        is_remote: bool = False,
        is_error: bool = False,
    ) -> SteeringCommand | ControllerStatus:
        """The command or status of one frame; raises :class:`FrameError` (see the module docstring)."""
        spec, raw = check_frame(arbitration_id, data, is_extended=is_extended, is_remote=is_remote, is_error=is_error)
        name = spec.message.name
        if name not in CONTROLLER_FRAMES:
            raise FrameError("unexpected_type", f"{name} sent to the robot")
        if raw["Mode"] not in _MODES:
            raise FrameError("field", f"mode {raw['Mode']}")
        result: SteeringCommand | ControllerStatus
        if name == STEERING_CMD:
            result = self._command(spec, raw)
        else:
            if raw["Faults"] & ~_ALL_FAULTS:
                raise FrameError("field", f"fault bits 0x{raw['Faults']:02x}")
            faults = FaultFlag(raw["Faults"])
            result = ControllerStatus(raw[ALIVE], Mode(raw["Mode"]), faults, raw["RejectedFrames"], raw["LongLoops"])
        self._alive.check(spec.frame_id, raw[ALIVE])
        return result

    @staticmethod
    def _command(spec: _Frame, raw: Mapping[str, int]) -> SteeringCommand:
        choices = spec.message.get_signal_by_name("Case").choices or {}
        if raw["Case"] not in choices:
            raise FrameError("field", f"case {raw['Case']}")
        if abs(raw["Steering"]) > 18000:
            raise FrameError("range", f"steering count {raw['Steering']} beyond ±180°")
        steering = raw["Steering"] / 100
        speed = raw["Speed"] / 1000
        return SteeringCommand(raw[ALIVE], Mode(raw["Mode"]), raw["Case"], steering, speed)

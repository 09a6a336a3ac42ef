"""CAN frames, defined only by ``controller/pqlf.dbc``.

Pure code: frames are ``(arbitration id, data)`` pairs; nothing here touches a bus.

cantools parses the DBC once; each message is compiled into a :class:`FrameLayout` (every signal's
start bit, length, sign, scale and raw limits), and frames are packed and unpacked through it with
integer shifts on the 64-bit payload: cantools' own ``encode``/``decode`` validate and re-derive all
of that on every call, a large share of a 100 ms tick's compute. A test holds the layout equal to
cantools on every frame of the DBC, so the DBC stays the only definition.

The five frames (listed above :data:`SONAR_RANGES`) are 11-bit, DLC 8, and end in byte 6
``AliveCounter`` and byte 7 ``Checksum`` (:func:`checksum`). The alive-counter rules and every
rejection reason are set out above :func:`check_frame`.
"""

from __future__ import annotations

import functools
import math
from collections import Counter
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Final

import cantools

from controller.codecs.common import (
    CRC8_INIT,
    CounterCheck,
    SensorBatch,
    crc8_sae_j1850,
    crc8_sae_j1850_update,
    sonar_readings,
    wrap_pi,
)
from controller.errors import FrameError
from controller.link import ControllerStatus, FaultFlag
from controller.messages import RANGE_MAX_CM, HeadingReading, Mode, PositionFix, Reading, SteeringCommand
from controller.security import Key

DBC_PATH: Final = Path(__file__).resolve().parent.parent / "pqlf.dbc"

# The DBC's frames (signals little endian, in DBC units):
#
#   id     frame              from   signals
#   0x100  SONAR_RANGES       robot  Left, Front, Right: uint16 cm (0xFFFF = none)
#   0x110  POSITION           robot  North, East: int24, 0.001 m
#   0x111  HEADING            robot  Heading: int16, 0.0001 rad, ±3.1416
#   0x200  STEERING_CMD       ctrl   Mode uint8 (VAL_), ClassId uint8 (VAL_: the steering table),
#                                    Steering int16 0.01°, Speed int16 0.001 m/s
#   0x210  CONTROLLER_STATUS  ctrl   Mode, Faults (FaultFlag), RejectedFrames, LongLoops: uint16
#
# Checksum: CRC-8/SAE-J1850 (poly 0x1D, init 0xFF, final XOR 0xFF) over the frame id as two bytes
# little endian, then every data byte except the checksum byte, so a frame that arrives under the
# wrong id fails its checksum too.
SONAR_RANGES: Final = "SONAR_RANGES"
POSITION: Final = "POSITION"
HEADING: Final = "HEADING"
STEERING_CMD: Final = "STEERING_CMD"
CONTROLLER_STATUS: Final = "CONTROLLER_STATUS"
SENSOR_FRAMES: Final = (SONAR_RANGES, POSITION, HEADING)
CONTROLLER_FRAMES: Final = (STEERING_CMD, CONTROLLER_STATUS)
ALIVE: Final = "AliveCounter"
CHECKSUM: Final = "Checksum"

# Secured frames (docs/SECURITY.md): CAN FD, 16 bytes, id = plain id + 0x400, named <plain>_SEC in the DBC.
# Bytes 0..7 are the plain frame (AliveCounter = freshness value bits 0..7, Checksum over this id and bytes
# 0..6), bytes 8..10 FreshnessHigh (FV bits 8..31), bytes 11..15 Mac = CMAC_5(id 2 bytes LE + bytes 0..10).
SECURED_ID_OFFSET: Final = 0x400
SECURED_SUFFIX: Final = "_SEC"
FRESHNESS_HIGH: Final = "FreshnessHigh"
MAC: Final = "Mac"
MAC_BYTES: Final = 5
"""A secured frame's truncated MAC: 40 bits."""
_MAC_START: Final = 11
FV_MODULUS: Final = 1 << 32
"""The freshness value is a 32-bit counter, carried whole."""
_FRAME_SIGNALS: Final = frozenset({ALIVE, CHECKSUM, FRESHNESS_HIGH, MAC})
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


# --- layouts compiled from the DBC --------------------------------------------------------------


@dataclass(frozen=True)
class SignalLayout:
    """One DBC signal as the codec uses it: bit position, sign, scaling and raw limits."""

    name: str
    start: int
    """Start bit (little endian: the least significant bit, counted from bit 0 of byte 0)."""
    length: int
    signed: bool
    scale: float
    offset: float
    raw_min: int
    """The DBC's physical minimum in raw counts (or the type's minimum when the DBC has none)."""
    raw_max: int
    choices: frozenset[int] | None
    """The signal's value table (``VAL_``), if it has one."""
    divisor: int
    """``1/scale`` when that is a whole number (0.001 → 1000), else 0."""

    @classmethod
    def of(cls, message_name: str, signal: Any) -> SignalLayout:
        """Raises ``ValueError`` for what the layout cannot carry (big endian, float, multiplexed)."""
        what = f"{message_name}.{signal.name}"
        if signal.byte_order != "little_endian" or signal.is_float or signal.is_multiplexer or signal.multiplexer_ids:
            raise ValueError(f"{what}: only plain little-endian integer signals are supported")
        length, signed = int(signal.length), bool(signal.is_signed)
        type_min, type_max = (-(1 << (length - 1)), (1 << (length - 1)) - 1) if signed else (0, (1 << length) - 1)
        scale, offset = float(signal.scale), float(signal.offset)
        raw_min, raw_max = type_min, type_max
        if signal.minimum is not None:
            raw_min = max(type_min, math.ceil((float(signal.minimum) - offset) / scale - 1e-9))
        if signal.maximum is not None:
            raw_max = min(type_max, math.floor((float(signal.maximum) - offset) / scale + 1e-9))
        choices = frozenset(int(key) for key in signal.choices) if signal.choices else None
        inverse = 1.0 / scale
        divisor = round(inverse) if abs(inverse - round(inverse)) < 1e-9 else 0
        return cls(signal.name, int(signal.start), length, signed, scale, offset, raw_min, raw_max, choices, divisor)

    def to_raw(self, value: float, frame_name: str) -> int:
        """The raw count of a physical ``value``, rounded; raises ``ValueError`` outside the DBC's limits."""
        if not math.isfinite(value):
            raise ValueError(f"{frame_name}.{self.name} must be finite, got {value!r}")
        raw = round((value - self.offset) / self.scale)
        if not self.raw_min <= raw <= self.raw_max:
            lo, hi = self.to_physical(self.raw_min), self.to_physical(self.raw_max)
            raise ValueError(f"{frame_name}.{self.name} {value!r} outside the DBC's range [{lo}, {hi}]")
        return raw

    def to_physical(self, raw: int) -> float:
        """``raw × scale + offset``; ``raw / (1/scale)`` for decimal scales (1.234, not 1.2340000000000002)."""
        if self.divisor:
            return raw / self.divisor + self.offset
        return raw * self.scale + self.offset


@dataclass(frozen=True)
class FrameLayout:
    """One DBC message, compiled: its id, DLC, checksum byte and signals, packed and unpacked by shifts."""

    name: str
    frame_id: int
    length: int
    checksum_byte: int
    signals: Mapping[str, SignalLayout]
    secured: bool
    """A ``*_SEC`` frame: CAN FD, freshness value and MAC (docs/SECURITY.md)."""
    _fields: tuple[tuple[str, int, int, int], ...] = field(repr=False, compare=False)
    """Per signal: name, start bit, mask, and the sign bit (0 when unsigned)."""
    _id_crc: int = field(repr=False, compare=False)
    """CRC-8 state after the two id bytes, which every frame of this id starts with."""

    @classmethod
    def of(cls, message: Any) -> FrameLayout:
        """Raises ``ValueError`` when a signal cannot be carried (see :meth:`SignalLayout.of`)."""
        signals = {signal.name: SignalLayout.of(message.name, signal) for signal in message.signals}
        fields = tuple(
            (s.name, s.start, (1 << s.length) - 1, (1 << (s.length - 1)) if s.signed else 0) for s in signals.values()
        )
        id_crc = crc8_sae_j1850_update(CRC8_INIT, int(message.frame_id).to_bytes(2, "little"))
        checksum_byte = signals[CHECKSUM].start // 8
        secured = str(message.name).endswith(SECURED_SUFFIX)
        return cls(
            message.name, int(message.frame_id), int(message.length), checksum_byte, signals, secured, fields, id_crc
        )

    @property
    def plain_name(self) -> str:
        """The name of the plain frame this one carries (its own name when plain)."""
        return self.name.removesuffix(SECURED_SUFFIX)

    def unpack(self, data: bytes | bytearray) -> dict[str, int]:
        """Every signal's raw value (sign-extended) from a payload of :attr:`length` bytes."""
        word = int.from_bytes(data, "little")
        raw = {}
        for name, start, mask, sign in self._fields:
            value = (word >> start) & mask
            raw[name] = value - (sign << 1) if value & sign else value
        return raw

    def pack(self, raw: Mapping[str, int]) -> bytearray:
        """The payload for raw signal values already within their limits (checksum byte as given)."""
        word = 0
        for name, start, mask, _sign in self._fields:
            word |= (raw[name] & mask) << start
        return bytearray(word.to_bytes(self.length, "little"))

    def checksum(self, data: bytes | bytearray) -> int:
        """CRC-8/SAE-J1850 over the id (2 bytes LE) and data bytes 0..7 but the checksum byte.

        A secured frame's bytes 8..15 (freshness and MAC) are the MAC's to protect, not the CRC's.
        """
        cut = self.checksum_byte
        crc = crc8_sae_j1850_update(self._id_crc, data[:cut])
        if cut + 1 < min(len(data), 8):  # a checksum byte that is not byte 7
            crc = crc8_sae_j1850_update(crc, data[cut + 1 : 8])
        return crc ^ 0xFF

    def mac_input(self, data: bytes | bytearray) -> bytes:
        """What a secured frame's MAC covers: the id (2 bytes LE) and bytes 0..10."""
        return self.frame_id.to_bytes(2, "little") + bytes(data[:_MAC_START])


@functools.cache
def frame(name: str) -> FrameLayout:
    """The compiled layout of DBC message ``name``; raises ``KeyError`` if unknown."""
    return FrameLayout.of(database().get_message_by_name(name))


@functools.cache
def _frames_by_id() -> dict[int, FrameLayout]:
    return {m.frame_id: frame(m.name) for m in database().messages if not m.is_extended_frame}


def frame_id(name: str) -> int:
    """The 11-bit id of DBC message ``name``."""
    return frame(name).frame_id


def checksum(frame_id: int, data: bytes | bytearray, checksum_byte: int = 7) -> int:
    """CRC-8/SAE-J1850 over the id (2 bytes LE) and every data byte but ``checksum_byte``."""
    body = frame_id.to_bytes(2, "little") + bytes(data[:checksum_byte]) + bytes(data[checksum_byte + 1 :])
    return crc8_sae_j1850(body)


# --- encoding -----------------------------------------------------------------------------------


def encode(name: str, physical: Mapping[str, float], alive: int, key: Key | None = None) -> tuple[int, bytes]:
    """Frame ``name`` with ``physical`` signal values, the alive counter, and its checksum.

    With ``key``, the secured frame ``<name>_SEC`` instead: ``alive`` is then the full 32-bit freshness
    value, and the MAC is computed under ``key``. Raises ``ValueError`` for a value outside its DBC
    limits or a missing or unknown signal.
    """
    spec = frame(name + SECURED_SUFFIX if key is not None else name)
    carried = set(spec.signals) - _FRAME_SIGNALS
    if set(physical) != carried:
        raise ValueError(f"{name} carries {sorted(carried)}, got {sorted(physical)}")
    raw = {signal: spec.signals[signal].to_raw(value, name) for signal, value in physical.items()}
    raw[ALIVE] = alive & 0xFF
    raw[CHECKSUM] = 0
    if spec.secured:
        raw[FRESHNESS_HIGH] = (alive % FV_MODULUS) >> 8
        raw[MAC] = 0
    data = spec.pack(raw)
    data[spec.checksum_byte] = spec.checksum(data)
    if key is not None:
        data[_MAC_START:] = key.tag(spec.mac_input(data), MAC_BYTES)
    return spec.frame_id, bytes(data)


def encode_command(command: SteeringCommand, key: Key | None = None, fv: int = 0) -> tuple[int, bytes]:
    """The STEERING_CMD frame (alive = tick mod 256); raises ``ValueError`` when it cannot be carried.

    With ``key``: STEERING_CMD_SEC with freshness value ``fv`` (the controller's cycle counter).
    """
    if int(command.mode) not in _MODES or command.tick < 0:
        raise ValueError(f"bad mode or tick in {command!r}")
    values = {
        "Mode": int(command.mode),
        "ClassId": command.class_id,
        "Steering": command.steering_deg,
        "Speed": command.speed_mps,
    }
    return encode(STEERING_CMD, values, command.tick if key is None else fv, key)


def encode_status(status: ControllerStatus, key: Key | None = None, fv: int = 0) -> tuple[int, bytes]:
    """The CONTROLLER_STATUS frame (counters saturate at 65535); raises ``ValueError`` for a bad mode.

    With ``key``: CONTROLLER_STATUS_SEC with freshness value ``fv``.
    """
    if int(status.mode) not in _MODES or status.tick < 0:
        raise ValueError(f"bad mode or tick in {status!r}")
    values = {
        "Mode": int(status.mode),
        "Faults": int(status.faults) & 0xFF,
        "RejectedFrames": min(max(status.rejected_frames, 0), 0xFFFF),
        "LongLoops": min(max(status.long_loops, 0), 0xFFFF),
    }
    return encode(CONTROLLER_STATUS, values, status.tick if key is None else fv, key)


class CanSensorEncoder:
    """Robot side: sensor frames with a counter that counts the sender's cycles (one for every id).

    Plain frames carry it mod 256 as the alive counter; with ``key`` it is the secured frames' 32-bit
    freshness value, starting at ``first_fv`` (what the sender's freshness store restored).
    """

    def __init__(self, key: Key | None = None, first_fv: int = 0) -> None:
        self.key = key
        self.cycle = first_fv % FV_MODULUS
        """The counter of the next cycle."""

    def encode(self, batch: SensorBatch) -> list[tuple[int, bytes]]:
        """SONAR_RANGES (a missing sonar goes as 0xFFFF), POSITION and HEADING for what ``batch`` has.

        One call is one cycle: the counter advances, also for a frame not sent, so the receiver can
        tell a silent sensor (a gap in the count) from a delayed frame (behind its schedule). Raises
        ``ValueError`` for a value outside the DBC's limits or not finite.
        """
        count, key = self.cycle, self.key
        self.cycle = (self.cycle + 1) % FV_MODULUS
        frames = []
        if batch.has_ranges:
            left, front, right = batch.ranges_or_invalid()
            values = {"Left": left, "Front": front, "Right": right}
            frames.append(encode(SONAR_RANGES, values, count, key))
        if batch.position is not None:
            position: dict[str, float] = {"North": batch.position.north_m, "East": batch.position.east_m}
            frames.append(encode(POSITION, position, count, key))
        if batch.heading is not None:
            heading = batch.heading.heading_rad
            if not math.isfinite(heading):
                raise ValueError(f"heading must be finite, got {heading!r}")
            frames.append(encode(HEADING, {"Heading": wrap_pi(heading)}, count, key))
        return frames


# --- decoding -----------------------------------------------------------------------------------
#
# Alive counter: the sender's 100 ms cycle, wrapping at 256, per id. A sensor frame's counter advances
# every cycle whether or not the frame goes out (a silent sensor leaves a gap, not a pause); the command
# and status frames carry the tick's low byte (so the same ticks give the same bytes). The receiver
# applies ``CounterCheck`` (controller.codecs.common) per id: a repeat (``"alive_repeat"``: a frozen or
# replaying sender), a counter behind the newest accepted one (``"alive_backwards"``: reordered or
# delayed) and, given the receiver's tick, a frame behind its counter's schedule (``"alive_late"``:
# delayed, a backlog) are rejected; a jump is accepted and counted as the event ``"alive_jump"``
# (frames lost); a new base confirmed by ten in-sequence frames is the event ``"reboot"`` (or
# ``"resync"``).
#
# Rejection reasons (``FrameError.reason``): ``"unknown_id"`` (not in the DBC, or a 29-bit id),
# ``"remote"``, ``"error_frame"``, ``"dlc"``, ``"checksum"``, ``"unexpected_type"`` (a frame meant for
# the other end), ``"field"`` (Mode or ClassId outside its value table, unknown fault bits), ``"range"``
# (heading or steering outside its limits), ``"alive_repeat"``, ``"alive_backwards"``, ``"alive_late"``;
# on a secured link (a key) also ``"unauthenticated"`` (a plain frame) and ``"mac"``, checked right after
# the checksum, and the alive rules apply to the full 32-bit freshness value without the resync.


def check_frame(
    arbitration_id: int,
    data: bytes | bytearray,
    *,
    is_extended: bool = False,
    is_remote: bool = False,
    is_error: bool = False,
    keyed: bool = False,
) -> tuple[FrameLayout, dict[str, int]]:
    """The frame layout and raw signal values of a frame that passes id, DLC and checksum checks.

    A secured id is known only to a ``keyed`` receiver (without a key its frames mean nothing).
    Raises :class:`FrameError`: ``"error_frame"``, ``"remote"``, ``"unknown_id"``, ``"dlc"``,
    ``"checksum"``.
    """
    if is_error:
        raise FrameError("error_frame", "CAN error frame")
    if is_remote:
        raise FrameError("remote", f"remote frame 0x{arbitration_id:x}")
    spec = None if is_extended else _frames_by_id().get(arbitration_id)
    if spec is None or (spec.secured and not keyed):
        raise FrameError("unknown_id", f"id 0x{arbitration_id:x}{' (29-bit)' if is_extended else ''}")
    if len(data) != spec.length:
        raise FrameError("dlc", f"{spec.name}: DLC {len(data)}, expected {spec.length}")
    if data[spec.checksum_byte] != spec.checksum(data):
        raise FrameError("checksum", f"{spec.name}: CRC-8 mismatch")
    return spec, spec.unpack(data)


def authenticate(spec: FrameLayout, data: bytes | bytearray, raw: Mapping[str, int], key: Key | None) -> int:
    """The frame's counter once it is authentic: the alive counter (no ``key``) or the full freshness value.

    With ``key``, raises :class:`FrameError` ``"unauthenticated"`` for a plain frame (no silent
    fallback) and ``"mac"`` for a MAC that does not verify (nothing of the frame is used).
    """
    if key is None:
        return raw[ALIVE]
    if not spec.secured:
        raise FrameError("unauthenticated", f"{spec.name}: a plain frame on a secured link")
    if not key.verify(spec.mac_input(data), bytes(data[_MAC_START : _MAC_START + MAC_BYTES])):
        raise FrameError("mac", f"{spec.name}: the MAC does not verify")
    return raw[ALIVE] | raw[FRESHNESS_HIGH] << 8


def freshness_check(events: Counter[str], clock: Callable[[], int] | None, key: Key | None) -> CounterCheck[int]:
    """The counter rule of a receiver: the 8-bit alive counter, or (with ``key``) the 32-bit freshness
    value, which never adopts a new base: only a value newer than the last accepted one passes."""
    if key is None:
        return CounterCheck(256, "alive", events, clock=clock)
    return CounterCheck(FV_MODULUS, "alive", events, clock=clock, confirm=False)


def _checked(spec: FrameLayout, raw: Mapping[str, int], name: str) -> int:
    """``raw[name]``; raises :class:`FrameError` ``"range"`` outside the DBC's limits."""
    signal = spec.signals[name]
    value = raw[name]
    if not signal.raw_min <= value <= signal.raw_max:
        raise FrameError("range", f"{spec.name}.{name} count {value} outside [{signal.raw_min}, {signal.raw_max}]")
    return value


class _Receiver:
    """What both ends' decoders share: the counters, the key, and the frame checks up to authenticity."""

    def __init__(
        self, events: Counter[str] | None = None, clock: Callable[[], int] | None = None, key: Key | None = None
    ) -> None:
        self.events: Counter[str] = events if events is not None else Counter()
        self.key = key
        self.counters: CounterCheck[int] = freshness_check(self.events, clock, key)

    def _authentic(
        self, arbitration_id: int, data: bytes | bytearray, **flags: bool
    ) -> tuple[FrameLayout, dict[str, int], int]:
        """The layout, raw values and counter of a frame that passes :func:`check_frame` and
        :func:`authenticate`; raises :class:`FrameError`."""
        spec, raw = check_frame(arbitration_id, data, keyed=self.key is not None, **flags)
        return spec, raw, authenticate(spec, data, raw, self.key)


class CanSensorDecoder(_Receiver):
    """Controller side: SONAR_RANGES, POSITION and HEADING frames to readings.

    ``clock`` gives the receiver's tick (the link's poll count); without it frames are only
    ordered by their counters, not dated (see :class:`~controller.codecs.common.CounterCheck`).
    With ``key`` only the secured frames are taken (:func:`authenticate`).
    """

    def decode(
        self,
        arbitration_id: int,
        data: bytes | bytearray,
        *,
        is_extended: bool = False,
        is_remote: bool = False,
        is_error: bool = False,
    ) -> list[Reading]:
        """The readings of one frame; raises :class:`FrameError` (reasons: above :func:`check_frame`)."""
        spec, raw, counter = self._authentic(
            arbitration_id, data, is_extended=is_extended, is_remote=is_remote, is_error=is_error
        )
        name = spec.plain_name
        readings: list[Reading]
        if name == SONAR_RANGES:
            ranges = (raw["Left"], raw["Front"], raw["Right"])
            readings = sonar_readings(ranges, None)
        elif name == POSITION:
            north, east = spec.signals["North"], spec.signals["East"]
            readings = [PositionFix(north.to_physical(raw["North"]), east.to_physical(raw["East"]))]
        elif name == HEADING:
            readings = [HeadingReading(spec.signals["Heading"].to_physical(_checked(spec, raw, "Heading")))]
        else:
            raise FrameError("unexpected_type", f"{name} sent to the controller")
        self.counters.check(spec.frame_id, counter)
        if name == SONAR_RANGES and RANGE_MAX_CM in ranges:  # counted only once the frame is accepted
            self.events["range_invalid"] += ranges.count(RANGE_MAX_CM)
        return readings


class CanCommandDecoder(_Receiver):
    """Robot side: STEERING_CMD and CONTROLLER_STATUS frames (tick = the alive counter, mod 256, or with
    ``key`` the secured frame's freshness value: the controller's cycle counter)."""

    def decode(
        self,
        arbitration_id: int,
        data: bytes | bytearray,
        *,
        is_extended: bool = False,
        is_remote: bool = False,
        is_error: bool = False,
    ) -> SteeringCommand | ControllerStatus:
        """The command or status of one frame; raises :class:`FrameError` (reasons: above :func:`check_frame`)."""
        spec, raw, counter = self._authentic(
            arbitration_id, data, is_extended=is_extended, is_remote=is_remote, is_error=is_error
        )
        name = spec.plain_name
        if name not in CONTROLLER_FRAMES:
            raise FrameError("unexpected_type", f"{name} sent to the robot")
        if raw["Mode"] not in _MODES:
            raise FrameError("field", f"mode {raw['Mode']}")
        result: SteeringCommand | ControllerStatus
        if name == STEERING_CMD:
            result = self._command(spec, raw, counter)
        else:
            if raw["Faults"] & ~_ALL_FAULTS:
                raise FrameError("field", f"fault bits 0x{raw['Faults']:02x}")
            faults = FaultFlag(raw["Faults"])
            result = ControllerStatus(counter, Mode(raw["Mode"]), faults, raw["RejectedFrames"], raw["LongLoops"])
        self.counters.check(spec.frame_id, counter)
        return result

    @staticmethod
    def _command(spec: FrameLayout, raw: Mapping[str, int], tick: int) -> SteeringCommand:
        if raw["ClassId"] not in (spec.signals["ClassId"].choices or ()):
            raise FrameError("field", f"class id {raw['ClassId']}")
        steering = spec.signals["Steering"].to_physical(_checked(spec, raw, "Steering"))
        speed = spec.signals["Speed"].to_physical(raw["Speed"])
        return SteeringCommand(tick, Mode(raw["Mode"]), raw["ClassId"], steering, speed)

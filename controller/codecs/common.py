"""What the frame codecs share: checksums, counter checks, and grouping readings into frames.

Pure code: nothing here touches a port or a clock.

Checksums (both verified against their catalogue check value on ``b"123456789"``):

* **CRC-16/CCITT-FALSE** (binary serial frames): poly 0x1021, init 0xFFFF, not
  reflected, no final XOR; check 0x29B1. ``binascii.crc_hqx`` computes exactly this.
* **CRC-8/SAE-J1850** (CAN frames): poly 0x1D, init 0xFF, not reflected, final
  XOR 0xFF; check 0x4B.
"""

from __future__ import annotations

import binascii
import math
from collections import Counter
from collections.abc import Hashable, Iterable, Sequence
from dataclasses import dataclass
from typing import Final, Generic, TypeVar

from controller.errors import FrameError
from controller.goal import wrap_pi as wrap_pi  # re-exported: the one wrap-to-π (codecs import it from here)
from controller.messages import HeadingReading, PositionFix, Reading, Sonar, SonarReading

UINT16_MAX: Final = 0xFFFF
"""The "no measurement" range on every link (``controller.messages.RANGE_MAX_CM``)."""

KeyT = TypeVar("KeyT", bound=Hashable)
_SONARS_IN_ORDER: Final = tuple(sorted(Sonar))
"""Left, front, right: the order of every link's three ranges."""


def crc16_ccitt_false(data: bytes | bytearray | memoryview) -> int:
    """CRC-16/CCITT-FALSE of ``data`` (see the module docstring)."""
    return binascii.crc_hqx(data, 0xFFFF)


def _crc8_j1850_table() -> tuple[int, ...]:
    table = []
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1D) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
        table.append(crc)
    return tuple(table)


_CRC8_TABLE: Final = _crc8_j1850_table()


CRC8_INIT: Final = 0xFF
"""CRC-8/SAE-J1850's initial register."""


def crc8_sae_j1850_update(crc: int, data: bytes | bytearray | memoryview) -> int:
    """The CRC-8/SAE-J1850 register after ``data``, from register ``crc`` (no final XOR yet)."""
    table = _CRC8_TABLE
    for byte in data:
        crc = table[crc ^ byte]
    return crc


def crc8_sae_j1850(data: bytes | bytearray | memoryview) -> int:
    """CRC-8/SAE-J1850 of ``data`` (see the module docstring)."""
    return crc8_sae_j1850_update(CRC8_INIT, data) ^ 0xFF


class CounterCheck(Generic[KeyT]):
    """Receiver side of a wrapping frame counter (alive counter, sequence number), one per key.

    A counter equal to the last accepted one means the sender repeats itself (frozen or
    replayed): the frame is rejected. Any other step is accepted; a step other than +1
    means frames were lost and is counted in ``events`` under ``jump_event``. Call
    :meth:`check` only after every other check passed, so that a bad frame never moves
    the reference.
    """

    def __init__(self, modulus: int, repeat_reason: str, jump_event: str, events: Counter[str]) -> None:
        if modulus < 2:
            raise ValueError(f"counter modulus must be at least 2, got {modulus}")
        self.modulus = modulus
        self.repeat_reason = repeat_reason
        self.jump_event = jump_event
        self.events = events
        self._last: dict[KeyT, int] = {}

    def check(self, key: KeyT, value: int) -> None:
        """Accept ``value`` as the next counter of ``key``; raises :class:`FrameError` on a repeat."""
        last = self._last.get(key)
        if last is not None:
            step = (value - last) % self.modulus
            if step == 0:
                raise FrameError(self.repeat_reason, f"counter {value} repeated")
            if step != 1:
                self.events[self.jump_event] += 1
        self._last[key] = value


class CounterSource(Generic[KeyT]):
    """Sender side of a wrapping frame counter, one per key, starting at 0."""

    def __init__(self, modulus: int) -> None:
        if modulus < 2:
            raise ValueError(f"counter modulus must be at least 2, got {modulus}")
        self.modulus = modulus
        self._next: dict[KeyT, int] = {}

    def next(self, key: KeyT) -> int:
        """The counter for the next frame of ``key``."""
        value = self._next.get(key, 0)
        self._next[key] = (value + 1) % self.modulus
        return value


@dataclass(frozen=True, slots=True)
class SensorBatch:
    """Readings grouped the way frames carry them: at most one of each sensor (the latest wins)."""

    ranges_cm: tuple[int | None, int | None, int | None]
    """(left, front, right); ``None`` for a sonar without a reading in the batch."""
    position: PositionFix | None
    heading: HeadingReading | None

    @property
    def has_ranges(self) -> bool:
        return any(r is not None for r in self.ranges_cm)

    def ranges_or_invalid(self) -> tuple[int, int, int]:
        """The ranges with 0xFFFF ("no measurement") for a sonar that has none."""
        left, front, right = (UINT16_MAX if r is None else r for r in self.ranges_cm)
        return (left, front, right)


def group_readings(readings: Iterable[Reading]) -> SensorBatch:
    """Group ``readings`` into one :class:`SensorBatch`; raises ``ValueError`` for an unknown item."""
    ranges: list[int | None] = [None, None, None]
    position: PositionFix | None = None
    heading: HeadingReading | None = None
    for reading in readings:
        if isinstance(reading, SonarReading):
            ranges[int(reading.sonar)] = reading.range_cm
        elif isinstance(reading, PositionFix):
            position = reading
        elif isinstance(reading, HeadingReading):
            heading = reading
        else:
            raise ValueError(f"not a reading: {reading!r}")
    return SensorBatch((ranges[0], ranges[1], ranges[2]), position, heading)


def sonar_readings(ranges_cm: Sequence[int], events: Counter[str] | None = None) -> list[Reading]:
    """Three :class:`SonarReading` (left, front, right); counts each 0xFFFF under ``"range_invalid"``.

    A 0xFFFF range is the sensor's own "no measurement" and is passed on as such: the
    sensor state finds it implausible and the controller stops on that very tick.
    """
    if events is not None and UINT16_MAX in ranges_cm:
        events["range_invalid"] += sum(1 for r in ranges_cm if r == UINT16_MAX)
    return [SonarReading(sonar, int(r)) for sonar, r in zip(_SONARS_IN_ORDER, ranges_cm, strict=True)]


def check_range_cm(value: int) -> int:
    """``value`` as a uint16 range; raises ``ValueError`` outside 0..65535 (or not an integer)."""
    if isinstance(value, bool) or not isinstance(value, int):
        raise ValueError(f"range must be an integer number of cm, got {value!r}")
    if not 0 <= value <= UINT16_MAX:
        raise ValueError(f"range {value} cm outside 0..{UINT16_MAX}")
    return value


def to_fixed(value: float, scale: float, lo: int, hi: int, what: str) -> int:
    """``round(value / scale)`` as an integer in ``[lo, hi]``; raises ``ValueError`` when it is not."""
    if not math.isfinite(value):
        raise ValueError(f"{what} must be finite, got {value!r}")
    raw = round(value / scale)
    if not lo <= raw <= hi:
        raise ValueError(f"{what} {value!r} outside the wire's range [{lo * scale}, {hi * scale}]")
    return raw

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
from collections.abc import Callable, Hashable, Iterable, Sequence
from dataclasses import dataclass
from typing import Final, Generic, TypeVar

from controller.errors import FrameError
from controller.goal import wrap_pi as wrap_pi  # re-exported: the one wrap-to-π (codecs import it from here)
from controller.messages import RANGE_MAX_CM, HeadingReading, PositionFix, Reading, Sonar, SonarReading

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


CONFIRM_FRAMES: Final = 10
"""In-sequence frames from a new base before it replaces the old one (a reboot or a resync).

Ten frames on schedule are one second of a 100 ms sender: a genuine reboot costs one second of
STOP, and a delayed or replayed stream would have to run steadily, on schedule, for a full second
to pass for a new base. The bench's fault windows (delay, reorder) are shorter than that."""

LATE_TICKS: Final = 1
"""How many ticks a frame may arrive behind its counter's schedule: it is sent during a period and
polled at its end, and in real time one period of jitter is normal."""


@dataclass(slots=True)
class _Track:
    """One key's counter state (five integers and a flag: what the C step keeps per key)."""

    last: int
    """The newest accepted counter."""
    due: int
    """When ``last`` was due, in receiver time (ticks × units per tick)."""
    base: int = 0
    """The candidate new base: the latest rejected frame's counter."""
    base_at: int = 0
    """When the candidate was due on its run's schedule (receiver time)."""
    run: int = 0
    """In-sequence frames from the candidate base so far (0: no candidate)."""
    base_backwards: bool = False
    """Whether the candidate base was behind the reference (a reboot) rather than late (a resync)."""


class CounterCheck(Generic[KeyT]):
    """Receiver side of a wrapping frame counter (alive counter, sequence number, timestamp), one per key.

    ``value`` is the sender's count of its own cycles (``units_per_tick`` counts per 100 ms tick:
    1 for an alive counter, the period in ms for ``time_boot_ms``), so it orders frames and, with
    the receiver's tick (``clock``), dates them. Against the newest accepted frame of its key a
    frame is rejected (:class:`FrameError`) when it is

    * ``<prefix>_repeat``: the same counter (a frozen or replaying sender, a duplicate);
    * ``<prefix>_backwards``: behind it, i.e. within the half window below (a reordered or
      delayed frame);
    * ``<prefix>_late`` (only with a ``clock``): more than :data:`LATE_TICKS` behind the schedule
      its counter implies (a delayed frame or a queued backlog that is ahead of the newest one
      in count but not in time), or too long after it for the counter to tell (half a window).

    An accepted frame moves the reference; one accepted late stays on the old schedule, so
    lateness never accumulates. A step other than one count is an event ``<prefix>_jump``
    (frames lost; the frame itself is good; not counted for timestamps). A rejected frame is a
    candidate new base: :data:`CONFIRM_FRAMES` in-sequence frames from it (each ahead of the
    previous one and, with a clock, on its run's schedule) replace the reference and are
    counted: ``"reboot"`` when the base was backwards, ``"resync"`` when it was late. With
    ``confirm=False`` (an authenticated freshness value) there is no such path: a rejected value
    stays rejected, whatever follows it.

    Call :meth:`check` only after every other check passed, so that a bad frame never moves the
    reference. Integer arithmetic only: the firmware's C step implements the same rule.
    """

    def __init__(
        self,
        modulus: int,
        prefix: str,
        events: Counter[str],
        *,
        clock: Callable[[], int] | None = None,
        units_per_tick: int = 1,
        count_jumps: bool = True,
        confirm: bool = True,
    ) -> None:
        if modulus < 4 or units_per_tick < 1:
            raise ValueError(
                f"counter modulus must be at least 4 and units_per_tick positive, got {modulus}, {units_per_tick}"
            )
        self.modulus = modulus
        self.half = modulus // 2
        self.prefix = prefix
        self.events = events
        self.clock = clock
        self.units = units_per_tick
        self.tolerance = LATE_TICKS * units_per_tick
        self.count_jumps = count_jumps
        self.confirm = confirm
        """False: never adopt a new base (a secured link's freshness value: only newer values pass, ever)."""
        self._tracks: dict[KeyT, _Track] = {}

    def last_accepted(self) -> dict[KeyT, int]:
        """The newest accepted counter of every key heard so far (what a receiver persists)."""
        return {key: track.last for key, track in self._tracks.items()}

    def restore(self, key: KeyT, value: int) -> None:
        """Take ``value`` as ``key``'s newest accepted counter, due now (a receiver restarting from its store)."""
        now = 0 if self.clock is None else self.clock() * self.units
        self._tracks[key] = _Track(value % self.modulus, now)

    def check(self, key: KeyT, value: int) -> None:
        """Accept ``value`` as the next counter of ``key``; raises :class:`FrameError` (see the class)."""
        now = 0 if self.clock is None else self.clock() * self.units
        track = self._tracks.get(key)
        if track is None:
            self._tracks[key] = _Track(value, now)
            return
        step = (value - track.last) % self.modulus
        if step == 0:
            raise FrameError(f"{self.prefix}_repeat", f"counter {value} repeated")
        reason = self._fault(track, step, now)
        if reason is None:
            if self.count_jumps and step != 1:
                self.events[f"{self.prefix}_jump"] += 1
            track.last, track.due, track.run = value, min(now, track.due + step), 0
        elif not self.confirm or not self._confirms(track, value, now, reason):
            raise FrameError(reason, f"counter {value} after {track.last}")

    def _fault(self, track: _Track, step: int, now: int) -> str | None:
        """Why a frame ``step`` counts after the newest accepted one is not current, or None."""
        if self.clock is not None and now - track.due >= self.half:
            return f"{self.prefix}_late"  # the count may have wrapped since: it cannot order this frame
        if step >= self.half:
            return f"{self.prefix}_backwards"
        if self.clock is not None and now - (track.due + step) > self.tolerance:
            return f"{self.prefix}_late"
        return None

    def _confirms(self, track: _Track, value: int, now: int, reason: str) -> bool:
        """Take a rejected frame as a candidate base; True when it completes the confirmation (adopted).

        In sequence means ahead of the previous candidate and, with a clock, neither early (old
        frames delivered at once) nor more than the tolerance behind the run's own schedule, which
        (as the reference's) does not move with lateness, so a drifting stream never confirms.
        """
        step = (value - track.base) % self.modulus
        lag = now - (track.base_at + step)
        if track.run and 0 < step < self.half and (self.clock is None or 0 <= lag <= self.tolerance):
            track.run += 1
            track.base_at += step
        else:
            track.run, track.base_backwards, track.base_at = 1, reason.endswith("_backwards"), now
        track.base = value
        if track.run < CONFIRM_FRAMES:
            return False
        self.events["reboot" if track.base_backwards else "resync"] += 1
        track.last, track.due, track.run = value, now, 0
        return True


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
        left, front, right = (RANGE_MAX_CM if r is None else r for r in self.ranges_cm)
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
    if events is not None and RANGE_MAX_CM in ranges_cm:
        events["range_invalid"] += sum(1 for r in ranges_cm if r == RANGE_MAX_CM)
    return [SonarReading(sonar, int(r)) for sonar, r in zip(_SONARS_IN_ORDER, ranges_cm, strict=True)]


def check_range_cm(value: int) -> int:
    """``value`` as a uint16 range; raises ``ValueError`` outside 0..65535 (or not an integer)."""
    if isinstance(value, bool) or not isinstance(value, int):
        raise ValueError(f"range must be an integer number of cm, got {value!r}")
    if not 0 <= value <= RANGE_MAX_CM:
        raise ValueError(f"range {value} cm outside 0..{RANGE_MAX_CM}")
    return value


def to_fixed(value: float, scale: float, lo: int, hi: int, what: str) -> int:
    """``round(value / scale)`` as an integer in ``[lo, hi]``; raises ``ValueError`` when it is not."""
    if not math.isfinite(value):
        raise ValueError(f"{what} must be finite, got {value!r}")
    raw = round(value / scale)
    if not lo <= raw <= hi:
        raise ValueError(f"{what} {value!r} outside the wire's range [{lo * scale}, {hi * scale}]")
    return raw

"""Sensor state: the latest reading of every sensor, the tick it arrived on, and whether it may be used.

The controller's freshness and failsafe contracts (``docs/ARCHITECTURE.md``, "Runtime contracts") as
data, with our reading where they are silent; :class:`SensorState` spells out the rules. A reading
belongs to the tick whose poll returned it and is *stale* at an age of ``stale_ticks`` ticks (default
3), so a sensor that goes silent stops the robot on the third silent tick; a sensor never heard from
is *missing*; a range, position or heading outside what it may be is *implausible*.

An implausible reading replaces the sensor's previous value: the latest thing
the sensor said is not usable, so the controller stops until a good reading
comes (or the bad one goes stale, which keeps it stopped). Nothing stale,
missing or implausible is ever returned by :meth:`SensorState.ranges_cm` for a
tick that :meth:`SensorState.evaluate` did not clear.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Final

from controller import failsafe
from controller.goal import MM_PER_M, position_mm, to_units, wrap_pi
from controller.messages import RANGE_MAX_CM, SONAR_MAX_CM, HeadingReading, PositionFix, Reading, Sonar, SonarReading

INVALID_RANGE_CM: Final = RANGE_MAX_CM
"""0xFFFF: "no measurement" on every link."""

DEFAULT_MAX_RANGE_CM: Final = SONAR_MAX_CM
"""The largest range a MaxBotix sonar of the family reports (its "nothing seen" value)."""

JUMP_CAP_MM: Final = 1 << 26
"""The jump allowance saturates here: farther than any two positions of the int24 mm box, and its square fits int64."""

_NEVER: Final = -(2**62)
"""Tick of a sensor never heard from (older than anything)."""

_SONARS: Final = tuple(Sonar)
_MISSING: Final = tuple(failsafe.sonar_reason(failsafe.SONAR_MISSING, s) for s in _SONARS)
_STALE: Final = tuple(failsafe.sonar_reason(failsafe.SONAR_STALE, s) for s in _SONARS)
_IMPLAUSIBLE: Final = tuple(failsafe.sonar_reason(failsafe.IMPLAUSIBLE_RANGE, s) for s in _SONARS)


@dataclass(frozen=True)
class SensorLimits:
    """What counts as fresh and plausible. Raises ``ValueError`` on construction when inconsistent."""

    stale_ticks: int = 3
    """A reading this many ticks old (or older) is stale."""
    min_range_cm: int = 0
    """Smallest plausible range (cm)."""
    max_range_cm: int = DEFAULT_MAX_RANGE_CM
    """Largest plausible range (cm); 0xFFFF is always invalid."""
    sonar_floor_cm: int = 0
    """The sonars' floor (cm): a plausible range at or below it means "this near or nearer" and is taken
    as 0 cm (blocked). 0: an ideal sensor (a 0 stays 0: nothing changes)."""
    workspace_ne_m: tuple[float, float, float, float] = (-1000.0, 1000.0, -1000.0, 1000.0)
    """(north_min, north_max, east_min, east_max) of plausible positions, metres."""
    max_speed_mps: float = 2.0
    """Fastest the robot can move; a fix farther than this allows from the last good one is implausible."""
    position_jump_margin_m: float = 0.1
    """Allowance for position noise on top of the speed bound."""
    period_s: float = 0.1
    """Tick period used to turn ticks into time for the speed bound."""
    require_position: bool = True
    """Stop without a usable position fix (set False for a sonar-only controller)."""
    require_heading: bool = True
    """Stop without a usable heading."""

    def __post_init__(self) -> None:
        if self.stale_ticks < 1:
            raise ValueError(f"stale_ticks must be at least 1, got {self.stale_ticks}")
        if not 0 <= self.min_range_cm <= self.max_range_cm:
            raise ValueError(f"need 0 <= min_range_cm <= max_range_cm, got {self.min_range_cm}, {self.max_range_cm}")
        if isinstance(self.sonar_floor_cm, bool) or not isinstance(self.sonar_floor_cm, int):
            raise ValueError(f"sonar_floor_cm must be whole cm, got {self.sonar_floor_cm!r}")
        if not 0 <= self.sonar_floor_cm < self.max_range_cm:
            raise ValueError(f"need 0 <= sonar_floor_cm < max_range_cm, got {self.sonar_floor_cm}, {self.max_range_cm}")
        n0, n1, e0, e1 = self.workspace_ne_m
        if not (all(math.isfinite(v) for v in self.workspace_ne_m) and n0 < n1 and e0 < e1):
            raise ValueError(f"workspace must be finite with min < max, got {self.workspace_ne_m}")
        position_mm(n0, e0), position_mm(n1, e1)  # inside the wire's int24 mm
        for name in ("max_speed_mps", "position_jump_margin_m", "period_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be finite and non-negative, got {value}")


class SensorState:
    """The latest reading of each sensor with its tick and validity; see the module docstring. The rules:

    * **Tick of arrival.** A reading belongs to the tick whose poll returned it.
      It really arrived some time during the previous period, so on tick ``k + n``
      a reading of tick ``k`` is between ``n`` and ``n + 1`` periods old.
    * **Staleness.** A reading is usable on the tick it arrived and the next
      ``stale_ticks - 1`` ticks; at an age of ``stale_ticks`` ticks (default 3) it
      is *stale*: it is then more than 3 periods (300 ms) old. So a sensor that goes
      silent stops the robot on the third silent tick. A sensor never heard from is
      *missing*.
    * **Ranges.** Whole cm as the links carry them. ``0xFFFF`` is the links'
      "invalid / no measurement" marker and is implausible, as is anything outside
      ``[min_range_cm, max_range_cm]``. A MaxBotix sonar that sees nothing reports
      its *maximum* range (e.g. 765 cm for the XL series), which is a plausible
      "far away", so the default maximum is 765 cm.
    * **Floor.** A MaxBotix sonar reports anything nearer than its floor as the floor
      (XL 20 cm, LV 15 cm, HRLV 30 cm), so a plausible range at or below
      ``sonar_floor_cm`` means "this near or nearer" and is used as 0 cm: blocked.
      The trace keeps what was received (:meth:`raw_ranges_cm`).
    * **Position.** In whole mm (rounded; the CAN and serial frames carry mm, so exactly what was
      sent), inside the configured workspace, and no farther from
      the last good fix than the robot can drive in the elapsed ticks
      (``max_speed_mps × period × ticks + position_jump_margin_m``). A rejected fix
      never becomes the reference, so a genuine relocation is accepted once the
      allowance has grown enough.
    * **Heading.** Finite; stored wrapped to (-π, π].
    """

    def __init__(self, limits: SensorLimits | None = None) -> None:
        self.limits = limits if limits is not None else SensorLimits()
        lim = self.limits
        self._stale = lim.stale_ticks
        self._rmin, self._rmax, self._floor = lim.min_range_cm, lim.max_range_cm, lim.sonar_floor_cm
        self._n0, self._e0 = position_mm(lim.workspace_ne_m[0], lim.workspace_ne_m[2])
        self._n1, self._e1 = position_mm(lim.workspace_ne_m[1], lim.workspace_ne_m[3])
        self._step_mm = to_units(lim.max_speed_mps * lim.period_s, MM_PER_M)
        self._margin_mm = to_units(lim.position_jump_margin_m, MM_PER_M)
        self._range: list[int] = [0, 0, 0]
        self._received: list[int] = [0, 0, 0]
        self._range_tick: list[int] = [_NEVER, _NEVER, _NEVER]
        self._range_ok: list[bool] = [False, False, False]
        self.position: tuple[float, float] | None = None
        """The latest fix received (good or not), for the trace."""
        self.position_mm: tuple[int, int] | None = None
        """The same in whole mm (None when not finite or beyond the wire's range): what the geometry uses."""
        self._position_tick = _NEVER
        self._position_ok = False
        self._good_fix: tuple[int, int, int] | None = None
        self.heading_rad: float | None = None
        """The latest heading received (wrapped when finite), for the trace."""
        self._heading_tick = _NEVER
        self._heading_ok = False
        self.rejected: Counter[str] = Counter()
        """Readings found implausible, by per-sensor reason (events, not ticks)."""

    # --- intake ------------------------------------------------------------------------------

    def update(self, readings: Iterable[Reading], tick: int) -> None:
        """Take the readings polled on ``tick``; the latest reading of a sensor wins."""
        for reading in readings:
            if type(reading) is SonarReading:
                self._take_range(reading, tick)
            elif type(reading) is PositionFix:
                self._take_position(reading, tick)
            elif type(reading) is HeadingReading:
                self._take_heading(reading, tick)

    def _take_range(self, reading: SonarReading, tick: int) -> None:
        index = int(reading.sonar)
        value = reading.range_cm
        ok = value != INVALID_RANGE_CM and self._rmin <= value <= self._rmax
        self._received[index] = value
        self._range[index] = 0 if ok and value <= self._floor else value
        self._range_tick[index] = tick
        self._range_ok[index] = ok
        if not ok:
            self.rejected[_IMPLAUSIBLE[index]] += 1

    def _take_position(self, fix: PositionFix, tick: int) -> None:
        self.position = (fix.north_m, fix.east_m)
        self._position_tick = tick
        try:
            north, east = self.position_mm = position_mm(fix.north_m, fix.east_m)
        except ValueError:  # not finite, or beyond any workspace
            self.position_mm, north, east = None, self._n1 + 1, self._e1 + 1
        ok = self._n0 <= north <= self._n1 and self._e0 <= east <= self._e1
        good = self._good_fix
        if ok and good is not None:  # squares of mm: exact integers, as in the C step
            allowed = min(self._step_mm * max(1, tick - good[2]) + self._margin_mm, JUMP_CAP_MM)
            d_north, d_east = north - good[0], east - good[1]
            ok = d_north * d_north + d_east * d_east <= allowed * allowed
        self._position_ok = ok
        if ok:
            self._good_fix = (north, east, tick)
        else:
            self.rejected[failsafe.IMPLAUSIBLE_POSITION] += 1

    def _take_heading(self, reading: HeadingReading, tick: int) -> None:
        heading = reading.heading_rad
        ok = math.isfinite(heading)
        self.heading_rad = wrap_pi(heading) if ok else heading
        self._heading_tick = tick
        self._heading_ok = ok
        if not ok:
            self.rejected[failsafe.IMPLAUSIBLE_HEADING] += 1

    # --- verdict -----------------------------------------------------------------------------

    def evaluate(self, tick: int) -> tuple[str, ...]:
        """Why the data may not be used on ``tick``: an empty tuple when every required sensor is good."""
        reasons: list[str] = []
        stale = self._stale
        for index in range(3):
            received = self._range_tick[index]
            if received == _NEVER:
                reasons.append(_MISSING[index])
            elif tick - received >= stale:
                reasons.append(_STALE[index])
            elif not self._range_ok[index]:
                reasons.append(_IMPLAUSIBLE[index])
        if self.limits.require_position:
            self._judge(reasons, tick, self._position_tick, self._position_ok, _POSITION_REASONS)
        if self.limits.require_heading:
            self._judge(reasons, tick, self._heading_tick, self._heading_ok, _HEADING_REASONS)
        return tuple(reasons)

    def _judge(self, reasons: list[str], tick: int, received: int, ok: bool, keys: tuple[str, str, str]) -> None:
        if received == _NEVER:
            reasons.append(keys[0])
        elif tick - received >= self._stale:
            reasons.append(keys[1])
        elif not ok:
            reasons.append(keys[2])

    def ranges_cm(self) -> tuple[int, int, int]:
        """The latest ranges (left, front, right), 0 for one at or below the floor; use only on a tick
        :meth:`evaluate` cleared."""
        r = self._range
        return (r[0], r[1], r[2])

    def raw_ranges_cm(self) -> tuple[int | None, int | None, int | None]:
        """The latest ranges as received (before the floor), ``None`` for a sonar never heard from (for
        the trace)."""
        r, t = self._received, self._range_tick
        return (
            None if t[0] == _NEVER else r[0],
            None if t[1] == _NEVER else r[1],
            None if t[2] == _NEVER else r[2],
        )

    def position_usable(self, tick: int) -> bool:
        """A fresh, plausible fix is there (for a controller that does not require one)."""
        return self._position_ok and tick - self._position_tick < self._stale

    def heading_usable(self, tick: int) -> bool:
        return self._heading_ok and tick - self._heading_tick < self._stale

    def ages(self, tick: int) -> tuple[int | None, int | None, int | None, int | None, int | None]:
        """Ticks since each sensor was last heard: (left, front, right, position, heading); None = never."""
        t = self._range_tick

        def age(received: int) -> int | None:
            return None if received == _NEVER else tick - received

        return (age(t[0]), age(t[1]), age(t[2]), age(self._position_tick), age(self._heading_tick))


_POSITION_REASONS: Final = (failsafe.POSITION_MISSING, failsafe.POSITION_STALE, failsafe.IMPLAUSIBLE_POSITION)
_HEADING_REASONS: Final = (failsafe.HEADING_MISSING, failsafe.HEADING_STALE, failsafe.IMPLAUSIBLE_HEADING)

"""Goal seeking and arbitration, in the firmware's integer arithmetic.

Frame: local North-East, north = x, east = y; heading and steering clockwise from north
(``docs/ARCHITECTURE.md``, "Units at the boundary"). The goal's distance is ``E = √(Δnorth² + Δeast²)``,
its bearing ``φ = atan2(Δeast, Δnorth)`` (the clockwise-from-north angle), and the steering the heading
error ``φ − heading`` wrapped to (−180°, 180°] (exactly opposite is +180, a right turn, like the table's
class 7), rate-limited by :func:`limit_step`. Steering commands are *relative* turn set-points in
[−180, 180], so the step is their plain difference (no wrap). Arrival (``E < arrival_radius_m``)
latches until the goal is set again (:class:`GoalSeeker`).

Positions, angles and steering are integers (mm, 1e-4 rad, centidegrees; "integer geometry" below), so
the C step ``export/c/src/pqlf_controller.c`` gives the same bytes; the float functions (``goal_bearing_rad``,
``wrap_deg``) serve the float baselines only. :func:`arbitrate`: the table decides *whether* a sonar is
blocked, the policy *which* manoeuvre. :func:`wrap_pi` is the controller's one wrap-to-π, (−π, π].
"""

from __future__ import annotations

import math
from typing import Final, TypeVar

import numpy as np
from numpy.typing import NDArray

from controller.steering import CLEAR_CLASS, STEERING_TABLE
from controller.units import round_half_away

NumberT = TypeVar("NumberT", int, float)
POLICY_CLEAR_WHILE_BLOCKED: Final = "policy_clear_while_blocked"
POLICY_MANOEUVRE_WHILE_CLEAR: Final = "policy_manoeuvre_while_clear"

TABLE_ANGLE_DEG: Final[tuple[float, ...]] = tuple(
    0.0 if row.steering_deg is None else float(row.steering_deg) for row in STEERING_TABLE
)
"""Steering angle of each class (class 0 has none: 0.0 here, the controller steers to the goal)."""
TABLE_ANGLE_CDEG: Final[tuple[int, ...]] = tuple(round(angle * 100) for angle in TABLE_ANGLE_DEG)
"""The same in centidegrees, what the executor commands."""

_CLASS_BY_BITS: Final[tuple[int, ...]] = tuple(
    next(row.class_id for row in STEERING_TABLE if row.blocked == (bool(b & 4), bool(b & 2), bool(b & 1)))
    for b in range(8)
)


def table_class(left_cm: float, front_cm: float, right_cm: float, threshold_cm: float) -> int:
    """The table's class for three plausible ranges (the fast, unchecked form of ``steering.classify``)."""
    bits = (4 if left_cm < threshold_cm else 0) | (2 if front_cm < threshold_cm else 0)
    return _CLASS_BY_BITS[bits | (1 if right_cm < threshold_cm else 0)]


def goal_bearing_rad(north_m: float, east_m: float, goal_ne: tuple[float, float]) -> float:
    """φ in float: radians clockwise from north, in (−π, π] (the float baselines; the controller uses
    :func:`goal_geometry`)."""
    return math.atan2(goal_ne[1] - east_m, goal_ne[0] - north_m)


def wrap_deg(angle_deg: float) -> float:
    """``angle_deg`` wrapped to (−180, 180]."""
    wrapped = angle_deg % 360.0
    return wrapped - 360.0 if wrapped > 180.0 else wrapped


def relative_bearing_rad(bearing_rad: float, heading_rad: float) -> float:
    """The goal's direction relative to the heading, clockwise-positive, radians in (−π, π]."""
    return wrap_pi(bearing_rad - heading_rad)


def wrap_pi(angle_rad: float) -> float:
    """``angle_rad`` wrapped to (−π, π]; exact (the identity) for an angle already in range.

    The one wrap-to-π of the project (``sim_stub.geometry.wrap_angle`` is its copy, held equal by a test).
    """
    wrapped = math.fmod(angle_rad, math.tau)
    if wrapped > math.pi:
        return wrapped - math.tau
    if wrapped <= -math.pi:
        return wrapped + math.tau
    return wrapped


# --- integer geometry: the firmware's arithmetic, held equal to export/c/src/pqlf_controller.c -------------
#
# Positions in whole mm (the wire's unit; position_mm), angles in 1e-4 rad with π = 31416 units (so the
# circle is exactly 62832 units and wrapping is exact), E = isqrt of the squared mm (floored, so E < r is
# exact), atan2 by octant reduction and a 257-entry atan table linearly interpolated at 1/65536 of the
# ratio (within 1.2 units of the true angle), steering in centidegrees (the wire's 0.01°; π ↦ 18000
# exactly), division rounded half away from zero.

MM_PER_M: Final = 1000
"""Positions in whole mm, as the CAN and serial frames carry them."""
ANGLE_PER_RAD: Final = 10_000
"""Angles (heading, bearing) in units of 1e-4 rad, the CAN heading's unit."""
PI_UNITS: Final = 31_416
"""π in angle units (round(π·1e4)); the integer circle is 2·PI_UNITS units, so wrapping is exact."""
TAU_UNITS: Final = 2 * PI_UNITS
CDEG_PER_PI: Final = 18_000
"""Steering in centidegrees (the wire's 0.01°): PI_UNITS ↦ 18000 exactly."""
ATAN_STEPS: Final = 256
ATAN_TABLE: Final[tuple[int, ...]] = tuple(round(math.atan(i / ATAN_STEPS) * ANGLE_PER_RAD) for i in range(257))
"""atan(i/256) in angle units, i = 0..256 (ATAN_TABLE[256] = PI_UNITS/4), linearly interpolated."""


def to_units(value: float, per_unit: int) -> int:
    """``value · per_unit`` rounded half away from zero (C ``lround``); raises ``ValueError`` if not finite."""
    return round_half_away(value * per_unit)


def div_round(numerator: int, denominator: int) -> int:
    """``numerator / denominator`` (denominator > 0) rounded half away from zero, as the C step divides."""
    quotient = (2 * abs(numerator) + denominator) // (2 * denominator)
    return -quotient if numerator < 0 else quotient


def wrap_units(angle: int) -> int:
    """An integer angle wrapped to (−PI_UNITS, PI_UNITS]."""
    wrapped = angle % TAU_UNITS
    return wrapped - TAU_UNITS if wrapped > PI_UNITS else wrapped


def heading_units(heading_rad: float) -> int:
    """A finite heading in angle units, wrapped; the float wrap first keeps any float in range."""
    return wrap_units(to_units(wrap_pi(heading_rad), ANGLE_PER_RAD))


def _atan_ratio(num: int, den: int) -> int:
    """atan(num/den) in angle units for 0 <= num <= den, den > 0: a 1/65536 ratio into the table."""
    ratio = (num << 16) // den
    index, frac = ratio >> 8, ratio & 0xFF
    if index == ATAN_STEPS:
        return ATAN_TABLE[ATAN_STEPS]
    low = ATAN_TABLE[index]
    return low + (((ATAN_TABLE[index + 1] - low) * frac + 128) >> 8)


def atan2_units(y: int, x: int) -> int:
    """atan2(y, x) in angle units, in [−PI_UNITS, PI_UNITS] (within 1.2 units); 0 for (0, 0) like ``math.atan2``."""
    ay, ax = abs(y), abs(x)
    if ay == 0 and ax == 0:
        return 0
    angle = _atan_ratio(ay, ax) if ay <= ax else PI_UNITS // 2 - _atan_ratio(ax, ay)
    if x < 0:
        angle = PI_UNITS - angle
    return -angle if y < 0 else angle


def goal_geometry(north_mm: int, east_mm: int, heading: int, goal_mm: tuple[int, int]) -> tuple[int, int]:
    """(E in mm, floored; the goal's bearing relative to ``heading``, clockwise +, angle units, wrapped).

    Bearing φ = atan2(east difference, north difference), clockwise from north.
    """
    d_north, d_east = goal_mm[0] - north_mm, goal_mm[1] - east_mm
    distance = math.isqrt(d_north * d_north + d_east * d_east)
    return distance, wrap_units(atan2_units(d_east, d_north) - heading)


def units_to_cdeg(angle: int) -> int:
    """An angle in units as centidegrees, rounded half away (PI_UNITS ↦ 18000)."""
    return div_round(angle * CDEG_PER_PI, PI_UNITS)


def limit_step(target: NumberT, previous: NumberT, max_step: NumberT | None) -> NumberT:
    """``target`` moved from ``previous`` by at most ``max_step`` (None = no limit); centidegrees in the
    controller, float degrees in the baselines."""
    if max_step is None:
        return target
    if target > previous + max_step:
        return previous + max_step
    if target < previous - max_step:
        return previous - max_step
    return target


def arbitrate(table_class_id: int, policy_class_id: int) -> tuple[int, str | None]:
    """The class to act on and the override counted, if any.

    The table decides *whether* a sonar is blocked (strictly below the threshold); the policy decides
    *which* manoeuvre. If any sonar is blocked the policy's class 1..7 is taken (Mode.AVOID, the table's
    angle). A policy that answers 0 ("clear") while a sonar is blocked is overruled by the table's own
    class (a learned model never drives into an obstacle the table sees), counted as
    ``"policy_clear_while_blocked"``. A policy that answers a manoeuvre while nothing is blocked is
    overruled by goal seeking, counted as ``"policy_manoeuvre_while_clear"``. :func:`arbitrate_many` is
    the same rule over arrays (training's batches); a test holds the two equal.

    ``table_class_id`` 0 means no sonar is blocked: the result is 0 (goal seeking).
    """
    if table_class_id == CLEAR_CLASS:
        if policy_class_id == CLEAR_CLASS:
            return CLEAR_CLASS, None
        return CLEAR_CLASS, POLICY_MANOEUVRE_WHILE_CLEAR
    if policy_class_id == CLEAR_CLASS:
        return table_class_id, POLICY_CLEAR_WHILE_BLOCKED
    return policy_class_id, None


def arbitrate_many(table_class_ids: NDArray[np.int64], policy_class_ids: NDArray[np.int64]) -> NDArray[np.int64]:
    """:func:`arbitrate`'s class for arrays of table and policy classes (no override counts)."""
    answer = np.where(policy_class_ids == CLEAR_CLASS, table_class_ids, policy_class_ids)
    result: NDArray[np.int64] = np.where(table_class_ids == CLEAR_CLASS, CLEAR_CLASS, answer)
    return result


POSITION_LIMIT_MM: Final = (1 << 23) - 1
"""Largest |north|, |east| a position may have: the CAN frame's int24 mm (keeps the C step's int64 exact)."""


def position_mm(north_m: float, east_m: float) -> tuple[int, int]:
    """A position in whole mm; raises ``ValueError`` when not finite or beyond :data:`POSITION_LIMIT_MM`."""
    north, east = to_units(north_m, MM_PER_M), to_units(east_m, MM_PER_M)
    if max(abs(north), abs(east)) > POSITION_LIMIT_MM:
        raise ValueError(f"position ({north_m}, {east_m}) m beyond ±{POSITION_LIMIT_MM / MM_PER_M} m")
    return north, east


class GoalSeeker:
    """The goal (mm) and the arrival latch.

    On arrival (``E < arrival_radius_m``) the controller stops on purpose (Mode.ARRIVED). Arrival latches
    until the goal is set again, so position noise at the edge of the radius cannot make the robot creep on.
    """

    def __init__(self, goal_ne: tuple[float, float], arrival_radius_m: float) -> None:
        if not (arrival_radius_m >= 0 and math.isfinite(arrival_radius_m)):
            raise ValueError(f"arrival radius must be finite and non-negative, got {arrival_radius_m}")
        self.arrival_radius_m = arrival_radius_m
        self.arrival_radius_mm = to_units(arrival_radius_m, MM_PER_M)
        self.goal_ne = goal_ne
        self.goal_mm = (0, 0)
        self.arrived = False
        self.set_goal(goal_ne)

    def set_goal(self, goal_ne: tuple[float, float]) -> None:
        """A new goal; clears the arrival latch. Raises ``ValueError`` for a goal not finite or off the wire."""
        north, east = float(goal_ne[0]), float(goal_ne[1])
        if not (math.isfinite(north) and math.isfinite(east)):
            raise ValueError(f"goal must be finite, got {goal_ne}")
        self.goal_mm = position_mm(north, east)
        self.goal_ne = (north, east)
        self.arrived = False

    def check_arrival(self, distance_mm: int | None) -> bool:
        """Latch and return arrival for this tick's distance E (None: unknown, never arrives)."""
        if distance_mm is not None and distance_mm < self.arrival_radius_mm:
            self.arrived = True
        return self.arrived

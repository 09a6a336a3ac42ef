"""Goal seeking and arbitration.

Frame: local North-East, north = x, east = y; heading and steering clockwise
from north (DESIGN.md). For the robot at (x1, y1) and the goal at (x2, y2):

* distance ``E = √((x2−x1)² + (y2−y1)²)``;
* bearing ``φ = atan2(y2−y1, x2−x1)`` — east difference over north difference,
  which is the clockwise-from-north angle of the goal;
* steering = heading error ``φ − heading`` in degrees, wrapped to (−180, 180]
  (exactly opposite is +180, a right turn, like the table's class 7), then
  rate-limited by :func:`limit_step` (``controller.execute`` applies it).
  Steering commands are *relative* turn set-points in [−180, 180], so the
  step is their plain difference (no wrap);
* arrival when ``E < arrival_radius_m``: the controller stops on purpose
  (Mode.ARRIVED). Arrival latches until the goal is set again, so position
  noise at the edge of the radius cannot make the robot creep on.

Arbitration (:func:`arbitrate`): the table decides *whether* a sonar is
blocked (strictly below the threshold); the policy decides *which* manoeuvre.
If any sonar is blocked the policy's class 1..7 is taken (Mode.AVOID, the
table's angle). A policy that answers 0 ("clear") while a sonar is blocked is
overruled by the table's own class (a learned model never drives into an
obstacle the table sees), counted as ``"policy_clear_while_blocked"``. A policy
that answers a manoeuvre while nothing is blocked is overruled by goal seeking,
counted as ``"policy_manoeuvre_while_clear"``. :func:`arbitrate_many` is the
same rule over arrays (training's batches); a test holds the two equal.

Angles: :func:`wrap_pi` is the one wrap-to-π of the controller, (−π, π].
"""

from __future__ import annotations

import math
from typing import Final

import numpy as np
from numpy.typing import NDArray

from controller.steering import CLEAR_CLASS, STEERING_TABLE

POLICY_CLEAR_WHILE_BLOCKED: Final = "policy_clear_while_blocked"
POLICY_MANOEUVRE_WHILE_CLEAR: Final = "policy_manoeuvre_while_clear"

TABLE_ANGLE_DEG: Final[tuple[float, ...]] = tuple(
    0.0 if row.steering_deg is None else float(row.steering_deg) for row in STEERING_TABLE
)
"""Steering angle of each class (class 0 has none: 0.0 here, the controller steers to the goal)."""

_CLASS_BY_BITS: Final[tuple[int, ...]] = tuple(
    next(row.class_id for row in STEERING_TABLE if row.blocked == (bool(b & 4), bool(b & 2), bool(b & 1)))
    for b in range(8)
)


def table_class(left_cm: float, front_cm: float, right_cm: float, threshold_cm: float) -> int:
    """The table's class for three plausible ranges (the fast, unchecked form of ``steering.classify``)."""
    bits = (4 if left_cm < threshold_cm else 0) | (2 if front_cm < threshold_cm else 0)
    return _CLASS_BY_BITS[bits | (1 if right_cm < threshold_cm else 0)]


def goal_distance_m(north_m: float, east_m: float, goal_ne: tuple[float, float]) -> float:
    """E: straight-line distance from the robot to the goal, metres."""
    return math.hypot(goal_ne[0] - north_m, goal_ne[1] - east_m)


def goal_bearing_rad(north_m: float, east_m: float, goal_ne: tuple[float, float]) -> float:
    """φ: direction of the goal, radians clockwise from north, in (−π, π]."""
    return math.atan2(goal_ne[1] - east_m, goal_ne[0] - north_m)


def wrap_deg(angle_deg: float) -> float:
    """``angle_deg`` wrapped to (−180, 180]."""
    wrapped = angle_deg % 360.0
    return wrapped - 360.0 if wrapped > 180.0 else wrapped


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


def relative_bearing_rad(bearing_rad: float, heading_rad: float) -> float:
    """The goal's direction relative to the heading, clockwise-positive, radians in (−π, π]."""
    return wrap_pi(bearing_rad - heading_rad)


def heading_error_deg(bearing_rad: float, heading_rad: float) -> float:
    """Clockwise turn from ``heading_rad`` to ``bearing_rad``, degrees in (−180, 180]."""
    return math.degrees(relative_bearing_rad(bearing_rad, heading_rad))


def limit_step(target_deg: float, previous_deg: float, max_step_deg: float | None) -> float:
    """``target_deg`` moved from ``previous_deg`` by at most ``max_step_deg`` (None = no limit)."""
    if max_step_deg is None:
        return target_deg
    if target_deg > previous_deg + max_step_deg:
        return previous_deg + max_step_deg
    if target_deg < previous_deg - max_step_deg:
        return previous_deg - max_step_deg
    return target_deg


def arbitrate(table_class_id: int, policy_class_id: int) -> tuple[int, str | None]:
    """The class to act on and the override counted, if any (see the module docstring).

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


class GoalSeeker:
    """The goal and the arrival latch."""

    def __init__(self, goal_ne: tuple[float, float], arrival_radius_m: float) -> None:
        if not (arrival_radius_m >= 0 and math.isfinite(arrival_radius_m)):
            raise ValueError(f"arrival radius must be finite and non-negative, got {arrival_radius_m}")
        self.arrival_radius_m = arrival_radius_m
        self.goal_ne = goal_ne
        self.arrived = False
        self.set_goal(goal_ne)

    def set_goal(self, goal_ne: tuple[float, float]) -> None:
        """A new goal; clears the arrival latch. Raises ``ValueError`` for a non-finite goal."""
        north, east = float(goal_ne[0]), float(goal_ne[1])
        if not (math.isfinite(north) and math.isfinite(east)):
            raise ValueError(f"goal must be finite, got {goal_ne}")
        self.goal_ne = (north, east)
        self.arrived = False

    def check_arrival(self, distance_m: float) -> bool:
        """Latch and return arrival for this tick's distance E."""
        if distance_m < self.arrival_radius_m:
            self.arrived = True
        return self.arrived

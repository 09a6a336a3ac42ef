"""How a decided class becomes a command: the one executor of the steering table's classes.

:func:`execute_class` is a pure function of (class, goal bearing, previous steering command, ranges,
:class:`Execution`) → (steering, speed). The controller's tick, training's Gymnasium wrapper
(``training.rl_common``) and so the evaluation all call it; nothing else turns a class into a command.

* class 0 (clear) steers by the goal bearing, moved from the previous command by at most
  ``max_steering_step_deg`` (30°) per tick, at ``forward_speed_mps``;
* classes 1–7 command the table's angle (``controller.goal.TABLE_ANGLE_DEG``), a turn at
  ``turn_speed_mps`` (0: on the spot; at 0.2 m/s a 90° turn would sweep a 0.36 m circle into what the
  sonars saw at 20 cm), the corridor class (0°) at ``avoid_speed_mps`` and centred (:func:`centring_cdeg`):
  driven straight, a corridor entered at an angle closes on one side until contact;
* every command, a manoeuvre's too, is the "previous" of the next goal step.

Integer arithmetic throughout (bearing in 1e-4 rad, steering in centidegrees, speeds in mm/s), as the C step.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property
from typing import Final

from controller.goal import MM_PER_M, TABLE_ANGLE_CDEG, limit_step, to_units, units_to_cdeg
from controller.steering import CLEAR_CLASS, NUM_CLASSES

DEFAULT_SPEED_MPS: Final = 0.2
"""Forward speed while goal seeking (the paper's 0.2 m/s)."""
DEFAULT_TURN_SPEED_MPS: Final = 0.0
DEFAULT_STEERING_STEP_DEG: Final = 30.0
DEFAULT_CENTRING_CDEG_PER_CM: Final = 200
"""Corridor centring gain: 2° of steering per cm of (right − left); chosen on development seeds only
(``docs/PQLF_RECORD.md``: 0.5, 1, 2, 3 and 4° per cm tried)."""
DEFAULT_CENTRING_RANGE_CM: Final = 20
"""Ranges count for centring up to this (the blocked threshold): a side beyond it is as far as this."""
DEFAULT_CENTRING_MAX_CDEG: Final = 3000
"""The largest centring command either way (30°, as the goal step's limit per tick)."""
MAX_CENTRING_CDEG: Final = 18_000
"""Bound of the centring gain and limit (180°); with a range of at most 65 535 cm no product overflows 32 bits."""
SPEED_LIMIT_MPS: Final = 32.767
"""Fastest commandable speed: the wire's int16 mm/s."""


@dataclass(frozen=True)
class Execution:
    """How classes are executed. Raises ``ValueError`` for a negative or non-finite speed or step."""

    forward_speed_mps: float = DEFAULT_SPEED_MPS
    avoid_speed_mps: float | None = None
    """Speed of a manoeuvre that drives straight on (the corridor class); None = ``forward_speed_mps``."""
    turn_speed_mps: float = DEFAULT_TURN_SPEED_MPS
    """Speed of a manoeuvre that turns (steering ≠ 0°); 0 turns on the spot."""
    max_steering_step_deg: float | None = DEFAULT_STEERING_STEP_DEG
    """Largest change of the goal-seeking command per tick; None = unlimited."""
    centring_cdeg_per_cm: int = DEFAULT_CENTRING_CDEG_PER_CM
    """Corridor class: centidegrees of steering per cm of (right − left); 0 = straight on."""
    centring_range_cm: int = DEFAULT_CENTRING_RANGE_CM
    """Corridor class: a range counts for centring up to this many cm."""
    centring_max_cdeg: int = DEFAULT_CENTRING_MAX_CDEG
    """Corridor class: the centring command's limit either way, centidegrees."""

    def __post_init__(self) -> None:
        speeds = (self.forward_speed_mps, self.avoid_speed, self.turn_speed_mps)
        if not all(math.isfinite(v) and 0 <= v <= SPEED_LIMIT_MPS for v in speeds):
            raise ValueError(f"speeds must be finite and in [0, {SPEED_LIMIT_MPS}] m/s, got {speeds}")
        step = self.max_steering_step_deg
        if step is not None and not (math.isfinite(step) and step > 0):
            raise ValueError(f"max steering step must be positive (or None), got {step}")
        centring = (self.centring_cdeg_per_cm, self.centring_range_cm, self.centring_max_cdeg)
        bounds = (MAX_CENTRING_CDEG, 0xFFFF, MAX_CENTRING_CDEG)
        if not all(
            isinstance(v, int) and not isinstance(v, bool) and 0 <= v <= b
            for v, b in zip(centring, bounds, strict=True)
        ):
            raise ValueError(f"centring gain, range and limit must be whole numbers in [0, {bounds}], got {centring}")

    @property
    def avoid_speed(self) -> float:
        return self.forward_speed_mps if self.avoid_speed_mps is None else self.avoid_speed_mps

    @cached_property
    def speeds_mmps(self) -> tuple[int, int, int]:
        """(forward, avoid, turn) in mm/s, the wire's unit."""
        return (
            to_units(self.forward_speed_mps, MM_PER_M),
            to_units(self.avoid_speed, MM_PER_M),
            to_units(self.turn_speed_mps, MM_PER_M),
        )

    @cached_property
    def step_cdeg(self) -> int | None:
        step = self.max_steering_step_deg
        return None if step is None else to_units(step, 100)


def execute_class(
    class_id: int, bearing: int, previous_cdeg: int, ranges_cm: tuple[int, int, int], execution: Execution
) -> tuple[int, int]:
    """(steering cdeg, speed mm/s) for ``class_id`` (module docstring); ``bearing`` in angle units
    (``controller.goal.ANGLE_PER_RAD``), ``ranges_cm`` the (left, front, right) the class was decided on.
    Raises ``ValueError`` outside 0..7."""
    forward, avoid, turn = execution.speeds_mmps
    if class_id == CLEAR_CLASS:
        return limit_step(units_to_cdeg(bearing), previous_cdeg, execution.step_cdeg), forward
    if not 0 < class_id < NUM_CLASSES:
        raise ValueError(f"class id {class_id} outside 0..{NUM_CLASSES - 1}")
    angle = TABLE_ANGLE_CDEG[class_id]
    if angle:
        return angle, turn
    return centring_cdeg(ranges_cm, execution), avoid


def centring_cdeg(ranges_cm: tuple[int, int, int], execution: Execution) -> int:
    """The corridor class's steering: toward the wider side, ``gain`` cdeg per cm of (right − left),
    each side counted up to ``centring_range_cm``, limited to ``± centring_max_cdeg`` (positive = clockwise =
    right, away from a nearer left). 0 (the table's 0°) when both sides read the same; a gain of 0 is the
    paper's literal straight on."""
    span, limit = execution.centring_range_cm, execution.centring_max_cdeg
    steering = execution.centring_cdeg_per_cm * (min(ranges_cm[2], span) - min(ranges_cm[0], span))
    return max(-limit, min(limit, steering))

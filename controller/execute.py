"""How a decided class becomes a command: the one executor of the steering table's classes.

:func:`execute_class` is a pure function of (class, goal bearing, previous
steering command, :class:`Execution`) → (steering degrees clockwise, speed m/s).
The controller's tick, training's Gymnasium wrapper (``training.rl_common``)
and so the evaluation (which runs the controller) all call it; nothing else
turns a class into a command.

* class 0 (clear) steers by the goal bearing, moved from the previous command
  by at most ``max_steering_step_deg`` (30°) per tick, at ``forward_speed_mps``;
* classes 1–7 command the table's angle (``controller.goal.TABLE_ANGLE_DEG``).
  One that turns does so at ``turn_speed_mps`` (0: on the spot; at 0.2 m/s a 90°
  turn would sweep a 0.36 m circle into what the sonars saw at 20 cm); the
  corridor class (0°) drives on at ``avoid_speed_mps`` (None: ``forward_speed_mps``);
* every command, a manoeuvre's too, is the "previous" of the next goal step.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Final

from controller.goal import TABLE_ANGLE_DEG, limit_step
from controller.steering import CLEAR_CLASS, NUM_CLASSES

DEFAULT_SPEED_MPS: Final = 0.2
"""Forward speed while goal seeking (the paper's 0.2 m/s)."""
DEFAULT_TURN_SPEED_MPS: Final = 0.0
DEFAULT_STEERING_STEP_DEG: Final = 30.0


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

    def __post_init__(self) -> None:
        speeds = (self.forward_speed_mps, self.avoid_speed, self.turn_speed_mps)
        if not all(math.isfinite(v) and v >= 0 for v in speeds):
            raise ValueError(f"speeds must be finite and non-negative, got {speeds}")
        step = self.max_steering_step_deg
        if step is not None and not (math.isfinite(step) and step > 0):
            raise ValueError(f"max steering step must be positive (or None), got {step}")

    @property
    def avoid_speed(self) -> float:
        return self.forward_speed_mps if self.avoid_speed_mps is None else self.avoid_speed_mps


def execute_class(class_id: int, bearing_rad: float, previous_deg: float, execution: Execution) -> tuple[float, float]:
    """(steering deg, speed m/s) for ``class_id`` (module docstring). Raises ``ValueError`` outside 0..7."""
    if class_id == CLEAR_CLASS:
        steering = limit_step(math.degrees(bearing_rad), previous_deg, execution.max_steering_step_deg)
        return steering, execution.forward_speed_mps
    if not 0 < class_id < NUM_CLASSES:
        raise ValueError(f"class id {class_id} outside 0..{NUM_CLASSES - 1}")
    angle = TABLE_ANGLE_DEG[class_id]
    return angle, (execution.turn_speed_mps if angle else execution.avoid_speed)

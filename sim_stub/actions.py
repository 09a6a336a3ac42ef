"""The environment's eight actions: the classes of the paper's steering table.

``sim_stub`` may not import ``controller``, so the angles live here as plain
data. They mirror ``controller/steering.py``'s ``STEERING_TABLE`` (class id →
``steering_deg``); a test checks that the two agree.
"""

from __future__ import annotations

import math
from typing import Final

STEER_TO_GOAL: Final = 0
"""Class 0: no obstacle, steer to the goal (the heading error to the goal)."""

STEERING_ANGLES_DEG: Final[tuple[float | None, ...]] = (None, 90.0, 0.0, 90.0, 45.0, -45.0, -90.0, 180.0)
"""Steering per class, degrees clockwise; ``None`` = steer to the goal.

Mirrors controller/steering.py's STEERING_TABLE: 0 clear → goal, 1 front +90,
2 corridor 0, 3 left-front +90, 4 left +45, 5 right −45, 6 right-front −90,
7 all three 180.
"""

NUM_ACTIONS: Final = len(STEERING_ANGLES_DEG)


def action_steering_deg(action: int, goal_bearing_rad: float) -> float:
    """Steering (degrees clockwise) for ``action``, given the goal bearing relative to the heading (rad).

    Raises ``ValueError`` for an action outside 0..7.
    """
    if not 0 <= action < NUM_ACTIONS:
        raise ValueError(f"action {action} outside 0..{NUM_ACTIONS - 1}")
    angle = STEERING_ANGLES_DEG[action]
    return math.degrees(goal_bearing_rad) if angle is None else angle

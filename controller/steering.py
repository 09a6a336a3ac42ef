"""The seven-case steering table (the paper's Table 1), the single source of truth.

A sonar is *blocked* when its range is strictly below the threshold (20 cm by
default). Steering angles are degrees, positive = clockwise (turn right), as in
MAVLink/NED yaw. Class 0 ("clear") has no fixed angle: the controller steers to
the goal. Dataset labels, the C enum, the DBC value table and the docs are all
generated from or tested against :data:`STEERING_TABLE`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Final

import numpy as np
from numpy.typing import ArrayLike, NDArray

DEFAULT_THRESHOLD_CM: Final = 20.0
"""A range strictly below this is an obstacle (paper: 20 cm)."""


@dataclass(frozen=True)
class SteeringCase:
    """One row of the table."""

    class_id: int
    name: str
    blocked: tuple[bool, bool, bool]
    """Which sonars are blocked, in the order (left, front, right)."""
    steering_deg: int | None
    """Fixed manoeuvre in degrees clockwise; ``None`` means steer to the goal."""
    description: str


STEERING_TABLE: Final[tuple[SteeringCase, ...]] = (
    SteeringCase(0, "CLEAR", (False, False, False), None, "no obstacle: goal seeking"),
    SteeringCase(1, "FRONT", (False, True, False), 90, "front"),
    SteeringCase(2, "CORRIDOR", (True, False, True), 0, "corridor: left and right"),
    SteeringCase(3, "LEFT_FRONT", (True, True, False), 90, "left-front corner"),
    SteeringCase(4, "LEFT", (True, False, False), 45, "left"),
    SteeringCase(5, "RIGHT", (False, False, True), -45, "right"),
    SteeringCase(6, "RIGHT_FRONT", (False, True, True), -90, "right-front corner"),
    SteeringCase(7, "ALL_BLOCKED", (True, True, True), 180, "left, front and right"),
)

NUM_CLASSES: Final = len(STEERING_TABLE)
CLEAR_CLASS: Final = 0

_CLASS_BY_PATTERN: Final = {case.blocked: case.class_id for case in STEERING_TABLE}
# Lookup from the 3-bit pattern (L=4, F=2, R=1) to the class id, for vector code.
_CLASS_BY_BITS: Final = np.array(
    [_CLASS_BY_PATTERN[(bool(b & 4), bool(b & 2), bool(b & 1))] for b in range(8)], dtype=np.int64
)


def _check_threshold(threshold_cm: float) -> float:
    if isinstance(threshold_cm, bool) or not isinstance(threshold_cm, int | float | np.number):
        raise ValueError(f"threshold must be a number, got {type(threshold_cm).__name__}")
    value = float(threshold_cm)
    if not math.isfinite(value) or value <= 0:
        raise ValueError(f"threshold must be finite and positive, got {threshold_cm!r}")
    return value


def _check_ranges(ranges_cm: ArrayLike) -> NDArray[np.float64]:
    """Ranges as a float array of shape (..., 3); raises ``ValueError`` on bad input."""
    if isinstance(ranges_cm, str | bytes) or ranges_cm is None:
        raise ValueError(f"ranges must be numbers, got {type(ranges_cm).__name__}")
    try:
        array = np.asarray(ranges_cm)
    except (TypeError, ValueError) as error:  # ragged nesting
        raise ValueError(f"ranges must be a (…, 3) array of numbers: {error}") from error
    if array.dtype == np.bool_ or not (
        np.issubdtype(array.dtype, np.integer) or np.issubdtype(array.dtype, np.floating)
    ):
        raise ValueError(f"ranges must be numbers, got dtype {array.dtype}")
    if array.ndim == 0 or array.shape[-1] != 3:
        raise ValueError(f"ranges must have shape (..., 3) for (left, front, right), got {array.shape}")
    values = array.astype(np.float64)
    if not np.all(np.isfinite(values)):
        raise ValueError("ranges must be finite (no NaN or infinity)")
    if np.any(values < 0):
        raise ValueError("ranges must not be negative")
    return values


def classify(ranges_cm: Sequence[float] | ArrayLike, threshold_cm: float = DEFAULT_THRESHOLD_CM) -> int:
    """The class id for one reading ``(left, front, right)`` in cm.

    Raises ``ValueError`` for anything but three finite, non-negative numbers.
    """
    values = _check_ranges(ranges_cm)
    if values.shape != (3,):
        raise ValueError(f"classify takes one reading of shape (3,), got {values.shape}")
    return int(classify_many(values, threshold_cm)[()])


def classify_many(ranges_cm: ArrayLike, threshold_cm: float = DEFAULT_THRESHOLD_CM) -> NDArray[np.int64]:
    """Class ids for readings of shape (..., 3); the vector form of :func:`classify`."""
    threshold = _check_threshold(threshold_cm)
    values = _check_ranges(ranges_cm)
    blocked = values < threshold
    bits = blocked[..., 0] * 4 + blocked[..., 1] * 2 + blocked[..., 2] * 1
    result: NDArray[np.int64] = _CLASS_BY_BITS[bits]
    return result


def blocked_probabilities(p_blocked: float) -> NDArray[np.float64]:
    """Analytic class probabilities when each sonar is blocked independently with ``p_blocked``."""
    if not 0.0 <= p_blocked <= 1.0:
        raise ValueError(f"probability must be in [0, 1], got {p_blocked}")
    probs = np.zeros(NUM_CLASSES)
    for row in STEERING_TABLE:
        n_blocked = sum(row.blocked)
        probs[row.class_id] = p_blocked**n_blocked * (1 - p_blocked) ** (3 - n_blocked)
    return probs

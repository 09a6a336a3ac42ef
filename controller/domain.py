"""The firmware's finite input domain: every integer vector inside a model's clamp box.

The sonars send whole centimetres and the kernel clamps each input to its trained range, so a
classifier of the three ranges sees at most ``(high - low + 1)**3`` distinct inputs (101³ =
1,030,301 for [0, 100] cm): few enough to check every one against the table. Any reading
outside the box is clamped onto it, and the table's class does not change under that clamp
(the box reaches past the 20 cm edge), so the box is the whole input space.

Order: lexicographic, the first input slowest, as nested loops with the first input outermost
(the host runner's ``--domain`` mode enumerates in the same order).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Final

import numpy as np
from numpy.typing import NDArray

MAX_DOMAIN_POINTS: Final = 4_000_000
"""Largest box enumerated (about 100 MB of int64 points for three inputs)."""


def integer_box(low: Sequence[float], high: Sequence[float]) -> tuple[list[int], list[int]]:
    """``[ceil(low), floor(high)]`` per input: the integers inside a float range."""
    return [math.ceil(v) for v in low], [math.floor(v) for v in high]


def domain_size(low: Sequence[int], high: Sequence[int]) -> int:
    """Number of integer vectors in the box (0 when an input has no integer)."""
    return math.prod(max(hi - lo + 1, 0) for lo, hi in zip(low, high, strict=True))


def domain_points(low: Sequence[int], high: Sequence[int]) -> NDArray[np.int64]:
    """Every integer vector of the box, shape (n, inputs); raises ``ValueError`` beyond the limit."""
    size = domain_size(low, high)
    if not 0 < size <= MAX_DOMAIN_POINTS:
        raise ValueError(f"integer domain of {size} points is empty or above {MAX_DOMAIN_POINTS}")
    axes = [np.arange(lo, hi + 1, dtype=np.int64) for lo, hi in zip(low, high, strict=True)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1)
    points: NDArray[np.int64] = grid.reshape(-1, len(axes))
    return points

"""Integer units of the fixed-point model's inputs: what the firmware kernel sees instead of SI floats.

The float model and the ONNX graph take the observation as it is (ranges in cm, the goal's bearing in
rad, its distance in m). The integer kernel takes whole numbers, so the goal's two inputs get an integer
unit (:data:`INTEGER_INPUTS`: mrad and cm); the export folds the unit into the first layer (with the
[-1, 1] scaling) and renames the input, so every name carries its unit. The distance is in cm, not mm:
the kernel has one weight scale per layer, so an input's weight-rounding error grows with its integer
span (30 m is 3,000 cm but 30,000 mm), while 1 cm is still finer than the position fix.

:func:`to_integer` converts: ``value · per_unit`` rounded half away from zero (C99 ``lround``), clamped
to the model's integer box. In the controller the goal's two inputs come from its integer geometry
instead (1e-4 rad and mm, by ``div_round``: ``controller.policies.EXACT_GETTERS``), as the C step
converts them.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Final

ROUNDING: Final = "half-away-from-zero"
"""Rounding of a float input to its integer unit: as C99 ``lround``."""


@dataclass(frozen=True)
class IntegerInput:
    """How one float input of a model becomes an integer input of its fixed-point form."""

    float_name: str
    """Name in the float model and the observation (``goal_bearing_rad``)."""
    name: str
    """Name in ``fixed_point.json`` and the C header, unit included (``goal_bearing_mrad``)."""
    per_unit: int
    """Integer steps per float unit (1000 mrad per rad)."""
    meaning: str


INTEGER_INPUTS: Final = (
    IntegerInput("left_cm", "left_cm", 1, "left sonar range (uint16 from the sonar)"),
    IntegerInput("front_cm", "front_cm", 1, "front sonar range (uint16 from the sonar)"),
    IntegerInput("right_cm", "right_cm", 1, "right sonar range (uint16 from the sonar)"),
    IntegerInput("goal_bearing_rad", "goal_bearing_mrad", 1000, "goal bearing, clockwise +: lround(rad * 1000)"),
    IntegerInput("goal_distance_m", "goal_distance_cm", 100, "goal distance: lround(m * 100)"),
)
"""Every observation a model may take (``controller.policies.INPUT_GETTERS``) and its integer form:

==================  =====================  ========  ==========================================
observation         integer input (C, Q)   per unit  why this unit
==================  =====================  ========  ==========================================
left/front/right_cm left/front/right_cm    1         the sonar already sends whole cm (uint16)
goal_bearing_rad    goal_bearing_mrad      1000      0.057° steps; ±π fits int16 (±3141 after clamp)
goal_distance_m     goal_distance_cm       100       the sonars' unit; finer than the position fix
==================  =====================  ========  ==========================================

The bearing's span (6,283 mrad) costs little weight resolution because its weights are small. Names not in
the table keep their name and unit (:func:`integer_input`).
"""

_BY_FLOAT: Final = {entry.float_name: entry for entry in INTEGER_INPUTS}
_BY_INTEGER: Final = {entry.name: entry for entry in INTEGER_INPUTS}


def integer_input(float_name: str) -> IntegerInput:
    """The integer form of a float input; a name without an entry keeps its name (per unit 1)."""
    return _BY_FLOAT.get(float_name) or IntegerInput(float_name, float_name, 1, "")


def integer_names(float_names: Iterable[str]) -> tuple[str, ...]:
    return tuple(integer_input(name).name for name in float_names)


def from_integer_name(name: str) -> IntegerInput | None:
    """The table entry whose integer input is called ``name``, or ``None``."""
    return _BY_INTEGER.get(name)


def round_half_away(value: float) -> int:
    """Nearest integer, ties away from zero, exactly as C99 ``lround``; raises ``ValueError`` if not finite.

    ``floor(x + 0.5)`` would be wrong: the addition itself rounds (0.49999999999999994 + 0.5 == 1.0).
    ``value - trunc(value)`` is exact in binary floating point, so the tie test is too.
    """
    if not math.isfinite(value):
        raise ValueError(f"cannot round {value!r} to an integer")
    whole = math.trunc(value)
    if abs(value - whole) >= 0.5:
        whole += 1 if value > 0 else -1
    return whole


def to_integer(value: float, per_unit: int, low: int, high: int) -> int:
    """``value`` in the integer unit, clamped to ``[low, high]``; raises ``ValueError`` for NaN.

    ``value · per_unit`` in double precision, then **round half away from zero** — C99 ``lround`` — so
    mirrored bearings give mirrored integers (−x ↦ −n). The result is clamped to the model's integer box
    (the kernel clamps again; clamping first also keeps huge or infinite values out of int32).
    Clamping before rounding gives the same result as after (the bounds are integers and rounding
    is monotone) and keeps infinities out.
    """
    scaled = value * per_unit
    if math.isnan(scaled):
        raise ValueError("cannot convert NaN to an integer input")
    return round_half_away(min(max(scaled, low), high))

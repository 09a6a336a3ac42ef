"""Integer input units: the table, and rounding half away from zero exactly (as C99 lround)."""

from __future__ import annotations

import math
from fractions import Fraction

import pytest
from hypothesis import given
from hypothesis import strategies as st

from controller.policies import INPUT_GETTERS, PQLF_INPUTS
from controller.units import (
    INTEGER_INPUTS,
    from_integer_name,
    integer_input,
    integer_names,
    round_half_away,
    to_integer,
)


def exact_half_away(value: float) -> int:
    exact = Fraction(value)
    magnitude = math.floor(abs(exact) + Fraction(1, 2))
    return magnitude if exact >= 0 else -magnitude


@given(st.floats(allow_nan=False, allow_infinity=False, min_value=-(2.0**62), max_value=2.0**62))
def test_round_half_away_is_exact(value):
    assert round_half_away(value) == exact_half_away(value)


@pytest.mark.parametrize(
    "value, expected",
    [(0.5, 1), (-0.5, -1), (1.5, 2), (2.5, 3), (-2.5, -3), (0.49999999999999994, 0), (-0.49999999999999994, 0)],
)
def test_ties_go_away_from_zero_and_nothing_else_does(value, expected):
    assert round_half_away(value) == expected


def test_non_finite_values_are_refused_or_clamped():
    for value in (math.nan, math.inf, -math.inf):
        with pytest.raises(ValueError):
            round_half_away(value)
    assert to_integer(math.inf, 100, 0, 3000) == 3000
    assert to_integer(-math.inf, 1000, -3141, 3141) == -3141
    assert to_integer(math.pi, 1000, -3141, 3141) == 3141
    with pytest.raises(ValueError, match="NaN"):
        to_integer(math.nan, 1000, -3141, 3141)


def test_the_table_covers_every_observation_and_names_carry_their_unit():
    assert {entry.float_name for entry in INTEGER_INPUTS} == set(INPUT_GETTERS)
    assert integer_names(PQLF_INPUTS) == ("left_cm", "front_cm", "right_cm", "goal_bearing_mrad", "goal_distance_cm")
    assert from_integer_name("goal_distance_cm").per_unit == 100
    assert from_integer_name("goal_distance_m") is None
    assert integer_input("x0").name == "x0" and integer_input("x0").per_unit == 1

"""Goal seeking math (North-East frame, clockwise angles), the per-tick limit, arrival, arbitration."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from controller.goal import (
    ANGLE_PER_RAD,
    PI_UNITS,
    POLICY_CLEAR_WHILE_BLOCKED,
    POLICY_MANOEUVRE_WHILE_CLEAR,
    TABLE_ANGLE_DEG,
    TAU_UNITS,
    GoalSeeker,
    arbitrate,
    arbitrate_many,
    atan2_units,
    div_round,
    goal_geometry,
    heading_units,
    limit_step,
    position_mm,
    table_class,
    to_units,
    units_to_cdeg,
    wrap_deg,
    wrap_pi,
    wrap_units,
)
from controller.steering import STEERING_TABLE, classify


def test_distance_is_euclidean_in_whole_mm():
    assert goal_geometry(1000, 2000, 0, (4000, 6000))[0] == 5000
    assert goal_geometry(3000, 3000, 0, (3000, 3000)) == (0, 0)
    assert goal_geometry(0, 0, 0, (1, 1))[0] == 1  # floored: arrival d < r is exact for an integer radius


@pytest.mark.parametrize(
    ("goal", "bearing_deg"),
    [((5.0, 0.0), 0.0), ((0.0, 5.0), 90.0), ((0.0, -5.0), -90.0), ((-5.0, 0.0), 180.0), ((1.0, 1.0), 45.0)],
    ids=["north", "east", "west", "south", "north-east"],
)
def test_bearing_is_clockwise_from_north(goal, bearing_deg):
    _, bearing = goal_geometry(0, 0, 0, position_mm(*goal))
    assert units_to_cdeg(bearing) == round(bearing_deg * 100)


@pytest.mark.parametrize(
    ("goal", "heading_deg", "error_deg"),
    [
        ((1.0, 1.0), 0.0, 45.0),  # goal to the right: turn right (positive)
        ((1.0, -1.0), 0.0, -45.0),  # goal to the left: turn left (negative)
        ((0.0, 1.0), 90.0, 0.0),  # facing it
        ((-1.0, 0.0), 0.0, 180.0),  # behind: +180, a right turn, like class 7
        ((-1.0, -0.001), 0.0, -179.94),
    ],
)
def test_heading_error_both_sides(goal, heading_deg, error_deg):
    _, bearing = goal_geometry(0, 0, heading_units(math.radians(heading_deg)), position_mm(*goal))
    assert units_to_cdeg(bearing) == pytest.approx(error_deg * 100, abs=1)


@pytest.mark.parametrize(
    ("bearing_deg", "heading_deg", "error_deg"),
    [(-170.0, 170.0, 20.0), (170.0, -170.0, -20.0), (179.0, -179.0, -2.0), (10.0, 350.0, 20.0)],
)
def test_heading_error_wraps_around_180(bearing_deg, heading_deg, error_deg):
    goal = position_mm(math.cos(math.radians(bearing_deg)) * 100, math.sin(math.radians(bearing_deg)) * 100)
    _, bearing = goal_geometry(0, 0, heading_units(math.radians(heading_deg)), goal)
    assert units_to_cdeg(bearing) == pytest.approx(error_deg * 100, abs=1)


@given(st.integers(-(1 << 25), 1 << 25), st.integers(-(1 << 25), 1 << 25))
def test_integer_atan2_is_within_one_unit(y, x):
    error = abs(atan2_units(y, x) - math.atan2(y, x) * ANGLE_PER_RAD)
    assert min(error, abs(error - TAU_UNITS)) <= 1.2  # table + interpolation; π is 31416 units
    assert -PI_UNITS <= atan2_units(y, x) <= PI_UNITS  # -π from a tiny negative y: goal_geometry wraps


@given(st.integers(-(1 << 20), 1 << 20))
def test_wrap_units_is_in_range_and_congruent(angle):
    wrapped = wrap_units(angle)
    assert -PI_UNITS < wrapped <= PI_UNITS and (wrapped - angle) % TAU_UNITS == 0


def test_wrap_edges_and_rounding():
    assert wrap_units(PI_UNITS) == PI_UNITS and wrap_units(-PI_UNITS) == PI_UNITS
    assert heading_units(3.1416) == heading_units(-3.1416) == PI_UNITS  # the CAN's ±31416 meet at +π
    assert units_to_cdeg(PI_UNITS) == 18000 and units_to_cdeg(-PI_UNITS) == -18000
    assert div_round(5, 10) == 1 and div_round(-5, 10) == -1 and div_round(4, 10) == 0
    assert to_units(0.0005, 1000) == 1 and to_units(-0.0005, 1000) == -1
    with pytest.raises(ValueError):
        position_mm(math.nan, 0.0)
    with pytest.raises(ValueError):
        position_mm(9000.0, 0.0)  # beyond the int24 mm of the wire


def test_wrap_deg_edges():
    assert wrap_deg(180.0) == 180.0
    assert wrap_deg(-180.0) == 180.0
    assert wrap_deg(540.0) == 180.0
    assert wrap_deg(-190.0) == 170.0
    assert wrap_deg(0.0) == 0.0


def test_per_tick_limit():
    assert limit_step(9000, 0, 3000) == 3000
    assert limit_step(-17000, 17000, 3000) == 14000
    assert limit_step(90.0, 0.0, 30.0) == 30.0
    assert limit_step(-90.0, 0.0, 30.0) == -30.0
    assert limit_step(20.0, 0.0, 30.0) == 20.0
    assert limit_step(-170.0, 170.0, 30.0) == 140.0  # relative set-points: plain difference, no wrap
    assert limit_step(90.0, 0.0, None) == 90.0


def test_goal_steering_ramps_by_the_step():
    previous, out = 0.0, []
    for _ in range(4):
        previous = limit_step(90.0, previous, 30.0)
        out.append(previous)
    assert out == [30.0, 60.0, 90.0, 90.0]


def test_arrival_is_strict_and_latches_until_a_new_goal():
    seeker = GoalSeeker((0.0, 0.0), arrival_radius_m=0.5)
    assert not seeker.check_arrival(500)
    assert seeker.check_arrival(499)
    assert seeker.check_arrival(3000)  # latched
    assert seeker.check_arrival(None)
    seeker.set_goal((5.0, 5.0))
    assert seeker.goal_mm == (5000, 5000)
    assert not seeker.check_arrival(3000)
    assert not seeker.check_arrival(None)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"goal_ne": (math.nan, 0.0), "arrival_radius_m": 0.2},
        {"goal_ne": (0.0, 0.0), "arrival_radius_m": -1.0},
        {"goal_ne": (0.0, 0.0), "arrival_radius_m": math.inf},
    ],
)
def test_bad_goal_settings_raise(kwargs):
    with pytest.raises(ValueError):
        GoalSeeker(**kwargs)


@pytest.mark.parametrize("pattern", list(itertools.product([5, 19, 20, 21, 80], repeat=3)))
def test_fast_table_class_matches_the_table(pattern):
    assert table_class(*pattern, threshold_cm=20.0) == classify(pattern)


@given(st.tuples(*[st.integers(0, 800)] * 3), st.floats(1.0, 200.0))
def test_fast_table_class_matches_for_any_threshold(ranges, threshold):
    assert table_class(*ranges, threshold_cm=threshold) == classify(ranges, threshold)


def test_table_angles_come_from_the_table():
    assert TABLE_ANGLE_DEG == (0.0, 90.0, 0.0, 90.0, 45.0, -45.0, -90.0, 180.0)
    assert [r.steering_deg for r in STEERING_TABLE[1:]] == list(TABLE_ANGLE_DEG[1:])


@pytest.mark.parametrize(
    ("table", "policy", "expected"),
    [
        (0, 0, (0, None)),
        (0, 3, (0, POLICY_MANOEUVRE_WHILE_CLEAR)),
        (1, 1, (1, None)),
        (1, 6, (6, None)),  # blocked: the policy picks the manoeuvre
        (4, 0, (4, POLICY_CLEAR_WHILE_BLOCKED)),  # the table overrules "clear" while blocked
        (7, 0, (7, POLICY_CLEAR_WHILE_BLOCKED)),
    ],
)
def test_arbitration(table, policy, expected):
    assert arbitrate(table, policy) == expected


def test_vector_arbitration_is_the_rule():
    tables, policies = np.meshgrid(np.arange(8), np.arange(8), indexing="ij")
    many = arbitrate_many(tables.ravel(), policies.ravel())
    pairs = zip(tables.ravel().tolist(), policies.ravel().tolist(), strict=True)
    assert many.tolist() == [arbitrate(t, p)[0] for t, p in pairs]


def test_wrap_pi_is_exact_in_range_and_half_open():
    assert wrap_pi(math.pi) == math.pi and wrap_pi(-math.pi) == math.pi
    assert wrap_pi(-0.5) == -0.5 and wrap_pi(3.0) == 3.0
    assert wrap_pi(3 * math.pi / 2) == pytest.approx(-math.pi / 2)

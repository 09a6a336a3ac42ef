"""Goal seeking math (North-East frame, clockwise angles), the per-tick limit, arrival, arbitration."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from controller.goal import (
    POLICY_CLEAR_WHILE_BLOCKED,
    POLICY_MANOEUVRE_WHILE_CLEAR,
    TABLE_ANGLE_DEG,
    GoalSeeker,
    arbitrate,
    arbitrate_many,
    goal_bearing_rad,
    goal_distance_m,
    heading_error_deg,
    limit_step,
    table_class,
    wrap_deg,
    wrap_pi,
)
from controller.steering import STEERING_TABLE, classify


def test_distance_is_euclidean():
    assert goal_distance_m(1.0, 2.0, (4.0, 6.0)) == pytest.approx(5.0)
    assert goal_distance_m(3.0, 3.0, (3.0, 3.0)) == 0.0


@pytest.mark.parametrize(
    ("goal", "bearing_deg"),
    [((5.0, 0.0), 0.0), ((0.0, 5.0), 90.0), ((0.0, -5.0), -90.0), ((-5.0, 0.0), 180.0), ((1.0, 1.0), 45.0)],
    ids=["north", "east", "west", "south", "north-east"],
)
def test_bearing_is_clockwise_from_north(goal, bearing_deg):
    assert math.degrees(goal_bearing_rad(0.0, 0.0, goal)) == pytest.approx(bearing_deg)


@pytest.mark.parametrize(
    ("goal", "heading_deg", "error_deg"),
    [
        ((1.0, 1.0), 0.0, 45.0),  # goal to the right: turn right (positive)
        ((1.0, -1.0), 0.0, -45.0),  # goal to the left: turn left (negative)
        ((0.0, 1.0), 90.0, 0.0),  # facing it
        ((-1.0, 0.0), 0.0, 180.0),  # behind: +180, a right turn, like class 7
    ],
)
def test_heading_error_both_sides(goal, heading_deg, error_deg):
    bearing = goal_bearing_rad(0.0, 0.0, goal)
    assert heading_error_deg(bearing, math.radians(heading_deg)) == pytest.approx(error_deg)


@pytest.mark.parametrize(
    ("bearing_deg", "heading_deg", "error_deg"),
    [(-170.0, 170.0, 20.0), (170.0, -170.0, -20.0), (179.0, -179.0, -2.0), (10.0, 350.0, 20.0)],
)
def test_heading_error_wraps_around_180(bearing_deg, heading_deg, error_deg):
    assert heading_error_deg(math.radians(bearing_deg), math.radians(heading_deg)) == pytest.approx(error_deg)


@given(st.floats(-1e6, 1e6))
def test_wrap_deg_is_in_range_and_congruent(angle):
    wrapped = wrap_deg(angle)
    assert -180.0 < wrapped <= 180.0
    assert math.isclose(math.remainder(wrapped - angle, 360.0), 0.0, abs_tol=1e-6)


def test_wrap_deg_edges():
    assert wrap_deg(180.0) == 180.0
    assert wrap_deg(-180.0) == 180.0
    assert wrap_deg(540.0) == 180.0
    assert wrap_deg(-190.0) == 170.0
    assert wrap_deg(0.0) == 0.0


def test_per_tick_limit():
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
    assert not seeker.check_arrival(0.5)
    assert seeker.check_arrival(0.49)
    assert seeker.check_arrival(3.0)  # latched
    assert seeker.check_arrival(math.nan)
    seeker.set_goal((5.0, 5.0))
    assert not seeker.check_arrival(3.0)
    assert not seeker.check_arrival(math.nan)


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

"""The seven-case table: every row, the strict < 20 cm rule at its edges, and bad input."""

from __future__ import annotations

import math

import numpy as np
import pytest

from controller.steering import (
    STEERING_TABLE,
    blocked_probabilities,
    classify,
    classify_many,
)

NEAR, FAR = 5.0, 80.0


@pytest.mark.parametrize("row", STEERING_TABLE, ids=lambda r: r.name)
def test_every_row_is_reached_by_its_blocked_pattern(row):
    ranges = [NEAR if blocked else FAR for blocked in row.blocked]
    assert classify(ranges) == row.class_id


def test_table_matches_the_paper_and_design():
    expected = {
        0: ((False, False, False), None),
        1: ((False, True, False), 90),
        2: ((True, False, True), 0),
        3: ((True, True, False), 90),
        4: ((True, False, False), 45),
        5: ((False, False, True), -45),
        6: ((False, True, True), -90),
        7: ((True, True, True), 180),
    }
    assert {r.class_id: (r.blocked, r.steering_deg) for r in STEERING_TABLE} == expected
    assert [r.class_id for r in STEERING_TABLE] == list(range(8))
    assert len({r.blocked for r in STEERING_TABLE}) == 8  # every pattern exactly once


@pytest.mark.parametrize("sensor", [0, 1, 2])
@pytest.mark.parametrize(("value", "blocked"), [(19.99, True), (20.0, False), (20.01, False), (0.0, True)])
def test_threshold_is_strict(sensor, value, blocked):
    ranges = [FAR, FAR, FAR]
    ranges[sensor] = value
    pattern = tuple(i == sensor and blocked for i in range(3))
    expected = next(r.class_id for r in STEERING_TABLE if r.blocked == pattern)
    assert classify(ranges) == expected


def test_threshold_is_configurable():
    assert classify([25.0, FAR, FAR]) == 0
    assert classify([25.0, FAR, FAR], threshold_cm=30.0) == 4
    assert classify([30.0, FAR, FAR], threshold_cm=30.0) == 0


def test_vector_form_agrees_with_scalar_form():
    rng = np.random.default_rng(3)
    x = rng.uniform(0, 100, size=(500, 3))
    assert classify_many(x).tolist() == [classify(row) for row in x]
    assert classify_many(x.reshape(50, 10, 3)).shape == (50, 10)


def test_integer_ranges_are_accepted():
    assert classify([19, 20, 65535]) == 4
    assert classify(np.array([19, 19, 19], dtype=np.uint16)) == 7


@pytest.mark.parametrize(
    "bad",
    [
        [-1.0, 50.0, 50.0],
        [50.0, math.nan, 50.0],
        [50.0, 50.0, math.inf],
        [50.0, -math.inf, 50.0],
        [50.0, 50.0],
        [50.0, 50.0, 50.0, 50.0],
        [[50.0, 50.0, 50.0]],
        "50 50 50",
        b"abc",
        None,
        50.0,
        [50.0, "x", 50.0],
        [True, False, True],
        [[1, 2, 3], [4, 5]],
        {"left": 1},
    ],
)
def test_bad_input_raises_value_error(bad):
    with pytest.raises(ValueError):
        classify(bad)


@pytest.mark.parametrize("threshold", [0.0, -5.0, math.nan, math.inf, "20", None])
def test_bad_threshold_raises_value_error(threshold):
    with pytest.raises(ValueError):
        classify([1.0, 2.0, 3.0], threshold_cm=threshold)


def test_analytic_probabilities_sum_to_one():
    probs = blocked_probabilities(0.2)
    assert probs.sum() == pytest.approx(1.0)
    assert probs[0] == pytest.approx(0.512)
    assert probs[7] == pytest.approx(0.008)

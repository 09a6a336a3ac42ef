"""Sanity baseline: steer to the goal, turn away by the table — the maps and plant make Free 50 easy."""

from __future__ import annotations

import numpy as np

from .reactive import run_trials


def test_reactive_driver_succeeds_on_free_50():
    outcomes = run_trials("free", 50, range(30))
    success = np.mean([o.success for o in outcomes])
    assert success >= 0.9, f"reactive success on Free 50: {success:.0%}"
    assert all(o.ticks <= 1500 for o in outcomes if o.success)


def test_reactive_driver_gets_through_regular_and_random_100():
    for map_type in ("regular", "random"):
        outcomes = run_trials(map_type, 100, range(10))
        assert np.mean([o.success for o in outcomes]) >= 0.6, map_type

"""Deep copies of a mid-episode environment: they behave exactly like the original and are independent of it.

Training's rollouts run on ``copy.deepcopy(env)``; the copies share the immutable scenario, so these tests check
that nothing mutable is shared by accident.
"""

from __future__ import annotations

import copy
import math
import pickle
from typing import Any

import numpy as np
import pytest

from sim_stub import NavEnv


def _actions(seed: int, n: int) -> list[np.ndarray]:
    """Commands that turn, stop and drive (so the robot meets boxes and movers)."""
    rng = np.random.default_rng(seed)
    return [np.array([float(rng.uniform(-120.0, 120.0)), float(rng.choice([0.0, 0.2, 0.6]))]) for _ in range(n)]


def _run(env: NavEnv, actions: list[np.ndarray]) -> list[tuple[bytes, float, bool, bool, Any]]:
    out = []
    for action in actions:
        obs, reward, terminated, truncated, info = env.step(action)
        out.append((obs.tobytes(), reward, terminated, truncated, repr(sorted(info.items()))))
        if terminated or truncated:
            break
    return out


def _state(env: NavEnv) -> bytes:
    """Everything the environment holds (generators' states included)."""
    return pickle.dumps(env)


@pytest.mark.parametrize(("map_type", "n"), [("random", 100), ("regular", 150), ("free", 50)])
def test_a_copy_steps_like_the_original_and_leaves_it_alone(map_type: str, n: int) -> None:
    env = NavEnv(map_type, n, max_steps=400, terminate_on_collision=False)
    env.reset(seed=3)
    _run(env, _actions(1, 120))
    twin = copy.deepcopy(env)
    assert twin.scenario is env.scenario  # immutable, shared
    assert twin.plant is not env.plant and twin.plant is not None and env.plant is not None
    assert twin.plant.movers is not env.plant.movers
    before = _state(env)
    actions = _actions(2, 150)
    from_twin = _run(twin, actions)
    assert _state(env) == before  # stepping the copy changed nothing in the original
    twin_after = _state(twin)
    assert _run(env, actions) == from_twin  # the original, stepped alike, says the same
    assert _state(twin) == twin_after  # and stepping it changed nothing in the copy
    np.testing.assert_array_equal(env.plant.trajectory, twin.plant.trajectory)
    np.testing.assert_array_equal(env.plant.movers.positions, twin.plant.movers.positions)


def test_a_copy_of_a_fresh_env_and_of_a_copy() -> None:
    env = NavEnv("random", 50, max_steps=300)
    env.reset(seed=5)
    first = copy.deepcopy(env)
    second = copy.deepcopy(first)
    actions = [np.array([math.degrees(0.3 * ((-1) ** k)), 0.3]) for k in range(200)]
    assert _run(first, actions) == _run(second, actions) == _run(env, actions)

"""Training and evaluation see one plant: NavEnv executes a class exactly as the evaluation's navigators do."""

from __future__ import annotations

import numpy as np
import pytest

from controller.goal import arbitrate, table_class
from hil import baselines as bl
from hil.evaluate import drive
from sim_stub import NavEnv, Scenario


def scripted(seed: int) -> bl.ClassNavigator:
    """A navigator answering random classes (half of them "clear"), so every class and the override occur."""
    rng = np.random.default_rng(seed)
    return bl.ClassNavigator("scripted", lambda obs: int(rng.integers(8)) if rng.random() < 0.5 else 0)


def env_replay(scenario: Scenario, nav_seed: int, max_ticks: int) -> NavEnv:
    """The same decisions taken in NavEnv, through the controller's arbitration (as training does)."""
    env = NavEnv(max_steps=max_ticks)
    obs, _ = env.reset(options={"scenario": scenario, "sensor_seed": scenario.seed})
    rng = np.random.default_rng(nav_seed)
    for _ in range(max_ticks):
        chosen = int(rng.integers(8)) if rng.random() < 0.5 else 0
        table = table_class(*(float(v) for v in obs[:3]), 20.0)
        obs, _, terminated, truncated, _ = env.step(arbitrate(table, chosen)[0])
        if terminated or truncated:
            break
    return env


@pytest.mark.parametrize(("map_type", "seed"), [("regular", 3), ("random", 5), ("free", 1)])
def test_env_and_evaluation_drive_the_same_trajectory(map_type, seed):
    scenario = Scenario.generate(map_type, 100, seed)
    plant, _ = drive(scenario, scripted(seed), 400)
    env = env_replay(scenario, seed, 400)
    assert env.plant is not None and plant.ticks > 50
    np.testing.assert_array_equal(env.plant.trajectory, plant.trajectory)


def test_goal_steering_is_rate_limited_after_a_manoeuvre():
    scenario = Scenario.generate("free", 50, 0)
    env = NavEnv()
    env.reset(options={"scenario": scenario})
    env.step(1)  # +90 (on the spot)
    assert env.plant is not None and env.plant.speed == 0.0
    steering, speed = env._command(0)  # the goal may be anywhere; the command moves at most 30° from +90
    assert 60.0 <= steering <= 120.0 and speed == 0.2

"""The Gymnasium environment: the checker, determinism, the paper's reward terms, options."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from sim_stub import NavEnv, PlantConfig, RewardConfig
from sim_stub.geometry import Boxes

from .conftest import QUIET, empty_room

RC = RewardConfig()
STRAIGHT = np.array([0.0, 0.2])
"""Straight on at 0.2 m/s (what the corridor class, or the goal straight ahead, commands)."""


def toward_goal(obs: np.ndarray) -> np.ndarray:
    """Steer by the observed goal bearing at 0.2 m/s (no rate limit: that is the controller's executor)."""
    return np.array([math.degrees(float(obs[3])), 0.2])


def test_passes_the_gymnasium_checker():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # "no spec / render modes": a plain class by design
        check_env(NavEnv("random", 100), skip_render_check=True)


def test_spaces():
    env = NavEnv()
    obs, info = env.reset(seed=0)
    assert env.action_space.shape == (2,) and env.action_space.dtype == np.float64  # (steering deg, speed m/s)
    assert obs.shape == (5,) and obs.dtype == np.float32
    assert env.observation_space.contains(obs)
    assert info["scenario"].startswith("free50")


@pytest.mark.parametrize("map_type", ["free", "regular"])
def test_two_envs_from_one_seed_agree_step_for_step(map_type):
    config = PlantConfig()  # default sonar noise and dropouts on
    a, b = NavEnv(map_type, 100, plant_config=config), NavEnv(map_type, 100, plant_config=config)
    for episode in range(2):
        oa, ia = a.reset(seed=42 + episode)
        ob, ib = b.reset(seed=42 + episode)
        np.testing.assert_array_equal(oa, ob)
        assert ia == ib
        rng = np.random.default_rng(episode)
        actions = np.column_stack([rng.uniform(-180.0, 180.0, 400), rng.uniform(0.0, 0.3, 400)])
        for action in actions:
            ra, rb = a.step(action), b.step(action)
            np.testing.assert_array_equal(ra[0], rb[0])
            assert ra[1:] == rb[1:]
            if ra[2] or ra[3]:
                break


def test_reset_seed_changes_the_scenario_and_options_pick_it():
    env = NavEnv()
    _, i1 = env.reset(seed=1)
    _, i2 = env.reset(seed=2)
    assert i1["scenario_seed"] != i2["scenario_seed"]
    _, info = env.reset(seed=1, options={"map_type": "regular", "n_obstacles": 150, "scenario_seed": 9})
    assert info["scenario"] == "regular150-s9"
    fixed = NavEnv("random", 50, scenario_seed=3)
    assert fixed.reset(seed=1)[1]["scenario"] == fixed.reset(seed=2)[1]["scenario"] == "random50-s3"


def test_observation_is_ranges_bearing_distance():
    env = NavEnv(plant_config=QUIET)
    sc = empty_room(start=(2.0, 2.0), goal=(2.0, 8.0), heading=0.0)  # goal due east: bearing +90°
    obs, info = env.reset(seed=0, options={"scenario": sc})
    assert math.isclose(obs[3], math.pi / 2, rel_tol=1e-6)
    assert isinstance(info["goal_bearing_rad"], float) and obs[3] == np.float32(info["goal_bearing_rad"])
    assert math.isclose(obs[4], 6.0, rel_tol=1e-6)
    assert obs[0] == round((2.0 - 0.23) * 100)  # the west wall, 1.77 m from the body, on the left


def test_step_reward_off_the_path_and_guidance_reward_on_it():
    env = NavEnv(plant_config=QUIET)
    sc = empty_room(start=(2.0, 2.0), goal=(8.0, 2.0), heading=0.0)  # straight north along the path
    env.reset(seed=0, options={"scenario": sc})
    rewards, progress = [], []
    for _ in range(60):
        _, reward, terminated, _, info = env.step(STRAIGHT)
        rewards.append(reward)
        progress.append(info["guidance_progress"])
        assert not terminated
    rewards = np.array(rewards)
    on_path = np.isclose(rewards, RC.k1 + RC.k3)
    assert on_path.sum() == progress[-1] >= 5  # one guidance cell at a time: Me = 1
    assert np.allclose(rewards[~on_path], RC.k1)


def test_rejoining_the_path_pays_the_skipped_cells():
    env = NavEnv(plant_config=QUIET)
    sc = empty_room(start=(2.0, 2.0), goal=(8.0, 2.0), heading=0.0)
    env.reset(seed=0, options={"scenario": sc})
    plant = env.plant
    side_step = 3 * sc.grid.cell_m
    plant.state.east += side_step  # a test-only nudge off the path (the plant has no teleport)
    rewards = [env.step(STRAIGHT)[1] for _ in range(40)]  # straight on, parallel to the path
    assert np.allclose(rewards, RC.k1)  # off the path: k1 every step
    plant.state.east -= side_step  # back onto the path, several cells further on
    _, reward, _, _, info = env.step(STRAIGHT)
    me = info["guidance_progress"]
    assert me >= 3
    assert math.isclose(reward, RC.k1 + me * RC.k3)


def test_collision_reward_and_termination():
    env = NavEnv(plant_config=QUIET)
    sc = empty_room(start=(9.5, 5.0), goal=(2.0, 5.0), heading=0.0)  # facing the north wall, 0.27 m away
    env.reset(seed=0, options={"scenario": sc})
    for _ in range(40):
        _, reward, terminated, truncated, info = env.step(STRAIGHT)
        if terminated:
            break
    assert terminated and not truncated
    assert info["collision"] and info["collisions_static"] == 1
    assert math.isclose(reward, RC.k1 + RC.k2)
    keep_going = NavEnv(plant_config=QUIET, terminate_on_collision=False)
    keep_going.reset(seed=0, options={"scenario": sc})
    results = [keep_going.step(STRAIGHT) for _ in range(40)]
    assert not any(r[2] for r in results)
    assert sum(math.isclose(r[1], RC.k1 + RC.k2) for r in results) > 20


def test_goal_reward_and_truncation():
    env = NavEnv(plant_config=QUIET, max_steps=2000)
    obs, _ = env.reset(seed=0, options={"scenario": empty_room(start=(2.0, 2.0), goal=(7.0, 2.0), heading=1.0)})
    for _ in range(2000):
        obs, reward, terminated, truncated, info = env.step(toward_goal(obs))
        if terminated or truncated:
            break
    assert terminated and info["at_goal"] and info["is_success"]
    assert reward == RC.goal
    short = NavEnv(plant_config=QUIET, max_steps=10)
    short.reset(seed=0, options={"scenario": empty_room()})
    results = [short.step(STRAIGHT) for _ in range(10)]
    assert results[-1][3] and not any(r[3] for r in results[:-1])


def test_a_turn_on_the_spot_is_yaw_rate_limited():
    env = NavEnv(plant_config=QUIET)
    env.reset(seed=0, options={"scenario": empty_room(start=(5.0, 5.0), heading=0.0)})
    env.step(np.array([-45.0, 0.0]))  # 9° in a tick at 90°/s
    assert math.isclose(env.plant.heading, -math.radians(9.0))


def test_ticks_per_action_and_invalid_action():
    env = NavEnv(plant_config=QUIET, ticks_per_action=5)
    env.reset(seed=0, options={"scenario": empty_room(start=(5.0, 5.0), obstacles=Boxes.empty())})
    _, _, _, _, info = env.step(np.array([90.0, 0.0]))
    assert info["ticks"] == 5
    assert math.isclose(env.plant.heading, math.radians(45.0))
    for bad in (np.array([200.0, 0.0]), np.array([0.0, -0.1]), np.array([0.0, math.nan]), 1):
        with pytest.raises(ValueError):
            env.step(bad)
    with pytest.raises(RuntimeError):
        NavEnv().step(STRAIGHT)


@pytest.mark.parametrize("env_id", ["pqlf/Nav-v0", "sim_stub:pqlf/Nav-v0"])
def test_the_environment_is_registered_with_gymnasium(env_id: str) -> None:
    import gymnasium

    import sim_stub

    env = gymnasium.make(env_id, map_type="random", n_obstacles=100, scenario_seed=3)
    assert isinstance(env.unwrapped, sim_stub.NavEnv) and env.spec is not None and env.spec.id == sim_stub.ENV_ID
    check_env(env.unwrapped, skip_render_check=True)
    obs, _ = env.reset(seed=1)
    assert env.observation_space.contains(obs)
    env.close()

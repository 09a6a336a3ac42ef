"""One executor: the Controller, training's NavEnv and the evaluation execute a class the same way."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from controller.execute import Execution, execute_class
from controller.goal import PI_UNITS, TABLE_ANGLE_CDEG, TABLE_ANGLE_DEG, arbitrate, table_class
from controller.loop import Controller, ControllerConfig
from controller.messages import Mode
from controller.policies import Policy, PolicyInput
from controller.replay import ReplayLink, ReplayTick
from controller.steering import NUM_CLASSES
from evaluation.trials import run_controller
from sim_stub import TICK_S, NavEnv, Scenario
from training.rl_common import ClassActions


class Scripted(Policy):
    """Random classes (half of them "clear"), so every class, both overrides and the goal step occur."""

    name = "scripted"

    def __init__(self, seed: int) -> None:
        self.rng = np.random.default_rng(seed)

    def decide(self, obs: PolicyInput) -> int:
        return next_class(self.rng)


def next_class(rng: np.random.Generator) -> int:
    return int(rng.integers(NUM_CLASSES)) if rng.random() < 0.5 else 0


def nav_env_run(scenario: Scenario, seed: int, max_ticks: int, arbitrated: bool) -> tuple[ClassActions, list]:
    """The same decisions taken in training's environment (NavEnv behind the class wrapper)."""
    env = ClassActions(NavEnv(max_steps=max_ticks))
    obs, _ = env.reset(options={"scenario": scenario, "sensor_seed": scenario.seed})
    rng, commands = np.random.default_rng(seed), []
    for _ in range(max_ticks):
        chosen = 0 if env.stopping else next_class(rng)  # the controller asks no policy on a STOP tick
        table = table_class(float(obs[0]), float(obs[1]), float(obs[2]), 20.0)
        action = arbitrate(table, chosen)[0] if arbitrated else chosen
        commands.append(env.command(action))
        obs, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            break
    return env, commands


@pytest.mark.parametrize("arbitrated", [True, False], ids=["arbitrated", "ablated"])
@pytest.mark.parametrize(("map_type", "seed"), [("regular", 3), ("random", 5), ("free", 1)])
def test_controller_nav_env_and_evaluation_execute_alike(map_type, seed, arbitrated):
    scenario = Scenario.generate(map_type, 100, seed)
    run = run_controller(scenario, Scripted(seed), 400, arbitrate=arbitrated)
    env, env_commands = nav_env_run(scenario, seed, 400, arbitrated)
    commands = run.commands
    # every tick asked the policy once, except a tick with a sonar dropout: "no measurement" stops the robot
    modes = {c.mode for c in commands}
    assert modes <= {Mode.AVOID, Mode.GOAL, Mode.STOP} and Mode.STOP in modes
    assert [(c.steering_deg, c.speed_mps) for c in commands] == env_commands
    np.testing.assert_array_equal(env.nav.plant.trajectory, run.plant.trajectory)
    assert len(commands) > 50
    if not arbitrated:
        assert {c.class_id for c in commands} == set(range(NUM_CLASSES))
    goal_ticks = [(a, b) for a, b in itertools.pairwise(commands) if b.mode is Mode.GOAL]
    assert any(abs(b.steering_deg - a.steering_deg) == 30.0 for a, b in goal_ticks)  # the rate limit acted


def test_a_trials_commands_are_the_controllers():
    """The evaluation's trial replayed into a fresh Controller gives the same commands, tick for tick."""
    scenario = Scenario.generate("regular", 100, 2)
    run = run_controller(scenario, Scripted(7), 300, keep_readings=True)
    assert run.readings is not None
    link = ReplayLink(ReplayTick(k, tuple(r)) for k, r in enumerate(run.readings))
    controller = Controller(link, Scripted(7), run.controller.config)
    replayed = [controller.tick(k * 100_000_000) for k in range(len(run.readings))]
    assert replayed == run.commands and len(replayed) > 100


def test_one_tick_period():
    assert round(TICK_S * 1e9) == ControllerConfig(goal_ne=(0.0, 0.0)).period_ns


def test_executor_rules():
    """Integer units: bearing 1e-4 rad, steering centidegrees, speed mm/s."""
    ex = Execution()
    centred = (12, 50, 12)
    for class_id in range(1, NUM_CLASSES):
        steering, speed = execute_class(class_id, 10_000, 7_700, centred, ex)
        assert steering == TABLE_ANGLE_CDEG[class_id] == round(TABLE_ANGLE_DEG[class_id] * 100)
        assert speed == (200 if steering == 0 else 0)  # turns on the spot, the corridor drives on
    assert execute_class(0, PI_UNITS // 2, 0, centred, ex) == (3000, 200)
    assert execute_class(0, -PI_UNITS * 17 // 18, 9000, centred, ex) == (6000, 200)  # from a manoeuvre's +90
    assert execute_class(0, 1745, 0, (3, 3, 90), ex) == (1000, 200)  # 0.1745 rad = 10.00°; ranges unused
    assert execute_class(0, PI_UNITS // 2, 0, centred, Execution(max_steering_step_deg=None))[0] == 9000
    assert execute_class(0, PI_UNITS, 0, centred, Execution(max_steering_step_deg=None))[0] == 18000
    assert execute_class(2, 0, 0, centred, Execution(avoid_speed_mps=0.1)) == (0, 100)
    with pytest.raises(ValueError):
        execute_class(8, 0, 0, centred, ex)
    with pytest.raises(ValueError):
        Execution(centring_cdeg_per_cm=-1)
    with pytest.raises(ValueError):
        Execution(centring_max_cdeg=20_000)  # 200°: more than a half turn
    with pytest.raises(ValueError):
        Execution(turn_speed_mps=-1.0)
    with pytest.raises(ValueError):
        Execution(forward_speed_mps=40.0)  # beyond the wire's int16 mm/s


def test_corridor_centring_steers_away_from_the_nearer_wall():
    """The corridor class drives on, steering toward the wider side: 2° per cm of (right − left) by default,
    each side counted up to 20 cm, at most 30°; equal sides (or a gain of 0, the paper's literal 0°) drive
    straight."""
    ex = Execution()
    assert execute_class(2, 5_000, 0, (5, 90, 15), ex) == (2000, 200)  # left nearer: right, clockwise
    assert execute_class(2, 5_000, 0, (15, 90, 5), ex) == (-2000, 200)  # right nearer: left
    assert execute_class(2, 5_000, 0, (9, 90, 9), ex) == (0, 200)
    assert execute_class(2, 0, 0, (12, 0, 250), ex) == (1600, 200)  # a clear side counts as 20 cm
    assert execute_class(2, 0, 0, (4, 0, 250), ex) == (3000, 200)  # 32° limited to 30°
    assert execute_class(2, 0, 0, (40, 0, 250), ex) == (0, 200)  # both beyond the range: straight on
    assert execute_class(2, 0, 0, (5, 90, 15), Execution(centring_cdeg_per_cm=0)) == (0, 200)
    custom = Execution(centring_cdeg_per_cm=37, centring_range_cm=45, centring_max_cdeg=18_000)
    assert execute_class(2, 0, 0, (5, 90, 45), custom) == (1480, 200)
    limited = Execution(centring_cdeg_per_cm=400)  # 4° per cm, at most 30° either way
    assert execute_class(2, 0, 0, (14, 90, 20), limited) == (2400, 200)
    assert execute_class(2, 0, 0, (2, 90, 20), limited) == (3000, 200)
    assert execute_class(2, 0, 0, (20, 90, 0), limited) == (-3000, 200)

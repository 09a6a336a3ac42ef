"""Every planner behind the one interface drives a short trial and returns finite commands."""

from __future__ import annotations

import math

import numpy as np
import pytest

from evaluation import baselines
from evaluation.trials import Trial, drive, run_trial
from sim_stub import Scenario
from sim_stub.geometry import Boxes


@pytest.mark.parametrize("method", ["local", "global", "naive", "bug2"])
def test_navigator_gives_finite_commands(method, tmp_path):
    scenario = Scenario.generate("free", 50, 1)
    nav = {"local": lambda: baselines.ReplanningNavigator("local"),
           "global": lambda: baselines.ReplanningNavigator("global"),
           "naive": lambda: baselines.ReplanningNavigator("naive"),
           "bug2": baselines.Bug2Navigator}[method]()  # fmt: skip
    nav.reset(scenario)
    goal = (float(scenario.goal[0]), float(scenario.goal[1]))
    for ranges in ((645.0, 645.0, 645.0), (10.0, 15.0, 300.0)):
        obs = baselines.Observation(ranges, (float(scenario.start[0]), float(scenario.start[1])), 0.3, goal)
        cmd = nav.decide(obs)
        assert math.isfinite(cmd.steering_deg) and -180 <= cmd.steering_deg <= 180 and cmd.speed_mps >= 0


def test_global_replanning_reaches_the_goal_on_an_easy_map(tmp_path):
    result = run_trial(Trial("global", "free", 50, 0, str(tmp_path)))
    assert result.at_goal and not result.collision_static


def test_observation_bearing_is_the_controllers():
    obs = baselines.Observation((300.0, 300.0, 300.0), (0.0, 0.0), 0.0, (-5.0, 0.0))  # exactly behind
    assert obs.goal_bearing_rad == math.pi  # (−π, π]: a right turn, as the controller computes it


def test_global_replanning_does_not_livelock_beside_a_wall(tmp_path):
    # development seed where the side guard and the pursuit used to fight (a turn away, a turn back, forever)
    result = run_trial(Trial("global", "regular", 100, 10_002, str(tmp_path), max_ticks=1000))
    assert result.success


def test_bug2_leaves_the_boundary_where_it_meets_the_m_line_whatever_its_heading():
    # one box across the start-goal line: the follower meets the line on the far side going sideways
    box = Boxes(np.array([(2.4, 1.2)]), np.array([(3.2, 2.9)]))
    scenario = Scenario.from_layout((6.0, 4.0), box, (1.0, 2.0), (5.2, 2.05))
    plant, _ = drive(
        scenario, baselines.Bug2Navigator(), 1000
    )  # it took 1652 ticks, a lap and more, with a heading test
    assert plant.at_goal() and not plant.collided

"""A sanity baseline for the tests (not a shipped baseline): steer to the goal, turn away by the table."""

from __future__ import annotations

import math
from dataclasses import dataclass

from controller.goal import TABLE_ANGLE_DEG, wrap_pi
from controller.steering import CLEAR_CLASS, classify
from sim_stub import Plant, Scenario

SPEED_MPS = 0.2


@dataclass(frozen=True)
class Outcome:
    """How one reactive run ended."""

    success: bool
    at_goal: bool
    ticks: int
    collisions_static: int
    collisions_dynamic: int
    distance_m: float


def reactive_command(ranges_cm: list[float], bearing_rad: float) -> tuple[float, float]:
    """(steering deg, speed m/s): the table's angle when a sonar is blocked, else the goal bearing."""
    cls = classify(ranges_cm)
    return (math.degrees(bearing_rad) if cls == CLEAR_CLASS else TABLE_ANGLE_DEG[cls]), SPEED_MPS


def drive(plant: Plant, max_ticks: int = 2000, goal_radius_m: float = 0.3) -> Outcome:
    """Run the reactive driver on ``plant`` until goal, collision or ``max_ticks``."""
    held = [float(plant.config.sonar.max_range_cm)] * 3
    goal = plant.scenario.goal
    while plant.ticks < max_ticks and not plant.at_goal(goal_radius_m) and not plant.collided:
        for k, value in enumerate(plant.read_sonars()):
            if value is not None:
                held[k] = float(value)
        north, east = plant.read_position()
        bearing = wrap_pi(math.atan2(goal[1] - east, goal[0] - north) - plant.read_heading())
        plant.step(0.1, *reactive_command(held, bearing))
    at_goal = plant.at_goal(goal_radius_m)
    return Outcome(
        at_goal and not plant.collided,
        at_goal,
        plant.ticks,
        plant.collisions_static,
        plant.collisions_dynamic,
        plant.distance_m,
    )


def run_trials(map_type: str, n_obstacles: int, seeds: range, max_ticks: int = 2000) -> list[Outcome]:
    """One reactive run per seed."""
    return [drive(Plant(Scenario.generate(map_type, n_obstacles, s)), max_ticks) for s in seeds]

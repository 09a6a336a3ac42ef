"""The world outside the robot: maps, obstacles, kinematics, sensors, the Gymnasium environment.

``sim_stub`` imports nothing else from the project. The bench uses
:class:`Scenario` and :class:`Plant`; training uses :class:`NavEnv`.
Units: metres in a local North-East frame (north = x, east = y), heading in
radians clockwise from north, steering in degrees clockwise-positive, sonar
ranges in whole centimetres.

Importing ``sim_stub`` registers :class:`NavEnv` with Gymnasium as ``pqlf/Nav-v0``:
``gymnasium.make("pqlf/Nav-v0", map_type="random", n_obstacles=100)`` after ``import sim_stub``,
or ``gymnasium.make("sim_stub:pqlf/Nav-v0")``, which imports it.
"""

import gymnasium

from sim_stub.env import NavEnv, RewardConfig
from sim_stub.grid import OccupancyGrid, astar, polyline_length, smooth_path
from sim_stub.kinematics import RobotConfig
from sim_stub.maps import OBSTACLE_COUNTS, ROBOT_RADIUS_M, ROOM_SIZE_M, MapConfig, MapType, Scenario
from sim_stub.plant import DEFAULT_GOAL_RADIUS_M, TICK_S, Plant, PlantConfig
from sim_stub.plot import plot_scenario
from sim_stub.sensors import PoseSensorConfig, SonarConfig

ENV_ID = "pqlf/Nav-v0"
"""The Gymnasium id of :class:`NavEnv` (its own step limit truncates, so none is added here)."""
if ENV_ID not in gymnasium.registry:  # a re-import must not register it twice
    gymnasium.register(id=ENV_ID, entry_point="sim_stub.env:NavEnv")

__all__ = [
    "DEFAULT_GOAL_RADIUS_M",
    "ENV_ID",
    "OBSTACLE_COUNTS",
    "ROBOT_RADIUS_M",
    "ROOM_SIZE_M",
    "TICK_S",
    "MapConfig",
    "MapType",
    "NavEnv",
    "OccupancyGrid",
    "Plant",
    "PlantConfig",
    "PoseSensorConfig",
    "RewardConfig",
    "RobotConfig",
    "Scenario",
    "SonarConfig",
    "astar",
    "plot_scenario",
    "polyline_length",
    "smooth_path",
]

"""The world outside the robot: maps, obstacles, kinematics, sensors, the Gymnasium environment.

``sim_stub`` imports nothing else from the project. The bench uses
:class:`Scenario` and :class:`Plant`; training uses :class:`NavEnv`.
Units: metres in a local North-East frame (north = x, east = y), heading in
radians clockwise from north, steering in degrees clockwise-positive, sonar
ranges in whole centimetres.
"""

from sim_stub.env import NavEnv, RewardConfig
from sim_stub.grid import OccupancyGrid, astar, polyline_length, smooth_path
from sim_stub.kinematics import RobotConfig
from sim_stub.maps import OBSTACLE_COUNTS, ROBOT_RADIUS_M, ROOM_SIZE_M, MapConfig, MapType, Scenario
from sim_stub.plant import DEFAULT_GOAL_RADIUS_M, TICK_S, Plant, PlantConfig
from sim_stub.plot import plot_scenario
from sim_stub.sensors import PoseSensorConfig, SonarConfig

__all__ = [
    "DEFAULT_GOAL_RADIUS_M",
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

"""A Gymnasium environment over the plant: the MDP of training and evaluation, one 100 ms tick a step.

The MDP is our reading of the paper (``docs/ARCHITECTURE.md``, "Our reading of the paper"); :class:`NavEnv`
spells out its spaces, reward and episode ends.

- **Observation** (``Box``, float32, shape (5,)): left, front, right sonar ranges in cm, the goal's
  bearing relative to the heading (rad, clockwise-positive) and its distance (m), from the (optionally
  noisy) sensors, as the controller would compute them.
- **Actions** (``Box``, float64, shape (2,)): the plant's command, exactly what the controller sends:
  steering in degrees clockwise and forward speed in m/s. ``sim_stub`` knows nothing of the steering
  table's classes: training maps them to commands with the controller's own executor
  (``training.rl_common.ClassActions``, a Gymnasium wrapper around this environment).
- **Reward** (the paper's, after G2RL, :class:`RewardConfig`): a step cost, a collision penalty, a
  bonus for advancing along the A* guidance path, and the goal reward.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from numpy.typing import NDArray

from sim_stub.copying import deepcopy_sharing
from sim_stub.geometry import wrap_angle
from sim_stub.grid import IntArray
from sim_stub.maps import ROOM_SIZE_M, MapConfig, MapType, Scenario
from sim_stub.plant import DEFAULT_GOAL_RADIUS_M, TICK_S, Plant, PlantConfig

Observation = NDArray[np.float32]
Action = NDArray[np.float64]
"""(steering deg clockwise, speed m/s)."""


@dataclass(frozen=True)
class RewardConfig:
    """The paper's reward terms (:class:`NavEnv` says when each is paid). ``k1 < 0``, ``k2 < 0``, ``k3 > 0``."""

    k1: float = -0.01
    """Every step (a free cell off the guidance path)."""
    k2: float = -1.0
    """Added on a step ending in contact with an obstacle. The paper's R_obs is "a large negative reward";
    G2RL's −0.1 is for a grid move that bumps and stays, while here a collision ends the episode."""
    k3: float = 0.1
    """Per guidance cell advanced (times ``Me``)."""
    goal: float = 1.0
    """On reaching the goal."""


class NavEnv(gym.Env[Observation, Action]):
    """The robot in a Regular / Random / Free scenario, one (steering, speed) command per step.

    - **Observation** (``Box``, float32, shape (5,)): left, front, right sonar
      ranges in cm (a dropout repeats that sonar's last reading; before any
      reading, the maximum range), the goal's bearing relative to the heading in
      radians (clockwise-positive, wrapped to (−π, π]), and the goal distance in
      metres. Bearing and distance come from the (optionally noisy) position and
      heading sensors, as the controller would compute them; ``info`` carries the
      bearing unrounded (``goal_bearing_rad``, float64) and the sensed pose it came from
      (``pose_neh``: north m, east m, heading rad) for an executor that must match the
      controller's integer geometry to the last bit; ``sonar_dropout`` says that a sonar
      delivered nothing this tick (a sensor node then sends "no measurement", and the
      controller stops for the tick: an executor that models the controller does too).
    - **Actions** (``Box``, float64, shape (2,)): the plant's command, exactly what
      the controller sends: steering in degrees clockwise (relative turn set-point,
      [−180, 180]) and forward speed in m/s. ``sim_stub`` knows nothing of the
      steering table's classes: training maps the eight classes to commands with
      the controller's own executor (``training.rl_common.ClassActions``, a
      Gymnasium wrapper around this environment).

      One action lasts ``ticks_per_action`` ticks of 100 ms (default 1); with
      more, the command is sent on the first tick and held (its remaining turn
      continues) on the others.
    - **Reward** (the paper's, after G2RL), with the guidance path = A* on the
      static map from start to goal (cells of :attr:`Scenario.guidance_cells`):
      ``goal`` on reaching the goal; ``k1 + k2`` on a step that ends in contact
      with an obstacle; ``k1 + Me·k3`` on entering a guidance cell further along
      the path than any reached before, where ``Me`` is the number of guidance
      cells advanced (1 when following the path, more after a shortcut or a
      detour that rejoins it); ``k1`` otherwise.
    - **Termination** on reaching the goal, and on a collision when
      ``terminate_on_collision`` (default); **truncation** after ``max_steps``.
    - ``reset(seed=…)`` seeds the environment's generator, which draws the
      scenario seed (unless fixed by ``scenario_seed``) and the sensor seed.
      ``options`` may set ``map_type``, ``n_obstacles`` and ``scenario_seed`` for
      one episode, or hand over a ready ``scenario`` (a :class:`Scenario`), and
      ``sensor_seed`` (the plant's sensor noise; the evaluation uses the scenario
      seed).
    """

    metadata: dict[str, Any] = {"render_modes": []}  # noqa: RUF012 (Gymnasium's class attribute)

    def __init__(
        self,
        map_type: MapType | str = MapType.FREE,
        n_obstacles: int = 50,
        *,
        scenario_seed: int | None = None,
        plant_config: PlantConfig | None = None,
        map_config: MapConfig | None = None,
        reward: RewardConfig | None = None,
        max_steps: int = 1500,
        ticks_per_action: int = 1,
        goal_radius_m: float = DEFAULT_GOAL_RADIUS_M,
        terminate_on_collision: bool = True,
    ) -> None:
        if max_steps < 1 or ticks_per_action < 1:
            raise ValueError("max_steps and ticks_per_action must be at least 1")
        self.map_type = MapType.parse(map_type)
        self.n_obstacles = n_obstacles
        self.scenario_seed = scenario_seed
        self.plant_config = plant_config or PlantConfig()
        self.map_config = map_config or MapConfig()
        self.reward_config = reward or RewardConfig()
        self.max_steps = max_steps
        self.ticks_per_action = ticks_per_action
        self.goal_radius_m = goal_radius_m
        self.terminate_on_collision = terminate_on_collision
        self._box = _observation_space(self.plant_config.sonar.max_range_cm)
        # Gymnasium's generic Space types do not narrow to Discrete / Box.
        self._max_speed = self.plant_config.robot.max_speed_mps
        self.action_space = spaces.Box(np.array([-180.0, 0.0]), np.array([180.0, self._max_speed]), dtype=np.float64)
        self.observation_space = self._box  # type: ignore[assignment]
        self.plant: Plant | None = None
        self._guide = np.zeros((0, 0), dtype=np.int64)
        self._progress = 0
        self._cell = (0, 0)
        self._steps = 0
        self._held = np.zeros(3)
        self._dropout = False
        self._bearing = 0.0
        self._pose = (0.0, 0.0, 0.0)
        self._episode_info: tuple[int, float, float, float, str, int] = (0, 0.0, 0.0, 0.0, "", 0)

    def __deepcopy__(self, memo: dict[int, Any]) -> NavEnv:
        # Configs are frozen and the guidance index read-only (a function of the scenario, itself shared).
        shared = frozenset({"plant_config", "map_config", "reward_config", "_guide"})
        return deepcopy_sharing(self, memo, shared)

    @property
    def scenario(self) -> Scenario:
        """The current episode's scenario; raises ``RuntimeError`` before the first reset."""
        return self._plant().scenario

    def _plant(self) -> Plant:
        if self.plant is None:
            raise RuntimeError("call reset() before step()")
        return self.plant

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Observation, dict[str, Any]]:
        """Start an episode in a new scenario (see the class docstring for ``seed`` and ``options``)."""
        super().reset(seed=seed)
        opts = options or {}
        map_type = MapType.parse(opts.get("map_type", self.map_type))
        n = int(opts.get("n_obstacles", self.n_obstacles))
        fixed = opts.get("scenario_seed", self.scenario_seed)
        scenario_seed = int(self.np_random.integers(2**31 - 1)) if fixed is None else int(fixed)
        drawn = int(self.np_random.integers(2**31 - 1))
        sensor_seed = int(opts.get("sensor_seed", drawn))
        scenario = opts.get("scenario") or Scenario.generate(map_type, n, scenario_seed, self.map_config)
        self.plant = Plant(scenario, self.plant_config, seed=sensor_seed)
        self._guide = _guidance_index(scenario.guidance_cells, scenario.grid.shape)
        self._guide.setflags(write=False)  # shared between deep copies
        self._cell = scenario.grid.cell_of(scenario.start)
        self._progress = 0
        self._steps = 0
        self._held = np.full(3, float(self.plant_config.sonar.max_range_cm))
        # info's per-episode constants, computed once (straight_m, manhattan_m are numpy computations)
        self._episode_info = (len(scenario.guidance_cells), scenario.shortest_m, scenario.straight_m,
                              scenario.manhattan_m, scenario.name, scenario.seed)  # fmt: skip
        return self._observe(), self._info(False)

    def step(self, action: Action) -> tuple[Observation, float, bool, bool, dict[str, Any]]:
        """Apply one (steering deg, speed m/s) command for ``ticks_per_action`` ticks."""
        plant = self._plant()
        steering, speed = _command(action, self._max_speed)
        for tick in range(self.ticks_per_action):
            if tick == 0:
                plant.step(TICK_S, steering, speed)
            else:
                plant.step(TICK_S)
            if plant.at_goal(self.goal_radius_m) or self._in_contact():
                break
        self._steps += 1
        reward, terminated = self._reward()
        truncated = not terminated and self._steps >= self.max_steps
        return self._observe(), reward, terminated, truncated, self._info(self._in_contact())

    def _in_contact(self) -> bool:
        plant = self._plant()
        return plant.contact_static or plant.contact_dynamic

    def _reward(self) -> tuple[float, bool]:
        """The step's reward and whether the episode terminates."""
        plant, rc = self._plant(), self.reward_config
        if plant.at_goal(self.goal_radius_m):
            return rc.goal, True
        if self._in_contact():
            return rc.k1 + rc.k2, self.terminate_on_collision
        cell = plant.scenario.grid.cell_at(plant.state.north, plant.state.east)
        reward = rc.k1
        if cell != self._cell:
            index = int(self._guide[cell])
            if index > self._progress:
                reward = rc.k1 + (index - self._progress) * rc.k3
                self._progress = index
            self._cell = cell
        return reward, False

    def _observe(self) -> Observation:
        plant = self._plant()
        readings = plant.read_sonars()
        self._dropout = any(value is None for value in readings)
        for k, value in enumerate(readings):
            if value is not None:
                self._held[k] = value
        north, east = plant.read_position()
        heading = plant.read_heading()
        self._pose = (north, east, heading)
        goal = plant.scenario.goal
        d_north, d_east = float(goal[0]) - north, float(goal[1]) - east
        self._bearing = wrap_angle(math.atan2(d_east, d_north) - heading)
        obs = np.array([*self._held, self._bearing, math.hypot(d_north, d_east)], dtype=np.float32)
        # np.clip's result, without its per-call overhead
        clipped: Observation = np.minimum(np.maximum(obs, self._box.low, out=obs), self._box.high, out=obs)
        return clipped

    def _info(self, contact: bool) -> dict[str, Any]:
        plant = self._plant()
        n_cells, shortest, straight, manhattan, name, seed = self._episode_info
        at_goal = plant.at_goal(self.goal_radius_m)
        return {
            "collision": contact,
            "sonar_dropout": self._dropout,
            "goal_bearing_rad": self._bearing,
            "pose_neh": self._pose,
            "collisions_static": plant.collisions_static,
            "collisions_dynamic": plant.collisions_dynamic,
            "distance_m": plant.distance_m,
            "ticks": plant.ticks,
            "at_goal": at_goal,
            "is_success": at_goal and not plant.collided,
            "goal_distance_m": plant.goal_distance(),
            "guidance_progress": self._progress,
            "guidance_cells": n_cells,
            "shortest_m": shortest,
            "straight_m": straight,
            "manhattan_m": manhattan,
            "scenario": name,
            "scenario_seed": seed,
        }


def _command(action: Action, max_speed: float) -> tuple[float, float]:
    """(steering, speed) of an action inside the action space; ``ValueError`` otherwise (checked by hand: per step,
    ``Box.contains`` would cost a tenth of the plant's tick)."""
    try:
        steering, speed = (float(v) for v in action)
    except (TypeError, ValueError) as error:
        raise ValueError(f"invalid action {action!r}: expected (steering deg, speed m/s)") from error
    if not (-180.0 <= steering <= 180.0 and 0.0 <= speed <= max_speed):  # NaN fails too
        raise ValueError(f"invalid action {action!r}: steering in [-180, 180] deg, speed in [0, {max_speed}] m/s")
    return steering, speed


def _observation_space(max_range_cm: int) -> spaces.Box:
    """Bounds of ranges (cm), bearing (rad) and distance (m: the largest room's diagonal)."""
    diagonal = max(math.hypot(*size) for size in ROOM_SIZE_M.values())
    low = np.array([0.0, 0.0, 0.0, -math.pi, 0.0], dtype=np.float32)
    high = np.array([max_range_cm, max_range_cm, max_range_cm, math.pi, diagonal], dtype=np.float32)
    return spaces.Box(low=low, high=high, dtype=np.float32)


def _guidance_index(cells: IntArray, shape: tuple[int, int]) -> IntArray:
    """A grid holding each guidance cell's index along the path, −1 elsewhere."""
    index = np.full(shape, -1, dtype=np.int64)
    index[cells[:, 0], cells[:, 1]] = np.arange(len(cells))
    return index

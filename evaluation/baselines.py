"""The evaluation's planners behind one decision interface: :class:`Navigator`.

Each tick a navigator gets an :class:`Observation` (held sonar ranges, position fix, heading, goal) and
returns a :class:`Command` (steering degrees clockwise relative to the heading, speed m/s): exactly what
the controller sends the plant. The class-based methods (table, MLP, Q-learning, PQLF) are not here: the
evaluation runs them through the controller itself (:mod:`evaluation.trials`).

- Map-based, on the static map with A* (moving obstacles seen by the sonars marked on an overlay for a few
  seconds; a sonar guard turns the robot on the spot when the front is blocked): ``global`` re-plans the
  whole path when the path ahead is blocked, ``local`` only a detour past the blockage, ``naive`` stops and
  re-plans after ``wait_ticks``.
- ``bug2``: sensors and position only; head along the start–goal line, follow an obstacle's boundary
  (keeping it on the left) until the line is met again closer to the goal.
"""

from __future__ import annotations

import abc
import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from controller import goal
from controller.execute import DEFAULT_SPEED_MPS as SPEED_MPS
from controller.execute import DEFAULT_STEERING_STEP_DEG as GOAL_STEP_DEG
from controller.goal import limit_step, wrap_deg
from controller.steering import DEFAULT_THRESHOLD_CM
from sim_stub import ROBOT_RADIUS_M, Scenario
from sim_stub.grid import IntArray, astar


class Observation(NamedTuple):
    """What a navigator sees on one tick."""

    ranges_cm: tuple[float, float, float]
    position_ne: tuple[float, float]
    heading_rad: float
    goal_ne: tuple[float, float]

    @property
    def goal_bearing_rad(self) -> float:
        """Goal direction relative to the heading, clockwise-positive, in (−π, π] (the controller's)."""
        return goal.relative_bearing_rad(goal.goal_bearing_rad(*self.position_ne, self.goal_ne), self.heading_rad)

    @property
    def goal_distance_m(self) -> float:
        return math.hypot(self.goal_ne[0] - self.position_ne[0], self.goal_ne[1] - self.position_ne[1])


class Command(NamedTuple):
    steering_deg: float
    speed_mps: float


class Navigator(abc.ABC):
    """One method. ``reset`` once per trial; ``decide`` once per 100 ms tick."""

    name: str = "navigator"
    uses_map: bool = False

    def reset(self, scenario: Scenario) -> None:
        """Start a trial. Sensor-only methods use nothing of ``scenario`` but its start and goal."""
        self.start_ne = (float(scenario.start[0]), float(scenario.start[1]))

    @abc.abstractmethod
    def decide(self, obs: Observation) -> Command: ...


# --- map-based re-planning -----------------------------------------------------------------------


@dataclass
class PlannerConfig:
    inflate_m: float = ROBOT_RADIUS_M + 0.15
    """Static map inflation for planning (robot radius plus a margin: pure pursuit cuts the bends)."""
    lookahead_m: float = 0.25
    guard_cm: float = DEFAULT_THRESHOLD_CM
    """Sonar guard: with the front nearer than this, or a side nearer than half of it while the command does
    not turn away from it, the robot turns on the spot (the sonars see what the map and overlay miss)."""
    seen_range_cm: float = 60.0
    """Sonar echoes nearer than this are marked on the overlay ..."""
    seen_ttl_ticks: int = 30
    """... for this many ticks."""
    mark_radius_m: float = ROBOT_RADIUS_M + 0.2
    check_ahead_m: float = 1.2
    static_echo_m: float = 0.3
    """An echo this near a static box is the map's, not a moving obstacle's: it is not marked."""
    wait_ticks: int = 20
    local_window_m: float = 2.5


class ReplanningNavigator(Navigator):
    """A* on the static map plus seen obstacles; pure pursuit along the path (module docstring)."""

    uses_map = True

    def __init__(self, mode: str, config: PlannerConfig | None = None) -> None:
        if mode not in ("global", "local", "naive"):
            raise ValueError(f"unknown re-planning mode {mode!r}")
        self.name = mode
        self.mode = mode
        self.config = config or PlannerConfig()

    def reset(self, scenario: Scenario) -> None:
        super().reset(scenario)
        self.grid = scenario.grid
        self._goal = (float(scenario.goal[0]), float(scenario.goal[1]))
        self.static_free = scenario.grid.free(self.config.inflate_m)
        self._fallback_free = scenario.grid.free(ROBOT_RADIUS_M)
        self.seen = np.zeros(scenario.grid.shape, dtype=np.int64)
        self.tick = 0
        self.waiting = 0
        self.path = self._plan(scenario.grid.cell_of(scenario.start), self._free_now())

    def _free_now(self) -> np.ndarray:
        return self.static_free & (self.seen <= self.tick)

    def _plan(self, cell: tuple[int, int], free: np.ndarray) -> np.ndarray:
        """Path points (n, 2) metres from ``cell`` to the goal; the last known path if none exists."""
        goal = self.grid.cell_of(np.asarray(self._goal_ne()))
        for grid in (free, self._fallback_free & (self.seen <= self.tick), self._fallback_free):
            g = grid.copy()
            g[cell] = g[goal] = True
            path: IntArray | None = astar(g, cell, goal)
            if path is not None:
                return self.grid.centre_of(path)
        return getattr(self, "path", self.grid.centre_of(np.array([cell, goal])))

    def _goal_ne(self) -> tuple[float, float]:
        return self._goal

    def _mark_seen(self, obs: Observation) -> None:
        c = self.config
        for k, angle in enumerate((-math.pi / 2, 0.0, math.pi / 2)):
            r = obs.ranges_cm[k]
            if r >= c.seen_range_cm:
                continue
            d = ROBOT_RADIUS_M + r / 100.0
            a = obs.heading_rad + angle
            p = np.array([obs.position_ne[0] + d * math.cos(a), obs.position_ne[1] + d * math.sin(a)])
            i0, j0 = self.grid.cell_of(p)
            if self.grid.clearance[i0, j0] < c.static_echo_m:
                continue  # the static map explains this echo: marking it would block the path along every wall
            span = math.ceil(c.mark_radius_m / self.grid.cell_m)
            ni, nj = self.grid.shape
            for i in range(max(0, i0 - span), min(ni, i0 + span + 1)):
                for j in range(max(0, j0 - span), min(nj, j0 + span + 1)):
                    if math.hypot(i - i0, j - j0) * self.grid.cell_m <= c.mark_radius_m:
                        self.seen[i, j] = self.tick + c.seen_ttl_ticks
        me = self.grid.cell_of(np.asarray(obs.position_ne))
        self.seen[me] = 0

    def _nearest_index(self, pos: np.ndarray) -> int:
        return int(np.argmin(np.hypot(*(self.path - pos).T)))

    def _blocked_ahead(self, k: int) -> int | None:
        """Index of the first path point ahead (within ``check_ahead_m``) on a seen obstacle."""
        travelled = 0.0
        for idx in range(k + 1, len(self.path)):
            travelled += float(np.hypot(*(self.path[idx] - self.path[idx - 1])))
            if travelled > self.config.check_ahead_m:
                return None
            if self.seen[self.grid.cell_of(self.path[idx])] > self.tick:
                return idx
        return None

    def decide(self, obs: Observation) -> Command:
        self._goal = obs.goal_ne
        self.tick += 1
        self._mark_seen(obs)
        pos = np.asarray(obs.position_ne)
        k = self._nearest_index(pos)
        blocked = self._blocked_ahead(k)
        if blocked is not None:
            cell = self.grid.cell_of(pos)
            if self.mode == "global":
                self.path = self._plan(cell, self._free_now())
            elif self.mode == "local":
                self._local_detour(cell, k, blocked)
            else:
                self.waiting += 1
                if self.waiting < self.config.wait_ticks:
                    return Command(0.0, 0.0)
                self.path = self._plan(cell, self._free_now())
                self.waiting = 0
            k = self._nearest_index(pos)
        else:
            self.waiting = 0
        return self._guard(obs, self._pursue(obs, pos, k))

    def _guard(self, obs: Observation, command: Command) -> Command:
        """The sonar guard of :class:`PlannerConfig`."""
        left, front, right = obs.ranges_cm
        limit, steering = self.config.guard_cm, command.steering_deg
        if front < limit:
            if abs(steering) >= 20.0:
                return Command(steering, 0.0)
            return Command(45.0 if right >= left else -45.0, 0.0)
        # A disc turns on the spot without touching anything: a near side only stops driving towards it (it
        # used to force a turn away, which fought the pursuit's turn back every other tick: a livelock).
        toward_near_side = (left < limit / 2 and steering <= 0.0) or (right < limit / 2 and steering >= 0.0)
        if toward_near_side and command.speed_mps > 0.0 and abs(steering) < 20.0:
            return Command(45.0 if left < right else -45.0, 0.0)
        return command

    def _local_detour(self, cell: tuple[int, int], k: int, blocked: int) -> None:
        """Replace the path from here to a point past the blockage with a detour inside a window."""
        window = self.config.local_window_m
        rejoin = blocked
        while rejoin < len(self.path) - 1 and (
            self.seen[self.grid.cell_of(self.path[rejoin])] > self.tick
            or np.hypot(*(self.path[rejoin] - self.path[blocked])) < 0.6
        ):
            rejoin += 1
        target = self.grid.cell_of(self.path[rejoin])
        free = self._free_now()
        mask = np.zeros_like(free)
        ci, cj = cell
        span = int(window / self.grid.cell_m)
        mask[max(0, ci - span) : ci + span + 1, max(0, cj - span) : cj + span + 1] = True
        g = free & mask
        g[cell] = g[target] = True
        detour = astar(g, cell, target)
        if detour is None:
            self.path = self._plan(cell, free)
        else:
            self.path = np.concatenate([self.grid.centre_of(detour), self.path[rejoin + 1 :]])

    def _pursue(self, obs: Observation, pos: np.ndarray, k: int) -> Command:
        target = self.path[-1]
        for idx in range(k, len(self.path)):
            if np.hypot(*(self.path[idx] - pos)) >= self.config.lookahead_m:
                target = self.path[idx]
                break
        bearing = math.atan2(target[1] - pos[1], target[0] - pos[0])
        error = wrap_deg(math.degrees(bearing - obs.heading_rad))
        steering = max(-90.0, min(90.0, error))
        speed = SPEED_MPS if abs(error) < 45.0 else 0.0
        return Command(steering, speed)


# --- Bug2 ----------------------------------------------------------------------------------------


class Bug2Navigator(Navigator):
    """Bug2 on the three sonars and the position fix (module docstring)."""

    name = "bug2"

    def __init__(self, hit_cm: float = 35.0, follow_cm: float = 30.0) -> None:
        self.hit_cm = hit_cm
        self.follow_cm = follow_cm

    def reset(self, scenario: Scenario) -> None:
        super().reset(scenario)
        self.following = False
        self.hit_distance = math.inf
        self.follow_ticks = 0
        self._previous = 0.0

    def _on_m_line(self, obs: Observation) -> bool:
        (sn, se), (gn, ge), (pn, pe) = self.start_ne, obs.goal_ne, obs.position_ne
        length = math.hypot(gn - sn, ge - se)
        cross = abs((gn - sn) * (pe - se) - (ge - se) * (pn - sn)) / max(length, 1e-9)
        return cross < 0.15

    def decide(self, obs: Observation) -> Command:
        left, front, right = obs.ranges_cm
        if not self.following:
            if front < self.hit_cm or min(left, right) < 0.5 * self.hit_cm:
                self.following, self.hit_distance, self.follow_ticks = True, obs.goal_distance_m, 0
            else:
                steering = limit_step(math.degrees(obs.goal_bearing_rad), self._previous, GOAL_STEP_DEG)
                self._previous = steering
                return Command(steering, SPEED_MPS)
        self.follow_ticks += 1
        bearing_deg = math.degrees(obs.goal_bearing_rad)
        # Bug2 leaves the boundary where it meets the m-line closer to the goal, whatever its heading there
        # (a heading test kept it circling a box: it crosses the line on the far side going sideways).
        if self.follow_ticks > 20 and self._on_m_line(obs) and obs.goal_distance_m < self.hit_distance - 0.2:
            self.following = False
            self._previous = 0.0
            return Command(max(-90.0, min(90.0, bearing_deg)), 0.0)  # turn to the goal on the spot first
        # Keep the obstacle on the left at follow_cm: turn right when the front closes.
        if front < self.hit_cm:
            steering = 45.0
            speed = 0.0 if front < 0.5 * self.hit_cm else 0.5 * SPEED_MPS
        elif left > 2.5 * self.follow_cm:
            steering, speed = -30.0, SPEED_MPS
        else:
            steering = max(-30.0, min(30.0, -1.0 * (left - self.follow_cm)))
            speed = SPEED_MPS
        self._previous = steering
        return Command(steering, speed)

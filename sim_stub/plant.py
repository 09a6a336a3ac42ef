"""The plant: one robot in one scenario, advanced tick by tick.

This is the whole world the bench and the Gymnasium environment drive::

    scenario = Scenario.generate("free", 50, seed=3)
    plant = Plant(scenario)
    while not plant.at_goal() and plant.ticks < 1500:
        left, front, right = plant.read_sonars()      # whole cm, None = dropout
        north, east = plant.read_position()           # metres
        heading = plant.read_heading()                # rad clockwise from north
        plant.step(0.1, steering_deg, speed_mps)      # one 100 ms tick

A move that would overlap an obstacle stops at the point of first contact (:meth:`Plant.step` gives the
order within a tick); a *collision* is the start of a contact, counted per kind (static, moving). Plants
built and driven alike give identical readings, tick for tick (:class:`Plant`: which generator draws what).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from sim_stub.copying import deepcopy_sharing
from sim_stub.geometry import (
    Boxes,
    BoxList,
    FloatArray,
    box_list,
    disc_at_hits_box_list,
    disc_at_hits_discs,
    fan_disc_ray_distances,
    fan_slab_distances,
    inverse_directions,
    point_box_distance,
    slab_edges,
)
from sim_stub.kinematics import RobotConfig, RobotState, advance, apply_command
from sim_stub.maps import Scenario
from sim_stub.movers import Movers
from sim_stub.sensors import (
    PoseSensorConfig,
    SonarConfig,
    noisy_heading,
    noisy_position,
    quantise_ranges,
)

TICK_S = 0.1
"""The controller's period, seconds."""
DEFAULT_GOAL_RADIUS_M = 0.3
"""The goal counts as reached within this distance (robot centre to goal), metres: the world's (and so the
evaluation's and the bench's) success criterion. The controller's own arrival radius is smaller (0.25 m,
``ControllerConfig.arrival_radius_m``) so that, with some position noise, it never stops on purpose outside
the circle the world counts."""

_SONAR_STREAM, _POSITION_STREAM, _HEADING_STREAM, _MOVER_STREAM = 11, 12, 13, 14

SonarReading = tuple[int | None, int | None, int | None]

_SHARED = frozenset({"scenario", "config", "_ray_offsets", "_fan"})
_SHALLOW = frozenset({"_log", "_mover_log", "_in_range", "_near"})
"""A plant's attributes that its deep copies share (immutable), and those copied one level deep."""


@dataclass(frozen=True)
class PlantConfig:
    """Everything about the plant that is not the scenario."""

    robot: RobotConfig = field(default_factory=RobotConfig)
    sonar: SonarConfig = field(default_factory=SonarConfig)
    pose: PoseSensorConfig = field(default_factory=PoseSensorConfig)
    mover_keep_clear_m: float = 0.1
    """A moving obstacle waits rather than come closer than this to the robot's disc."""
    mover_patience_ticks: int = 30
    """After waiting this many ticks for the robot a moving obstacle picks a new goal."""
    log_movers: bool = False
    """Keep every tick's moving-obstacle positions (for plots)."""


class Plant:
    """One robot in one scenario; :meth:`step` gives the tick semantics.

    Randomness: the moving obstacles draw from a generator seeded by the scenario seed (the world is
    fixed by the scenario); the sensors draw from generators seeded by ``seed`` (default: the scenario
    seed). Two plants built alike and driven alike produce identical readings, tick for tick.
    """

    def __init__(self, scenario: Scenario, config: PlantConfig | None = None, seed: int | None = None) -> None:
        self.scenario = scenario
        self.config = config or PlantConfig()
        base = scenario.seed if seed is None else seed
        self._sonar_rng = np.random.default_rng([_SONAR_STREAM, base])
        self._position_rng = np.random.default_rng([_POSITION_STREAM, base])
        self._heading_rng = np.random.default_rng([_HEADING_STREAM, base])
        self.movers = Movers(
            scenario.grid,
            scenario.mover_starts,
            scenario.config.mover_radius_m,
            scenario.config.mover_speed_mps,
            np.random.default_rng([_MOVER_STREAM, scenario.seed]),
            keep_clear_m=self.config.mover_keep_clear_m,
            patience_ticks=self.config.mover_patience_ticks,
        )
        n, e = (float(v) for v in scenario.start)
        self.state = RobotState(n, e, scenario.start_heading)
        self.time_s = 0.0
        self.ticks = 0
        self.distance_m = 0.0
        self.collisions_static = 0
        self.collisions_dynamic = 0
        self.contact_ticks = 0
        self.contact_static = False
        self.contact_dynamic = False
        self._ray_offsets = self.config.sonar.ray_offsets_rad().reshape(3, -1)
        self._ray_offsets.setflags(write=False)  # shared between deep copies
        mount = self.config.sonar.mount_radius_m
        self._mount_m = self.config.robot.radius_m if mount is None else mount
        self._true_cm: FloatArray | None = None
        cell = scenario.grid.cell_m
        self._cull_m = self.config.sonar.max_range_cm / 100.0 + self._mount_m + cell * math.sqrt(0.5) + 0.01
        self._in_range: dict[tuple[int, int], FloatArray] = {}
        self._near: dict[tuple[int, int], BoxList] = {}
        self._radius_m = self.config.robot.radius_m
        self._goal = (float(scenario.goal[0]), float(scenario.goal[1]))  # floats: read every tick
        self._fan: tuple[float, FloatArray, FloatArray, FloatArray] | None = None
        self._log: list[tuple[float, float, float, float, float]] = [(0.0, n, e, self.state.heading, 0.0)]
        self._mover_log: list[FloatArray] = [self.movers.positions.copy()] if self.config.log_movers else []

    def __deepcopy__(self, memo: dict[int, Any]) -> Plant:
        # The scenario and config are immutable, the ray offsets and cached ray directions read-only; the logs
        # and box caches hold immutable items (tuples, arrays never written), so copying the containers suffices.
        return deepcopy_sharing(self, memo, _SHARED, _SHALLOW)

    # --- ground truth -------------------------------------------------------------------------

    @property
    def position(self) -> FloatArray:
        """True centre (north, east), metres."""
        return np.array([self.state.north, self.state.east])

    @property
    def heading(self) -> float:
        """True heading, radians clockwise from north, in [-π, π)."""
        return self.state.heading

    @property
    def speed(self) -> float:
        """True forward speed, m/s."""
        return self.state.speed

    @property
    def collided(self) -> bool:
        """Whether any collision has happened so far."""
        return self.collisions_static + self.collisions_dynamic > 0

    @property
    def collisions(self) -> int:
        """Collisions of both kinds so far."""
        return self.collisions_static + self.collisions_dynamic

    def goal_distance(self) -> float:
        """True distance (m) from the robot centre to the goal."""
        g_n, g_e = self._goal
        return math.hypot(g_n - self.state.north, g_e - self.state.east)

    def at_goal(self, radius_m: float = DEFAULT_GOAL_RADIUS_M) -> bool:
        """Whether the robot centre is within ``radius_m`` of the goal."""
        return self.goal_distance() < radius_m

    @property
    def trajectory(self) -> FloatArray:
        """One row per tick (the start included): time s, north m, east m, heading rad, speed m/s."""
        return np.asarray(self._log)

    @property
    def mover_trajectory(self) -> FloatArray:
        """Moving obstacle centres per tick (ticks, k, 2), if ``log_movers`` is on (else empty)."""
        return np.asarray(self._mover_log) if self._mover_log else np.zeros((0, len(self.movers), 2))

    # --- the tick -----------------------------------------------------------------------------

    def step(self, dt_s: float = TICK_S, steering_deg: float | None = None, speed_mps: float | None = None) -> bool:
        """Advance ``dt_s`` seconds; returns whether a collision began on this tick.

        ``steering_deg`` (clockwise-positive, relative to the current heading)
        and ``speed_mps`` form a new command; ``None`` for both means no new
        command this tick (the last one goes on: its remaining turn and its
        speed). Giving only one of them raises ``ValueError``, as do a
        non-positive ``dt_s`` and non-finite values.

        Order within a tick: (1) a new command, if any, replaces the old one; (2) the robot moves — a
        move that would overlap a static box or a moving obstacle stops at the point of first contact
        (found by bisection; the robot still turns, its speed drops to 0) and counts as contact; (3) the
        moving obstacles move, waiting for the robot rather than driving into it. A *collision* is the
        start of a contact: touching the same kind of obstacle on consecutive ticks counts once.
        Collisions are counted per kind: static (walls and boxes) and dynamic (moving obstacles).
        """
        if not dt_s > 0:
            raise ValueError(f"dt must be positive, got {dt_s!r}")
        if (steering_deg is None) != (speed_mps is None):
            raise ValueError("give both steering and speed, or neither")
        if steering_deg is not None and speed_mps is not None:
            apply_command(self.state, self.config.robot, float(steering_deg), float(speed_mps))
        began = self._move_robot(dt_s)
        self.movers.step(dt_s, np.array([self.state.north, self.state.east]), self.config.robot.radius_m)
        self.time_s += dt_s
        self.ticks += 1
        self._true_cm = None
        s = self.state
        self._log.append((self.time_s, s.north, s.east, s.heading, s.speed))
        if self.config.log_movers:
            self._mover_log.append(self.movers.positions.copy())
        return began

    def _move_robot(self, dt_s: float) -> bool:
        """Move the robot, stopping it at first contact; count contacts; returns whether a collision began."""
        s = self.state
        north, east, heading = advance(s, self.config.robot, dt_s)
        s.heading = heading
        hit_static, hit_dynamic = self._overlaps(north, east)
        if hit_static or hit_dynamic:
            north, east = self._contact_point(north, east)
            s.speed = 0.0
            self.contact_ticks += 1
        self.distance_m += math.hypot(north - s.north, east - s.east)
        s.north, s.east = north, east
        began_static = hit_static and not self.contact_static
        began_dynamic = hit_dynamic and not self.contact_dynamic
        self.collisions_static += began_static
        self.collisions_dynamic += began_dynamic
        self.contact_static, self.contact_dynamic = hit_static, hit_dynamic
        return began_static or began_dynamic

    def _overlaps(self, north: float, east: float) -> tuple[bool, bool]:
        """Whether the robot disc at (north, east) would overlap a static box, a moving obstacle."""
        r = self._radius_m
        hit_static = not self._surely_clear(north, east, r) and disc_at_hits_box_list(
            north, east, r, self._boxes_near(north, east)
        )
        return hit_static, disc_at_hits_discs(north, east, r, self.movers.positions, self.movers.radii)

    def _boxes_near(self, north: float, east: float) -> BoxList:
        """The static boxes the robot disc could touch from anywhere in the grid cell of (north, east), cached per
        cell: a box further than radius + half the cell's diagonal (+1 cm) from the cell centre cannot touch it, so
        leaving it out changes no answer (and a loop over the few left is faster than numpy over all)."""
        cell_m = self.scenario.grid.cell_m
        key = (int(north // cell_m), int(east // cell_m))
        near = self._near.get(key)
        if near is None:
            centre = (np.array(key, dtype=np.float64) + 0.5) * cell_m
            keep = point_box_distance(centre, self.scenario.boxes)[0] <= self._radius_m + cell_m * 0.7072 + 0.01
            near = self._near[key] = box_list(Boxes(self.scenario.boxes.lo[keep], self.scenario.boxes.hi[keep]))
        return near

    def _contact_point(self, north: float, east: float) -> tuple[float, float]:
        """The furthest free point on the segment from the current position towards (north, east).

        Bisection to about 0.1 mm, so a robot pushing on stays in contact (one collision, not a
        bump per tick).
        """
        n0, e0 = self.state.north, self.state.east
        lo, hi = 0.0, 1.0
        for _ in range(8):
            mid = 0.5 * (lo + hi)
            if any(self._overlaps(n0 + mid * (north - n0), e0 + mid * (east - e0))):
                hi = mid
            else:
                lo = mid
        return n0 + lo * (north - n0), e0 + lo * (east - e0)

    def _surely_clear(self, north: float, east: float, radius_m: float) -> bool:
        """Quick test on the clearance grid: no static box can touch a disc at (north, east)."""
        grid = self.scenario.grid
        i, j = int(north // grid.cell_m), int(east // grid.cell_m)
        ni, nj = grid.shape
        if not (0 <= i < ni and 0 <= j < nj):
            return False
        return bool(grid.clearance[i, j] >= radius_m + grid.cell_m * 0.7072)

    # --- sensors ------------------------------------------------------------------------------

    def true_ranges_cm(self) -> FloatArray:
        """Noise-free ranges (left, front, right), cm from the body edge; ``inf`` = no echo in the cone."""
        if self._true_cm is None:
            self._true_cm = self._cast_sonars()
        return self._true_cm

    def _cast_sonars(self) -> FloatArray:
        """Rays fan out from the robot centre; a reading is the hit distance minus the mount radius."""
        s = self.state
        dn, de, inv = self._ray_directions(s.heading)
        d = fan_slab_distances(s.north, s.east, inv, self._edges_in_range(s.north, s.east))
        if len(self.movers):
            d = np.minimum(d, fan_disc_ray_distances(s.north, s.east, dn, de, self.movers.positions, self.movers.radii))
        result: FloatArray = np.maximum(d.reshape(3, -1).min(axis=1) - self._mount_m, 0.0) * 100.0
        return result

    def _ray_directions(self, heading: float) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Direction components (rays, 1) and inverse directions of the sonar rays at ``heading``; kept while the
        heading stays the same (driving straight), as it often does. (−0.0 and 0.0 give the same rays: every
        offset but the front ray's 0.0 is non-zero, and ±0.0 + 0.0 = 0.0.)"""
        fan = self._fan
        if fan is None or fan[0] != heading:
            rays = (heading + self._ray_offsets).reshape(-1, 1)  # a column: rays × discs in fan_disc_ray_distances
            dn, de = np.cos(rays), np.sin(rays)
            inv = inverse_directions(dn[:, 0], de[:, 0])
            for arr in (dn, de, inv):
                arr.setflags(write=False)  # shared between deep copies
            fan = self._fan = (heading, dn, de, inv)
        return fan[1], fan[2], fan[3]

    def _edges_in_range(self, north: float, east: float) -> FloatArray:
        """The static boxes a sonar could see from anywhere in the robot's grid cell, as :func:`slab_edges`
        (cached per cell)."""
        cell_m = self.scenario.grid.cell_m
        key = (int(north // cell_m), int(east // cell_m))
        edges = self._in_range.get(key)
        if edges is None:
            centre = (np.array(key, dtype=np.float64) + 0.5) * cell_m
            near = point_box_distance(centre, self.scenario.boxes)[0] <= self._cull_m
            edges = self._in_range[key] = slab_edges(Boxes(self.scenario.boxes.lo[near], self.scenario.boxes.hi[near]))
        return edges

    def read_sonars(self) -> SonarReading:
        """One reading of the three sonars (left, front, right): whole cm, ``None`` for a dropout."""
        return quantise_ranges(self.true_ranges_cm(), self.config.sonar, self._sonar_rng)

    def read_position(self) -> tuple[float, float]:
        """The position fix (north, east), metres."""
        return noisy_position(self.state.north, self.state.east, self.config.pose, self._position_rng)

    def read_heading(self) -> float:
        """The heading reading, radians clockwise from north, in [-π, π)."""
        return noisy_heading(self.state.heading, self.config.pose, self._heading_rng)

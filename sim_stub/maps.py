"""Scenarios: a room, its obstacles, a start and a goal — reproducible from a seed.

Three map types after the paper's Section 4 (our reading; :class:`MapType` and :class:`MapConfig` hold
the figures): **Regular**, shelves of 0.4 m elements in a grid of slots with 1.2 m aisles (14 m × 14 m);
**Random**, 0.4 m square elements that touch or keep at least 0.8 m apart (14 m × 14 m); **Free**, sparse
0.25 m posts on a jittered lattice (20 m × 20 m). Walls enclose every room; a fraction of the ``n``
obstacle elements are moving discs (:mod:`sim_stub.movers`).

Start and goal are cell centres in the largest connected free region of the grid inflated by the robot
radius, each with at least 0.5 m clearance from any static box, 5 m to 12 m apart in a straight line —
so a 0.2 m/s robot needs roughly 250 to 900 ticks of 100 ms; the start heading is random. Everything is
drawn from generators seeded by ``(seed, stream)``, so ``Scenario.generate(map_type, n, seed)`` always
returns the same scenario.
"""

from __future__ import annotations

import enum
import functools
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from sim_stub.geometry import Boxes, FloatArray, boxes_gap, wrap_angle
from sim_stub.grid import IntArray, OccupancyGrid, astar, largest_component, polyline_length, smooth_path

ROBOT_RADIUS_M = 0.23
"""Collision radius of the Pioneer 3-DX sized robot (body ≈ 0.45 m × 0.38 m)."""

OBSTACLE_COUNTS = (50, 100, 150)
"""The paper's obstacle element counts."""

_LAYOUT_STREAM, _ENDPOINT_STREAM, _MOVER_STREAM = 1, 2, 3
_MAX_LAYOUT_ATTEMPTS = 20


class MapType(str, enum.Enum):  # noqa: UP042 (StrEnum formats differently: behaviour kept)
    """The paper's three environment families (Section 4; our reading, the figures in :class:`MapConfig`).

    - **Regular**: a grid template of shelf slots; shelves (rows of 0.4 m
      elements, up to five per shelf, 0.4 m deep) fill randomly chosen slots,
      leaving 1.2 m aisles and 1.0 m cross gaps. Room 14 m × 14 m.
    - **Random**: 0.4 m square elements at random positions. Two elements either
      touch or overlap (forming clusters) or keep a gap of at least 0.8 m, so
      there are no slots the robot almost fits through. Room 14 m × 14 m.
    - **Free**: sparse 0.25 m posts on a jittered lattice (pitch ≈ 1.38 m, at
      least 0.8 m between posts) in a larger 20 m × 20 m room.

    The obstacle count ``n`` is the number of obstacle *elements*; a fraction
    (10 % by default, rounded) of them are moving discs (radius 0.2 m, 0.15 m/s)
    that follow shortest paths to random goals (see :mod:`sim_stub.movers`). A
    shelf of k elements is stored as one box. Walls enclose every room.
    """

    REGULAR = "regular"
    RANDOM = "random"
    FREE = "free"

    @classmethod
    def parse(cls, value: str | MapType) -> MapType:
        """A map type from its name (case-insensitive); raises ``ValueError`` otherwise."""
        try:
            return cls(str(value.value if isinstance(value, MapType) else value).lower())
        except ValueError:
            names = ", ".join(m.value for m in cls)
            raise ValueError(f"unknown map type {value!r}; expected one of {names}") from None


@dataclass(frozen=True)
class MapConfig:
    """Geometry knobs of scenario generation. Lengths in metres, speeds in m/s."""

    cell_m: float = 0.2
    """Occupancy grid cell size."""
    wall_thickness_m: float = 0.2
    robot_radius_m: float = ROBOT_RADIUS_M
    """Radius the grid is inflated by for the robot's paths, start and goal."""
    endpoint_clearance_m: float = 0.5
    """Minimum distance from start / goal (centre) to any static box."""
    start_goal_min_m: float = 5.0
    start_goal_max_m: float = 12.0
    moving_fraction: float = 0.1
    """Share of the obstacle elements that move (rounded to the nearest integer)."""
    mover_radius_m: float = 0.2
    mover_speed_mps: float = 0.15
    mover_keep_away_m: float = 1.5
    """Moving obstacles start at least this far from the robot's start and goal."""
    element_m: float = 0.4
    """Side of a Regular / Random element."""
    post_m: float = 0.25
    """Side of a Free post."""
    random_min_gap_m: float = 0.8
    """Random: elements touch, or keep at least this gap."""


ROOM_SIZE_M: dict[MapType, tuple[float, float]] = {
    MapType.REGULAR: (14.0, 14.0),
    MapType.RANDOM: (14.0, 14.0),
    MapType.FREE: (20.0, 20.0),
}
"""Room interior (north, east) in metres per map type."""


@dataclass(frozen=True, eq=False)
class Scenario:
    """One reproducible world: room, static boxes, moving-obstacle starts, start and goal.

    Build with :meth:`generate`. Immutable (arrays are read-only); equal
    arguments return the very same (cached) object.
    """

    map_type: MapType
    n_obstacles: int
    seed: int
    config: MapConfig
    room_m: tuple[float, float]
    """Room interior (north, east), metres; walls lie outside it."""
    boxes: Boxes
    """Static geometry: walls first (``n_walls`` of them), then obstacles."""
    n_walls: int
    n_static_elements: int
    grid: OccupancyGrid
    start: FloatArray
    """Robot start (north, east), metres."""
    start_heading: float
    """Robot start heading, radians clockwise from north, in [-π, π)."""
    goal: FloatArray
    mover_starts: FloatArray
    """Moving obstacle start centres (k, 2), metres."""
    guidance_cells: IntArray
    """A* path (n, 2) of cells from start to goal on the static map inflated by the robot radius."""
    guidance_m: float
    """Length (m) of the guidance path, start and goal points included."""
    shortest_m: float
    """Shortest collision-free path length (m): the guidance path after string pulling."""
    attempt: int = field(default=0)
    """Layout attempts needed before a valid start/goal pair was found (0 = first)."""

    @classmethod
    def generate(
        cls, map_type: MapType | str, n_obstacles: int, seed: int, config: MapConfig | None = None
    ) -> Scenario:
        """The scenario for ``(map_type, n_obstacles, seed)``; raises ``ValueError`` on bad arguments."""
        kind = MapType.parse(map_type)
        if isinstance(n_obstacles, bool) or not isinstance(n_obstacles, int | np.integer) or n_obstacles < 0:
            raise ValueError(f"obstacle count must be a non-negative integer, got {n_obstacles!r}")
        if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
            raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
        return _generate_cached(kind, int(n_obstacles), int(seed), config or MapConfig())

    @classmethod
    def from_layout(
        cls,
        room_m: tuple[float, float],
        obstacles: Boxes,
        start: tuple[float, float],
        goal: tuple[float, float],
        *,
        start_heading: float = 0.0,
        mover_starts: FloatArray | None = None,
        config: MapConfig | None = None,
        seed: int = 0,
    ) -> Scenario:
        """A hand-made scenario (tests, bench fixtures): walls are added around ``room_m``.

        Raises ``ValueError`` when start or goal is blocked or the goal is unreachable.
        """
        config = config or MapConfig()
        boxes = (walls := _walls(room_m, config.wall_thickness_m)).concat(obstacles)
        grid = OccupancyGrid.from_boxes(boxes, room_m[0], room_m[1], config.cell_m)
        free = grid.free(config.robot_radius_m)
        a, b = np.asarray(start, dtype=np.float64), np.asarray(goal, dtype=np.float64)
        try:
            path = astar(free, grid.cell_of(a), grid.cell_of(b))
        except ValueError as error:
            raise ValueError(f"start or goal not free: {error}") from error
        if path is None:
            raise ValueError("the goal cannot be reached from the start")
        movers = np.zeros((0, 2)) if mover_starts is None else np.asarray(mover_starts, dtype=np.float64)
        heading = wrap_angle(float(start_heading))
        return _assemble(MapType.FREE, len(obstacles) + len(movers), seed, config, room_m, boxes, len(walls),
                         len(obstacles), grid, a, b, heading, movers.reshape(-1, 2), path, 0)  # fmt: skip

    def __deepcopy__(self, memo: dict[int, Any]) -> Scenario:
        return self  # immutable (frozen, read-only arrays), like the cached object itself: copies share it

    @property
    def n_movers(self) -> int:
        """Number of moving obstacles."""
        return int(self.mover_starts.shape[0])

    @property
    def straight_m(self) -> float:
        """Straight-line distance start → goal, metres."""
        return float(np.hypot(*(self.goal - self.start)))

    @property
    def manhattan_m(self) -> float:
        """Manhattan distance start → goal (north + east), metres (the paper's moving-cost denominator)."""
        return float(np.abs(self.goal - self.start).sum())

    @property
    def name(self) -> str:
        """E.g. ``"free50-s3"``."""
        return f"{self.map_type.value}{self.n_obstacles}-s{self.seed}"

    def guidance_points(self) -> FloatArray:
        """The guidance path as points (n, 2), metres, starting at the start and ending at the goal."""
        pts = self.grid.centre_of(self.guidance_cells)
        pts[0], pts[-1] = self.start, self.goal
        return pts


@functools.lru_cache(maxsize=128)
def _generate_cached(kind: MapType, n: int, seed: int, config: MapConfig) -> Scenario:
    n_movers = round(n * config.moving_fraction)
    room = ROOM_SIZE_M[kind]
    walls = _walls(room, config.wall_thickness_m)
    for attempt in range(_MAX_LAYOUT_ATTEMPTS):
        layout_rng = np.random.default_rng([_LAYOUT_STREAM, seed, attempt])
        obstacles = _LAYOUTS[kind](n - n_movers, room, config, layout_rng, walls)
        boxes = walls.concat(obstacles)
        grid = OccupancyGrid.from_boxes(boxes, room[0], room[1], config.cell_m)
        endpoint_rng = np.random.default_rng([_ENDPOINT_STREAM, seed, attempt])
        picked = _pick_endpoints(grid, config, endpoint_rng)
        if picked is None:
            continue
        start, goal, heading, path = picked
        mover_rng = np.random.default_rng([_MOVER_STREAM, seed, attempt])
        movers = _place_movers(grid, config, n_movers, start, goal, mover_rng)
        if movers is None:
            continue
        return _assemble(kind, n, seed, config, room, boxes, len(walls), n - n_movers, grid,
                         start, goal, heading, movers, path, attempt)  # fmt: skip
    raise RuntimeError(f"no valid {kind.value}{n} scenario for seed {seed} after {_MAX_LAYOUT_ATTEMPTS} layouts")


def _assemble(
    kind: MapType,
    n: int,
    seed: int,
    config: MapConfig,
    room: tuple[float, float],
    boxes: Boxes,
    n_walls: int,
    n_static: int,
    grid: OccupancyGrid,
    start: FloatArray,
    goal: FloatArray,
    heading: float,
    movers: FloatArray,
    path: IntArray,
    attempt: int,
) -> Scenario:
    pts = grid.centre_of(path)
    pts[0], pts[-1] = start, goal
    smooth = smooth_path(pts, boxes, config.robot_radius_m)
    for arr in (start, goal, movers, path):
        arr.setflags(write=False)
    return Scenario(kind, n, seed, config, room, boxes, n_walls, n_static, grid, start, heading, goal,
                    movers, path, polyline_length(pts), polyline_length(smooth), attempt)  # fmt: skip


def _walls(room: tuple[float, float], t: float) -> Boxes:
    """Four wall boxes just outside the interior ``[0, north] × [0, east]``."""
    n, e = room
    lo = np.array([[-t, -t], [n, -t], [0.0, -t], [0.0, e]])
    hi = np.array([[0.0, e + t], [n + t, e + t], [n, 0.0], [n, e + t]])
    return Boxes(lo, hi)


def _regular_layout(
    n_static: int, room: tuple[float, float], config: MapConfig, rng: np.random.Generator, walls: Boxes
) -> Boxes:
    """Shelves of up to five elements in randomly chosen slots of a fixed template."""
    e = config.element_m
    per_shelf, row_pitch, col_pitch, margin = 5, 1.6, 3.0, 1.0
    rows = int((room[0] - 2 * margin - e) // row_pitch) + 1
    cols = int((room[1] - 2 * margin - per_shelf * e) // col_pitch) + 1
    shelves = [per_shelf] * (n_static // per_shelf) + ([n_static % per_shelf] if n_static % per_shelf else [])
    if len(shelves) > rows * cols:
        raise ValueError(f"regular template holds {rows * cols * per_shelf} elements, asked for {n_static}")
    slots = rng.permutation(rows * cols)[: len(shelves)]
    lo = np.empty((len(shelves), 2))
    hi = np.empty((len(shelves), 2))
    for k, (slot, length) in enumerate(zip(slots, shelves, strict=True)):
        r, c = divmod(int(slot), cols)
        north = margin + r * row_pitch
        east = margin + c * col_pitch + (per_shelf - length) * e / 2.0
        lo[k] = (north, east)
        hi[k] = (north + e, east + length * e)
    return Boxes(lo, hi)


def _random_layout(
    n_static: int, room: tuple[float, float], config: MapConfig, rng: np.random.Generator, walls: Boxes
) -> Boxes:
    """Elements at random positions; each touches its neighbours or keeps the minimum gap."""
    e, gap = config.element_m, config.random_min_gap_m
    placed = walls
    count = 0
    for _ in range(200 * max(n_static, 1)):
        if count == n_static:
            break
        corner = rng.uniform((0.0, 0.0), (room[0] - e, room[1] - e))
        g = boxes_gap(corner, corner + e, placed)
        if np.all((g <= 0.0) | (g >= gap)):
            placed = placed.concat(Boxes(corner[None], corner[None] + e))
            count += 1
    if count < n_static:
        raise RuntimeError(f"could only place {count} of {n_static} random elements")
    return Boxes(placed.lo[len(walls) :], placed.hi[len(walls) :])


def _free_layout(
    n_static: int, room: tuple[float, float], config: MapConfig, rng: np.random.Generator, walls: Boxes
) -> Boxes:
    """Posts on randomly chosen sites of a jittered 13 × 13 lattice."""
    p, margin, sites_per_side = config.post_m, 1.0, 13
    pitch_n = (room[0] - 2 * margin) / sites_per_side
    pitch_e = (room[1] - 2 * margin) / sites_per_side
    if n_static > sites_per_side**2:
        raise ValueError(f"free lattice holds {sites_per_side**2} posts, asked for {n_static}")
    jitter = 0.12 * min(pitch_n, pitch_e)
    sites = rng.permutation(sites_per_side**2)[:n_static]
    r, c = np.divmod(sites, sites_per_side)
    centres = np.stack([margin + (r + 0.5) * pitch_n, margin + (c + 0.5) * pitch_e], axis=1)
    centres = centres + rng.uniform(-jitter, jitter, size=centres.shape)
    return Boxes.from_centres(centres, np.array([p / 2, p / 2]))


_LAYOUTS = {MapType.REGULAR: _regular_layout, MapType.RANDOM: _random_layout, MapType.FREE: _free_layout}


def _pick_endpoints(
    grid: OccupancyGrid, config: MapConfig, rng: np.random.Generator, tries: int = 200
) -> tuple[FloatArray, FloatArray, float, IntArray] | None:
    """Start, goal, start heading and the A* guidance path; ``None`` if no valid pair is found."""
    free = grid.free(config.robot_radius_m)
    region = largest_component(free)
    candidates = np.argwhere(region & (grid.clearance >= config.endpoint_clearance_m))
    if len(candidates) < 2:
        return None
    centres = grid.centre_of(candidates)
    for _ in range(tries):
        a = int(rng.integers(len(candidates)))
        d = np.hypot(*(centres - centres[a]).T)
        ok = np.flatnonzero((d >= config.start_goal_min_m) & (d <= config.start_goal_max_m))
        if len(ok) == 0:
            continue
        b = int(ok[rng.integers(len(ok))])
        path = astar(free, tuple(candidates[a]), tuple(candidates[b]))
        if path is None:  # cannot happen inside one component; kept as a guard
            continue
        heading = float(rng.uniform(-math.pi, math.pi))
        return centres[a].copy(), centres[b].copy(), heading, path
    return None


def _place_movers(
    grid: OccupancyGrid,
    config: MapConfig,
    count: int,
    start: FloatArray,
    goal: FloatArray,
    rng: np.random.Generator,
) -> FloatArray | None:
    """Moving obstacle start centres, apart from each other and from start and goal."""
    if count == 0:
        return np.zeros((0, 2))
    region = largest_component(grid.free(config.robot_radius_m)) & grid.free(config.mover_radius_m + 0.05)
    cells = np.argwhere(region)
    centres = grid.centre_of(cells)
    far = (np.hypot(*(centres - start).T) >= config.mover_keep_away_m) & (
        np.hypot(*(centres - goal).T) >= config.mover_keep_away_m
    )
    centres = centres[far]
    chosen: list[FloatArray] = []
    for idx in rng.permutation(len(centres)):
        c = centres[idx]
        if all(np.hypot(*(c - o)) >= 4 * config.mover_radius_m for o in chosen):
            chosen.append(c)
            if len(chosen) == count:
                return np.asarray(chosen)
    return None

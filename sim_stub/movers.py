"""Moving obstacles, G2RL-style: each follows its own shortest path to random goals.

Each mover is a disc. It plans on the static grid inflated by its radius
(Dijkstra on :class:`~sim_stub.grid.GridGraph`), picks a random reachable goal
at least ``min_leg_m`` away, and walks the cell-centre polyline at constant
speed (any tick length). Movers ignore each other (they pass
through one another, like pedestrians in a 2-D plan) but are polite to the
robot: a mover whose next point would come within ``keep_clear_m`` of the
robot's disc waits, and after ``patience_ticks`` of waiting picks a new goal.
So a mover never drives into the robot; only the robot can drive into a mover.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from sim_stub.copying import deepcopy_sharing
from sim_stub.geometry import FloatArray
from sim_stub.grid import GridGraph, IntArray, OccupancyGrid

MIN_LEG_M = 2.0
"""A new goal is at least this far away along the grid ..."""
MAX_LEG_M = 10.0
"""... and at most this far (it bounds the Dijkstra search)."""

Point = tuple[float, float]
Leg = tuple[Point, ...]
"""A mover's path: cell-centre points (north, east m) from where it planned to its goal."""

_SHALLOW = frozenset({"_legs", "_vertex", "_a", "_b", "_len", "_s", "_waited"})
"""Movers' lists of immutable items: a deep copy copies these one level deep."""


class Movers:
    """The moving obstacles of one plant. Mutable; advanced by :meth:`step`.

    State is kept per mover (current segment ends, length and progress) in
    Python lists; ``positions`` (k, 2) is the public array, updated in place.
    """

    def __init__(
        self,
        grid: OccupancyGrid,
        starts: FloatArray,
        radius_m: float,
        speed_mps: float,
        rng: np.random.Generator,
        *,
        keep_clear_m: float = 0.1,
        patience_ticks: int = 30,
    ) -> None:
        if speed_mps < 0:
            raise ValueError(f"mover speed must be >= 0, got {speed_mps}")
        k = len(starts)
        self.grid = grid
        self.radius_m = radius_m
        self.speed_mps = speed_mps
        self.keep_clear_m = keep_clear_m
        self.patience_ticks = patience_ticks
        self.positions = np.array(starts, dtype=np.float64).reshape(-1, 2)
        self.radii = np.full(k, radius_m)
        self._rng = rng
        self._graph = GridGraph(grid.free(radius_m + 0.05), grid.cell_m) if k else None
        # Per-mover state in Python lists and tuples: with at most a few dozen movers, scalar float arithmetic
        # (the same IEEE operations numpy does elementwise) is several times faster than numpy calls on tiny arrays.
        starts_ne = [(n, e) for n, e in self.positions.tolist()]
        self._legs: list[Leg] = [(p,) for p in starts_ne]
        self._vertex = [0] * k
        self._a = list(starts_ne)
        self._b = list(starts_ne)
        self._len = [0.0] * k
        self._s = [0.0] * k
        self._waited = [0] * k
        for i in range(k):
            self._replan(i)

    def __len__(self) -> int:
        return int(self.positions.shape[0])

    def __deepcopy__(self, memo: dict[int, Any]) -> Movers:
        # The grid and graph never change; the per-mover lists hold immutable items (tuples, floats, ints).
        return deepcopy_sharing(self, memo, frozenset({"grid", "_graph"}), _SHALLOW)

    def _replan(self, k: int) -> None:
        """Give mover ``k`` a new leg: its shortest path to a random reachable goal."""
        self._legs[k] = tuple((n, e) for n, e in self._plan(self.positions[k]).tolist())
        self._vertex[k] = 0
        self._waited[k] = 0
        self._set_segment(k, 0, 0.0)

    def _plan(self, origin: FloatArray) -> FloatArray:
        assert self._graph is not None
        cell = self.grid.cell_of(origin)
        if not self._graph.free[cell] or self.speed_mps == 0:
            return origin[None].copy()
        dist, pred = self._graph.tree(cell, MAX_LEG_M)
        reachable = np.flatnonzero(np.isfinite(dist) & (dist >= MIN_LEG_M))
        if len(reachable) == 0:
            return origin[None].copy()
        goal = int(reachable[self._rng.integers(len(reachable))])
        cells: IntArray = self._graph.path(pred, cell, goal)
        return np.vstack([origin[None], self.grid.centre_of(cells[1:])])

    def _set_segment(self, k: int, vertex: int, s: float) -> None:
        """Put mover ``k`` on the segment starting at ``vertex`` of its leg, ``s`` metres along it."""
        leg = self._legs[k]
        a, b = leg[vertex], leg[min(vertex + 1, len(leg) - 1)]
        self._vertex[k] = vertex
        self._a[k], self._b[k] = a, b
        self._len[k] = math.hypot(b[0] - a[0], b[1] - a[1])
        self._s[k] = s

    def _done(self, k: int) -> bool:
        """Whether mover ``k`` reached the end of a (moving) leg."""
        return len(self._legs[k]) > 1 and self._vertex[k] >= len(self._legs[k]) - 2 and self._s[k] >= self._len[k]

    def step(self, dt_s: float, robot: FloatArray, robot_radius_m: float) -> None:
        """Advance every mover by ``dt_s`` seconds, waiting for the robot at ``robot`` (north, east m)."""
        count = len(self)
        if count == 0:
            return
        ds = self.speed_mps * dt_s
        robot_n, robot_e = float(robot[0]), float(robot[1])
        clear = robot_radius_m + self.radius_m + self.keep_clear_m
        clear2 = clear * clear
        positions = self.positions.tolist()
        crossing: list[int] = []
        blocked: list[int] = []
        for k in range(count):
            s_new = self._s[k] + ds
            length = self._len[k]
            walked: tuple[int, float] | None = None
            if s_new > length:  # past the segment's end: walk on along the leg
                crossing.append(k)
                vertex, s_seg, (cand_n, cand_e) = self._walk(k, s_new)
                walked = (vertex, s_seg)
            else:
                frac = min(s_new / max(length, 1e-12), 1.0)
                (a_n, a_e), (b_n, b_e) = self._a[k], self._b[k]
                cand_n, cand_e = a_n + frac * (b_n - a_n), a_e + frac * (b_e - a_e)
            d_n, d_e = cand_n - robot_n, cand_e - robot_e
            if d_n * d_n + d_e * d_e < clear2:  # would come too close to the robot: wait
                blocked.append(k)
                continue
            positions[k] = [cand_n, cand_e]
            self._s[k] = s_new
            self._waited[k] = 0
            if walked is not None:
                self._set_segment(k, *walked)
        self.positions[:] = positions  # in place: the array is public
        for k in blocked:
            self._waited[k] += 1
            if self._waited[k] >= self.patience_ticks:
                self._replan(k)
        for k in crossing:
            if self._done(k):
                self._replan(k)

    def _walk(self, k: int, s: float) -> tuple[int, float, Point]:
        """Vertex, distance along its segment, and the point ``s`` metres past vertex ``_vertex[k]``."""
        leg = self._legs[k]
        vertex = self._vertex[k]
        while vertex + 2 < len(leg):
            (a_n, a_e), (b_n, b_e) = leg[vertex], leg[vertex + 1]
            length = math.hypot(b_n - a_n, b_e - a_e)
            if s <= length:
                break
            s -= length
            vertex += 1
        (a_n, a_e), (b_n, b_e) = leg[vertex], leg[min(vertex + 1, len(leg) - 1)]
        length = math.hypot(b_n - a_n, b_e - a_e)
        s = min(s, length)
        if length == 0:
            return vertex, s, (b_n, b_e)
        q = s / length
        return vertex, s, (a_n + q * (b_n - a_n), a_e + q * (b_e - a_e))

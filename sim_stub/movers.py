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


class Movers:
    """The moving obstacles of one plant. Mutable; advanced by :meth:`step`.

    State is kept in arrays (current segment ends, length and progress) so a
    tick is a few vector operations; only movers that pass a path vertex,
    wait or re-plan take the scalar path.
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
        self._legs: list[FloatArray] = [self.positions[i : i + 1].copy() for i in range(k)]
        self._vertex = [0] * k
        self._a = self.positions.copy()
        self._b = self.positions.copy()
        self._len = np.zeros(k)
        self._s = np.zeros(k)
        self._waited = np.zeros(k, dtype=np.int64)
        for i in range(k):
            self._replan(i)

    def __len__(self) -> int:
        return int(self.positions.shape[0])

    def __deepcopy__(self, memo: dict[int, Any]) -> Movers:
        # The grid and graph never change; legs are read-only arrays, so a copy of the list is a full copy.
        return deepcopy_sharing(self, memo, frozenset({"grid", "_graph"}), frozenset({"_legs"}))

    def _replan(self, k: int) -> None:
        """Give mover ``k`` a new leg: its shortest path to a random reachable goal."""
        leg = self._plan(self.positions[k])
        leg.setflags(write=False)  # shared between deep copies (see __deepcopy__)
        self._legs[k] = leg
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
        self._vertex[k] = vertex
        self._a[k] = leg[vertex]
        self._b[k] = leg[min(vertex + 1, len(leg) - 1)]
        self._len[k] = math.hypot(*(leg[min(vertex + 1, len(leg) - 1)] - leg[vertex]).tolist())
        self._s[k] = s

    def _done(self, k: int) -> bool:
        """Whether mover ``k`` reached the end of a (moving) leg."""
        return len(self._legs[k]) > 1 and self._vertex[k] >= len(self._legs[k]) - 2 and self._s[k] >= self._len[k]

    def step(self, dt_s: float, robot: FloatArray, robot_radius_m: float) -> None:
        """Advance every mover by ``dt_s`` seconds, waiting for the robot at ``robot`` (north, east m)."""
        if len(self) == 0:
            return
        ds = self.speed_mps * dt_s
        s_new = self._s + ds
        crossing = np.flatnonzero(s_new > self._len)
        frac = np.minimum(s_new / np.maximum(self._len, 1e-12), 1.0)
        cand = self._a + frac[:, None] * (self._b - self._a)
        pending: dict[int, tuple[int, float]] = {}
        for k in crossing.tolist():
            vertex, s_seg, point = self._walk(k, float(s_new[k]))
            pending[k] = (vertex, s_seg)
            cand[k] = point
        clear = robot_radius_m + self.radius_m + self.keep_clear_m
        d = cand - robot
        blocked = d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1] < clear * clear
        moving = ~blocked
        self.positions[moving] = cand[moving]
        self._s[moving] = s_new[moving]
        self._waited[moving] = 0
        for k, (vertex, s_seg) in pending.items():
            if moving[k]:
                self._set_segment(k, vertex, s_seg)
        for k in np.flatnonzero(blocked).tolist():
            self._waited[k] += 1
            if self._waited[k] >= self.patience_ticks:
                self._replan(k)
        for k in crossing.tolist():
            if self._done(k):
                self._replan(k)

    def _walk(self, k: int, s: float) -> tuple[int, float, FloatArray]:
        """Vertex, distance along its segment, and the point ``s`` metres past vertex ``_vertex[k]``."""
        leg = self._legs[k]
        vertex = self._vertex[k]
        while vertex + 2 < len(leg):
            length = math.hypot(*(leg[vertex + 1] - leg[vertex]).tolist())
            if s <= length:
                break
            s -= length
            vertex += 1
        a, b = leg[vertex], leg[min(vertex + 1, len(leg) - 1)]
        length = math.hypot(*(b - a).tolist())
        s = min(s, length)
        point = b.copy() if length == 0 else a + (s / length) * (b - a)
        return vertex, s, point

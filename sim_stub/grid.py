"""Occupancy grid, A* and shortest path lengths.

The grid covers the room ``[0, north_m] × [0, east_m]`` with square cells of
``cell_m`` metres; cell ``(i, j)`` has its centre at
``((i + 0.5)·cell_m, (j + 0.5)·cell_m)`` (i = north index, j = east index).
Instead of a boolean map the grid keeps each cell centre's *clearance*: the
exact distance (m) to the nearest static box. A disc of radius ``r`` may stand
on a cell when its clearance is at least ``r`` — inflation by any radius is one
comparison.

Moves are 8-connected without corner cutting: a diagonal step needs both
orthogonal neighbours free. A* uses the octile heuristic (admissible and
consistent), so its paths are shortest on that graph.
"""

from __future__ import annotations

import heapq
import math
from collections import deque
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage  # type: ignore[import-untyped]
from scipy.sparse import csr_matrix  # type: ignore[import-untyped]
from scipy.sparse.csgraph import dijkstra  # type: ignore[import-untyped]

from sim_stub.geometry import Boxes, FloatArray, point_box_distance

IntArray = NDArray[np.int64]
BoolArray = NDArray[np.bool_]

SQRT2 = math.sqrt(2.0)
_ORTHO = ((1, 0), (-1, 0), (0, 1), (0, -1))
_DIAG = ((1, 1), (1, -1), (-1, 1), (-1, -1))


@dataclass(frozen=True)
class OccupancyGrid:
    """A room's clearance grid (see the module docstring)."""

    cell_m: float
    clearance: FloatArray
    """Distance (m) from each cell centre to the nearest static box, shape (ni, nj)."""

    @classmethod
    def from_boxes(cls, boxes: Boxes, north_m: float, east_m: float, cell_m: float) -> OccupancyGrid:
        """Clearance grid of a room of ``north_m × east_m`` metres holding ``boxes``."""
        if cell_m <= 0:
            raise ValueError(f"cell size must be positive, got {cell_m}")
        ni, nj = math.ceil(north_m / cell_m - 1e-9), math.ceil(east_m / cell_m - 1e-9)
        centres_n = (np.arange(ni) + 0.5) * cell_m
        centres_e = (np.arange(nj) + 0.5) * cell_m
        clearance = np.empty((ni, nj))
        points = np.empty((nj, 2))
        points[:, 1] = centres_e
        for i in range(ni):
            points[:, 0] = centres_n[i]
            clearance[i] = point_box_distance(points, boxes).min(axis=1) if len(boxes) else np.inf
        clearance.setflags(write=False)
        return cls(cell_m, clearance)

    def __deepcopy__(self, memo: dict[int, Any]) -> OccupancyGrid:
        return self  # immutable (frozen, read-only clearance): copies of a plant share their grid

    @property
    def shape(self) -> tuple[int, int]:
        """(ni, nj) cells."""
        return (int(self.clearance.shape[0]), int(self.clearance.shape[1]))

    def free(self, radius_m: float) -> BoolArray:
        """Cells where a disc of ``radius_m`` fits (the grid inflated by that radius)."""
        result: BoolArray = self.clearance >= radius_m
        return result

    def cell_of(self, point: FloatArray) -> tuple[int, int]:
        """The cell holding ``point`` (north, east m), clamped to the grid."""
        return self.cell_at(float(point[0]), float(point[1]))

    def cell_at(self, north: float, east: float) -> tuple[int, int]:
        """The cell holding (north, east) metres, clamped to the grid (floor division of Python floats: the same
        quotient numpy's float64 gives, without building an array)."""
        ni, nj = self.clearance.shape
        i = min(max(int(north // self.cell_m), 0), ni - 1)
        j = min(max(int(east // self.cell_m), 0), nj - 1)
        return (i, j)

    def centre_of(self, cells: IntArray | tuple[int, int]) -> FloatArray:
        """Centre(s) in metres of cell(s) ``(i, j)``, shape (..., 2)."""
        result: FloatArray = (np.asarray(cells, dtype=np.float64) + 0.5) * self.cell_m
        return result


def largest_component(free: BoolArray) -> BoolArray:
    """The largest 4-connected region of ``free`` (with no corner cutting it is also the 8-connected one)."""
    labels, count = ndimage.label(free)
    if count == 0:
        return np.zeros_like(free)
    sizes = np.bincount(labels.ravel())
    sizes[0] = 0
    result: BoolArray = labels == int(np.argmax(sizes))
    return result


def astar(free: BoolArray, start: tuple[int, int], goal: tuple[int, int]) -> IntArray | None:
    """Shortest 8-connected path (no corner cutting) from ``start`` to ``goal`` cell.

    Returns the cells (n, 2) including both ends, or ``None`` when the goal is
    unreachable. Raises ``ValueError`` when an end is outside the grid or blocked.
    """
    ni, nj = free.shape
    for name, (i, j) in (("start", start), ("goal", goal)):
        if not (0 <= i < ni and 0 <= j < nj):
            raise ValueError(f"{name} cell {(i, j)} outside the {ni}×{nj} grid")
        if not free[i, j]:
            raise ValueError(f"{name} cell {(i, j)} is blocked")
    came_from = _astar_search(free.ravel().tolist(), ni, nj, start, goal)
    if came_from is None:
        return None
    return _unwind(came_from, start[0] * nj + start[1], goal[0] * nj + goal[1], nj)


def _octile(di: int, dj: int) -> float:
    a, b = abs(di), abs(dj)
    return max(a, b) + (SQRT2 - 1.0) * min(a, b)


def _astar_search(
    free: list[bool], ni: int, nj: int, start: tuple[int, int], goal: tuple[int, int]
) -> dict[int, int] | None:
    """The A* loop over flat indices; returns the predecessor map, or ``None``."""
    s, g = start[0] * nj + start[1], goal[0] * nj + goal[1]
    gi, gj = goal
    best: dict[int, float] = {s: 0.0}
    came_from: dict[int, int] = {s: s}
    heap: list[tuple[float, float, int]] = [(_octile(start[0] - gi, start[1] - gj), 0.0, s)]
    closed: set[int] = set()
    while heap:
        _, cost, node = heapq.heappop(heap)
        if node == g:
            return came_from
        if node in closed:
            continue
        closed.add(node)
        i, j = divmod(node, nj)
        for nbr, step in _neighbours(free, ni, nj, i, j):
            new_cost = cost + step
            if new_cost < best.get(nbr, math.inf) - 1e-12:
                best[nbr] = new_cost
                came_from[nbr] = node
                ni_, nj_ = divmod(nbr, nj)
                heapq.heappush(heap, (new_cost + _octile(ni_ - gi, nj_ - gj), new_cost, nbr))
    return None


def _neighbours(free: list[bool], ni: int, nj: int, i: int, j: int) -> list[tuple[int, float]]:
    """Free neighbours of cell (i, j) as (flat index, step cost in cells)."""
    out: list[tuple[int, float]] = []
    for di, dj in _ORTHO:
        a, b = i + di, j + dj
        if 0 <= a < ni and 0 <= b < nj and free[a * nj + b]:
            out.append((a * nj + b, 1.0))
    for di, dj in _DIAG:
        a, b = i + di, j + dj
        if 0 <= a < ni and 0 <= b < nj and free[a * nj + b] and free[a * nj + j] and free[i * nj + b]:
            out.append((a * nj + b, SQRT2))
    return out


def _unwind(came_from: dict[int, int] | IntArray, start: int, goal: int, nj: int) -> IntArray:
    """Cells from ``start`` to ``goal`` following predecessors back from the goal."""
    flat = [goal]
    while flat[-1] != start:
        flat.append(int(came_from[flat[-1]]))
    flat.reverse()
    arr = np.asarray(flat, dtype=np.int64)
    return np.stack([arr // nj, arr % nj], axis=1)


def polyline_length(points: FloatArray) -> float:
    """Length (m) of a polyline of points (n, 2)."""
    if len(points) < 2:
        return 0.0
    return float(np.hypot(*np.diff(points, axis=0).T).sum())


def segment_clear(a: FloatArray, b: FloatArray, boxes: Boxes, radius_m: float, step_m: float = 0.05) -> bool:
    """Whether a disc of ``radius_m`` sweeps from ``a`` to ``b`` without touching a box.

    Checked at samples every ``step_m`` metres (so a graze shallower than about
    ``step_m / 2`` can go unnoticed — fine for path *lengths*).
    """
    n = max(2, math.ceil(float(np.hypot(*(b - a))) / step_m) + 1)
    pts = a + np.linspace(0.0, 1.0, n)[:, None] * (b - a)
    return bool(point_box_distance(pts, boxes).min() >= radius_m) if len(boxes) else True


def smooth_path(points: FloatArray, boxes: Boxes, radius_m: float) -> FloatArray:
    """Greedy string pulling of a grid path: keep only the corners a disc needs.

    The result is never longer than ``points`` and stays clear of ``boxes``
    (at the sampling of :func:`segment_clear`).
    """
    if len(points) <= 2:
        return points.copy()
    out = [points[0]]
    anchor = 0
    k = 2
    while k < len(points):
        if not segment_clear(points[anchor], points[k], boxes, radius_m):
            anchor = k - 1
            out.append(points[anchor])
        k += 1
    out.append(points[-1])
    return np.asarray(out)


class GridGraph:
    """The free cells of a grid as a sparse graph, for fast Dijkstra (scipy, in C).

    Used by the moving obstacles, which re-plan often; the robot's paths use
    :func:`astar`. Both search the same 8-connected, no-corner-cutting graph.
    """

    def __init__(self, free: BoolArray, cell_m: float) -> None:
        self.free = free.copy()
        self.free.setflags(write=False)
        self.cell_m = cell_m
        self.nj = int(free.shape[1])
        self.matrix = _adjacency(free, cell_m)

    def __deepcopy__(self, memo: dict[int, Any]) -> GridGraph:
        return self  # never changed after construction (searches only read it): copies share the graph

    def tree(self, cell: tuple[int, int], limit_m: float = np.inf) -> tuple[FloatArray, IntArray]:
        """Distances (m) from ``cell`` to each flat cell (``inf`` past ``limit_m``), and predecessors."""
        source = cell[0] * self.nj + cell[1]
        dist, pred = dijkstra(self.matrix, directed=False, indices=source, return_predecessors=True, limit=limit_m)
        return np.asarray(dist), np.asarray(pred, dtype=np.int64)

    def path(self, pred: IntArray, start: tuple[int, int], goal_flat: int) -> IntArray:
        """Cells (n, 2) from ``start`` to flat cell ``goal_flat`` along a predecessor array."""
        return _unwind(pred, start[0] * self.nj + start[1], goal_flat, self.nj)


def _adjacency(free: BoolArray, cell_m: float) -> csr_matrix:
    """Symmetric adjacency (weights in metres) of the 8-connected no-corner-cutting graph."""
    ni, nj = free.shape
    idx = np.arange(ni * nj).reshape(ni, nj)
    rows: list[IntArray] = []
    cols: list[IntArray] = []
    weights: list[FloatArray] = []

    def add(mask: BoolArray, a: IntArray, b: IntArray, w: float) -> None:
        rows.append(a[mask])
        cols.append(b[mask])
        weights.append(np.full(int(mask.sum()), w))

    add(free[:-1, :] & free[1:, :], idx[:-1, :], idx[1:, :], cell_m)
    add(free[:, :-1] & free[:, 1:], idx[:, :-1], idx[:, 1:], cell_m)
    ortho = free[:-1, :-1] & free[1:, 1:] & free[:-1, 1:] & free[1:, :-1]
    add(ortho, idx[:-1, :-1], idx[1:, 1:], cell_m * SQRT2)
    add(ortho, idx[:-1, 1:], idx[1:, :-1], cell_m * SQRT2)
    r, c, w = np.concatenate(rows), np.concatenate(cols), np.concatenate(weights)
    return csr_matrix((w, (r, c)), shape=(ni * nj, ni * nj))


# --- the paper's grid metrics (after G2RL: 4-connected moves, one step per cell) -----------------------


def steps_4connected(free: BoolArray, start: tuple[int, int]) -> IntArray:
    """Fewest 4-connected moves from ``start`` to every cell over ``free`` (−1 where unreachable).

    Breadth-first search: on a unit-cost grid it is A* with a zero heuristic, so its counts are A*'s.
    """
    ni, nj = free.shape
    flat = free.ravel().tolist()
    dist = [-1] * (ni * nj)
    first = start[0] * nj + start[1]
    dist[first] = 0
    frontier = deque([first])
    while frontier:
        node = frontier.popleft()
        i, j = divmod(node, nj)
        for a, b in ((i + 1, j), (i - 1, j), (i, j + 1), (i, j - 1)):
            nbr = a * nj + b
            if 0 <= a < ni and 0 <= b < nj and flat[nbr] and dist[nbr] < 0:
                dist[nbr] = dist[node] + 1
                frontier.append(nbr)
    return np.asarray(dist, dtype=np.int64).reshape(ni, nj)


def path_steps(cells: IntArray) -> int:
    """4-connected steps of a cell sequence: a move to a diagonal neighbour (or farther) counts its Manhattan length."""
    if len(cells) < 2:
        return 0
    return int(np.abs(np.diff(cells, axis=0)).sum())

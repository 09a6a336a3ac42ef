"""A* on the occupancy grid: optimal (checked against scipy's Dijkstra), no corner cutting, lengths in metres."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim_stub.geometry import Boxes
from sim_stub.grid import SQRT2, GridGraph, OccupancyGrid, astar, polyline_length, smooth_path


def _cost(path: np.ndarray) -> float:
    steps = np.abs(np.diff(path, axis=0))
    assert np.all(steps.max(axis=1) == 1), "moves go to neighbours only"
    return float(np.where(steps.sum(axis=1) == 2, SQRT2, 1.0).sum())


def test_open_grid_path_is_octile():
    free = np.ones((20, 30), dtype=bool)
    path = astar(free, (2, 3), (12, 25))
    assert path is not None
    assert tuple(path[0]) == (2, 3) and tuple(path[-1]) == (12, 25)
    assert math.isclose(_cost(path), 22 - 10 + 10 * SQRT2)


def test_no_corner_cutting():
    free = np.ones((3, 3), dtype=bool)
    free[0, 1] = free[1, 0] = False  # the diagonal (0,0)->(1,1) squeezes between two blocked cells
    assert astar(free, (0, 0), (1, 1)) is None


def test_unreachable_and_bad_ends():
    free = np.ones((10, 10), dtype=bool)
    free[:, 5] = False
    assert astar(free, (0, 0), (0, 9)) is None
    with pytest.raises(ValueError, match="blocked"):
        astar(free, (0, 5), (0, 0))
    with pytest.raises(ValueError, match="outside"):
        astar(free, (0, 0), (10, 0))


@pytest.mark.parametrize("seed", range(8))
def test_astar_matches_dijkstra_on_random_grids(seed):
    rng = np.random.default_rng(seed)
    free = rng.random((25, 25)) > 0.3
    graph = GridGraph(free, cell_m=1.0)
    cells = np.argwhere(free)
    start = tuple(cells[0])
    dist, _ = graph.tree(start)
    for goal in map(tuple, cells[rng.choice(len(cells), 15, replace=False)]):
        path = astar(free, start, goal)
        expected = dist[goal[0] * 25 + goal[1]]
        if path is None:
            assert not np.isfinite(expected)
        else:
            assert np.all(free[path[:, 0], path[:, 1]])
            assert math.isclose(_cost(path), expected, rel_tol=1e-9)


def test_clearance_grid_inflates_by_radius():
    box = Boxes(np.array([[4.0, 4.0]]), np.array([[6.0, 6.0]]))
    grid = OccupancyGrid.from_boxes(box, 10.0, 10.0, 0.5)
    assert grid.shape == (20, 20)
    assert grid.clearance[grid.cell_of(np.array([5.0, 5.0]))] == 0.0
    assert math.isclose(grid.clearance[grid.cell_of(np.array([5.1, 7.1]))], 7.25 - 6.0)
    assert grid.free(1.0).sum() < grid.free(0.1).sum() < grid.free(0.0).sum()


def test_smoothed_path_is_straight_in_an_empty_room():
    grid = OccupancyGrid.from_boxes(Boxes.empty(), 10.0, 10.0, 0.2)
    path = astar(grid.free(0.23), grid.cell_of(np.array([1.0, 1.0])), grid.cell_of(np.array([9.0, 4.0])))
    pts = grid.centre_of(path)
    smooth = smooth_path(pts, Boxes.empty(), 0.23)
    assert len(smooth) == 2
    assert polyline_length(smooth) <= polyline_length(pts)
    assert math.isclose(polyline_length(smooth), math.hypot(*(pts[-1] - pts[0])))


def test_smoothed_path_keeps_clear_of_an_obstacle():
    box = Boxes(np.array([[4.0, 0.0]]), np.array([[5.0, 7.0]]))  # a wall across the room with a gap in the east
    grid = OccupancyGrid.from_boxes(box, 10.0, 10.0, 0.2)
    free = grid.free(0.23)
    path = astar(free, grid.cell_of(np.array([1.0, 1.0])), grid.cell_of(np.array([9.0, 1.0])))
    smooth = smooth_path(grid.centre_of(path), box, 0.23)
    assert len(smooth) >= 3  # it must go round the wall's end
    assert polyline_length(smooth) > 2 * math.hypot(3.5, 6.23) - 0.2

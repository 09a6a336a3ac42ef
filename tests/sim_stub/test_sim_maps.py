"""Scenarios: reproducible from (map type, count, seed), valid start and goal, the promised layouts."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim_stub import OBSTACLE_COUNTS, ROOM_SIZE_M, MapType, Scenario
from sim_stub.geometry import disc_hits_boxes, point_box_distance
from sim_stub.grid import astar, largest_component
from sim_stub.maps import _generate_cached

CONFIGS = [(m, n) for m in MapType for n in OBSTACLE_COUNTS]


def _fresh(map_type, n, seed) -> Scenario:
    _generate_cached.cache_clear()
    return Scenario.generate(map_type, n, seed)


def _same(a: Scenario, b: Scenario) -> None:
    np.testing.assert_array_equal(a.boxes.lo, b.boxes.lo)
    np.testing.assert_array_equal(a.boxes.hi, b.boxes.hi)
    np.testing.assert_array_equal(a.start, b.start)
    np.testing.assert_array_equal(a.goal, b.goal)
    np.testing.assert_array_equal(a.mover_starts, b.mover_starts)
    np.testing.assert_array_equal(a.guidance_cells, b.guidance_cells)
    assert a.start_heading == b.start_heading
    assert a.shortest_m == b.shortest_m


@pytest.mark.parametrize(("map_type", "n"), CONFIGS, ids=lambda v: str(getattr(v, "value", v)))
def test_scenario_is_reproducible_from_its_seed(map_type, n):
    _same(_fresh(map_type, n, 7), _fresh(map_type, n, 7))
    other = Scenario.generate(map_type, n, 8)
    assert not np.array_equal(other.start, Scenario.generate(map_type, n, 7).start) or not np.array_equal(
        other.boxes.lo, Scenario.generate(map_type, n, 7).boxes.lo
    )


def test_generate_is_cached_and_immutable():
    a = Scenario.generate("free", 50, 1)
    assert Scenario.generate(MapType.FREE, 50, 1) is a
    with pytest.raises(ValueError):
        a.start[0] = 0.0
    with pytest.raises(ValueError):
        a.boxes.lo[0, 0] = 0.0


@pytest.mark.parametrize(("map_type", "n"), CONFIGS, ids=lambda v: str(getattr(v, "value", v)))
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_start_goal_and_obstacles_are_valid(map_type, n, seed):
    sc = Scenario.generate(map_type, n, seed)
    cfg = sc.config
    assert sc.room_m == ROOM_SIZE_M[map_type]
    assert sc.n_static_elements + sc.n_movers == n
    assert sc.n_movers == round(0.1 * n)
    for point in (sc.start, sc.goal):
        assert point_box_distance(point, sc.boxes).min() >= cfg.endpoint_clearance_m
    assert cfg.start_goal_min_m <= sc.straight_m <= cfg.start_goal_max_m
    assert -math.pi <= sc.start_heading < math.pi
    free = sc.grid.free(cfg.robot_radius_m)
    region = largest_component(free)
    assert region[sc.grid.cell_of(sc.start)] and region[sc.grid.cell_of(sc.goal)]
    path = sc.guidance_cells
    assert tuple(path[0]) == sc.grid.cell_of(sc.start) and tuple(path[-1]) == sc.grid.cell_of(sc.goal)
    assert np.all(free[path[:, 0], path[:, 1]])
    assert sc.straight_m - 1e-9 <= sc.shortest_m <= sc.guidance_m + 1e-9
    for centre in sc.mover_starts:
        assert not disc_hits_boxes(centre, cfg.mover_radius_m, sc.boxes)
        assert min(np.hypot(*(centre - sc.start)), np.hypot(*(centre - sc.goal))) >= cfg.mover_keep_away_m
    # a 0.2 m/s robot needs a few hundred to ~1500 ticks of 100 ms
    assert 200 <= sc.shortest_m / 0.02 <= 1500


def test_guidance_path_is_a_star():
    sc = Scenario.generate("regular", 100, 4)
    free = sc.grid.free(sc.config.robot_radius_m)
    again = astar(free, sc.grid.cell_of(sc.start), sc.grid.cell_of(sc.goal))
    np.testing.assert_array_equal(again, sc.guidance_cells)


def test_free_maps_are_sparse_and_regular_maps_are_shelves():
    free = Scenario.generate("free", 150, 0)
    posts = free.boxes.lo[free.n_walls :], free.boxes.hi[free.n_walls :]
    centres = (posts[0] + posts[1]) / 2
    gaps = np.hypot(*(centres[:, None] - centres[None]).transpose(2, 0, 1)) + np.eye(len(centres)) * 99
    assert gaps.min() - free.config.post_m >= 0.7  # at least ~0.8 m between posts (minus the diagonal slack)
    regular = Scenario.generate("regular", 100, 0)
    sizes = regular.boxes.hi[regular.n_walls :] - regular.boxes.lo[regular.n_walls :]
    assert np.allclose(sizes[:, 0], regular.config.element_m)  # shelves are one element deep
    assert np.isclose(sizes[:, 1] / regular.config.element_m, np.round(sizes[:, 1] / regular.config.element_m)).all()
    assert round(sizes[:, 1].sum() / regular.config.element_m) == regular.n_static_elements


@pytest.mark.parametrize(
    ("args", "match"),
    [
        (("maze", 50, 0), "map type"),
        (("free", -1, 0), "count"),
        (("free", 50, -3), "seed"),
        (("free", 2.5, 0), "count"),
    ],
)
def test_bad_arguments(args, match):
    with pytest.raises(ValueError, match=match):
        Scenario.generate(*args)


def test_from_layout_rejects_a_blocked_goal():
    from sim_stub.geometry import Boxes

    wall = Boxes(np.array([[0.0, 4.0]]), np.array([[10.0, 5.0]]))
    with pytest.raises(ValueError, match="reached"):
        Scenario.from_layout((10.0, 10.0), wall, (2.0, 2.0), (2.0, 8.0))

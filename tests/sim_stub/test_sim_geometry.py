"""Ray casts and overlap tests against boxes and discs."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from sim_stub.geometry import (
    NO_HIT,
    Boxes,
    box_list,
    disc_at_hits_box_list,
    disc_hits_boxes,
    disc_hits_discs,
    fan_box_distances,
    fan_disc_distances,
    fan_disc_ray_distances,
    fan_slab_distances,
    inverse_directions,
    point_box_distance,
    slab_edges,
    wrap_angle,
)

TINY = 1e-12
BOX = Boxes(np.array([[2.0, -1.0]]), np.array([[3.0, 1.0]]))  # 2..3 m north, -1..1 m east


def ray_box_distances(origins: np.ndarray, directions: np.ndarray, boxes: Boxes) -> np.ndarray:
    """The oracle of the fan casts: distance (m) along each ray (r, 2) to its first box, NO_HIT for a miss.

    A ray starting inside a box reports 0. The slab method, one ray set at a time.
    """
    if len(boxes) == 0:
        return np.full(origins.shape[0], NO_HIT)
    dn = np.where(np.abs(directions[:, 0]) < TINY, TINY, directions[:, 0])
    de = np.where(np.abs(directions[:, 1]) < TINY, TINY, directions[:, 1])
    inv_n, inv_e = (1.0 / dn)[:, None], (1.0 / de)[:, None]
    on, oe = origins[:, 0:1], origins[:, 1:2]
    a = (boxes.lo[:, 0] - on) * inv_n
    b = (boxes.hi[:, 0] - on) * inv_n
    c = (boxes.lo[:, 1] - oe) * inv_e
    d = (boxes.hi[:, 1] - oe) * inv_e
    t_near = np.maximum(np.minimum(a, b), np.minimum(c, d))
    t_far = np.minimum(np.maximum(a, b), np.maximum(c, d))
    np.maximum(t_near, 0.0, out=t_near)
    t_near[t_far < t_near] = NO_HIT
    return t_near.min(axis=1)


def test_ray_hits_box_face_at_its_distance():
    d = ray_box_distances(np.array([[0.0, 0.0]]), np.array([[1.0, 0.0]]), BOX)
    assert d[0] == 2.0


def test_ray_misses_and_points_away():
    origins = np.array([[0.0, 0.0], [0.0, 0.0], [0.0, 5.0]])
    dirs = np.array([[-1.0, 0.0], [0.0, 1.0], [1.0, 0.0]])
    assert np.all(ray_box_distances(origins, dirs, BOX) == NO_HIT)


def test_ray_from_inside_a_box_reads_zero():
    assert ray_box_distances(np.array([[2.5, 0.0]]), np.array([[1.0, 0.0]]), BOX)[0] == 0.0


def test_oblique_ray():
    d = ray_box_distances(np.array([[0.0, 0.0]]), np.array([[math.cos(0.3), math.sin(0.3)]]), BOX)
    assert math.isclose(d[0], 2.0 / math.cos(0.3))


def test_ray_hits_disc():
    d = fan_disc_distances(
        np.array([[0.0, 0.0]]), np.array([[1.0]]), np.array([[0.0]]), np.array([[5.0, 0.0]]), np.array([1.0])
    )
    assert math.isclose(d[0], 4.0)


def test_disc_inside_reads_zero_and_behind_misses():
    o = np.array([[0.0, 0.0]])
    inside = fan_disc_distances(o, np.array([[1.0]]), np.array([[0.0]]), np.array([[0.2, 0.0]]), np.array([0.5]))
    behind = fan_disc_distances(o, np.array([[1.0]]), np.array([[0.0]]), np.array([[-3.0, 0.0]]), np.array([1.0]))
    assert inside[0] == 0.0
    assert behind[0] == NO_HIT


@settings(max_examples=50, deadline=None)
@given(st.integers(0, 10_000))
def test_fan_cast_agrees_with_single_rays(seed):
    rng = np.random.default_rng(seed)
    centres = rng.uniform(-5, 5, size=(12, 2))
    boxes = Boxes.from_centres(centres, rng.uniform(0.1, 0.6, size=(12, 2)))
    origins = rng.uniform(-6, 6, size=(3, 2))
    angles = rng.uniform(-math.pi, math.pi, size=(3, 5))
    dn, de = np.cos(angles), np.sin(angles)
    per_ray = fan_box_distances(origins, dn, de, boxes, per_ray=True)
    for s in range(3):
        single = ray_box_distances(np.repeat(origins[s : s + 1], 5, axis=0), np.stack([dn[s], de[s]], 1), boxes)
        np.testing.assert_allclose(per_ray[s], single)
    np.testing.assert_allclose(fan_box_distances(origins, dn, de, boxes), per_ray.min(axis=1))


def test_disc_box_overlap_and_touching():
    assert disc_hits_boxes(np.array([1.9, 0.0]), 0.2, BOX)
    assert not disc_hits_boxes(np.array([1.7, 0.0]), 0.2, BOX)
    assert not disc_hits_boxes(np.array([1.75, 0.0]), 0.25, BOX)  # touching is not a collision
    assert disc_hits_boxes(np.array([1.9, 1.1]), 0.2, BOX)  # near the corner: hypot(0.1, 0.1) < 0.2


def test_disc_disc_overlap():
    centres, radii = np.array([[1.0, 0.0]]), np.array([0.5])
    assert disc_hits_discs(np.array([0.0, 0.0]), 0.6, centres, radii)
    assert not disc_hits_discs(np.array([0.0, 0.0]), 0.4, centres, radii)


def test_point_box_distance():
    d = point_box_distance(np.array([[0.0, 0.0], [2.5, 0.0], [4.0, 2.0]]), BOX)
    np.testing.assert_allclose(d[:, 0], [2.0, 0.0, math.sqrt(2.0)])


def test_wrap_angle_is_the_controllers_wrap_pi():
    """One convention, (−π, π], to the last bit: the plant's bearing is the controller's."""
    from controller.goal import wrap_pi

    assert math.isclose(wrap_angle(3 * math.pi / 2), -math.pi / 2)
    assert wrap_angle(math.pi) == math.pi and wrap_angle(-math.pi) == math.pi
    assert wrap_angle(-0.5) == -0.5  # exact in range
    angles = np.random.default_rng(0).uniform(-20.0, 20.0, 2000).tolist()
    angles += [k * math.pi for k in range(-5, 6)] + [math.nextafter(math.pi, 0.0), math.nextafter(-math.pi, 0.0)]
    assert [wrap_angle(a) for a in angles] == [wrap_pi(a) for a in angles]


def _fan(rng: np.random.Generator, axis_aligned: bool) -> np.ndarray:
    """27 ray angles like the sonars' (1, 27), optionally snapped to the axes (the division guard)."""
    rays = rng.uniform(-4, 4) + np.radians(np.linspace(-150.0, 150.0, 27))
    return (np.round(rays / (np.pi / 2)) * (np.pi / 2) if axis_aligned else rays).reshape(1, -1)


def test_the_plants_fast_ray_casts_equal_the_generic_ones_bit_for_bit():
    """fan_slab_distances / fan_disc_ray_distances (one fan, per ray) against fan_box / fan_disc_distances."""
    rng = np.random.default_rng(0)
    for trial in range(400):
        n, k = int(rng.integers(0, 40)), int(rng.integers(0, 16))
        lo = rng.uniform(-5, 5, (n, 2))
        boxes = Boxes(lo, lo + (0.0 if trial % 7 == 0 else rng.uniform(0, 2, (n, 2))))
        centres, radii = rng.uniform(-5, 5, (k, 2)), rng.uniform(0.05, 1.0, k)
        origin = centres[0] + rng.normal(0, 0.3, 2) if k and trial % 4 == 0 else rng.uniform(-5, 5, 2)
        rays = _fan(rng, trial % 3 == 0)
        dn, de = np.cos(rays), np.sin(rays)
        north, east = float(origin[0]), float(origin[1])
        box_ref = fan_box_distances(origin[None], dn, de, boxes, per_ray=True)[0]
        box_new = fan_slab_distances(north, east, inverse_directions(dn[0], de[0]), slab_edges(boxes))
        assert box_new.tobytes() == box_ref.tobytes()
        disc_ref = fan_disc_distances(origin[None], dn, de, centres, radii, per_ray=True)[0]
        disc_new = fan_disc_ray_distances(north, east, dn.reshape(-1, 1), de.reshape(-1, 1), centres, radii)
        assert disc_new.tobytes() == disc_ref.tobytes()
        for r in (0.05, 0.23, 0.6):
            assert disc_at_hits_box_list(north, east, r, box_list(boxes)) == disc_hits_boxes(origin, r, boxes)

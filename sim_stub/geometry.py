"""Continuous geometry of the world: axis-aligned boxes, discs, rays.

Frame: a local North-East plane in metres, ``x`` = north, ``y`` = east. Every
array of points has shape ``(..., 2)`` ordered ``(north, east)``. Static
obstacles and walls are axis-aligned boxes; moving obstacles are discs. All
functions are vectorised over rays, boxes and discs so that one sonar sweep is
a handful of numpy operations.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

NO_HIT = np.inf
"""Distance reported by the ray casts when nothing is hit."""

_TINY = 1e-12


@dataclass(frozen=True)
class Boxes:
    """A set of axis-aligned boxes, ``lo[i] <= p <= hi[i]`` (metres, north/east)."""

    lo: FloatArray
    """Lower corners, shape (n, 2)."""
    hi: FloatArray
    """Upper corners, shape (n, 2)."""

    def __post_init__(self) -> None:
        lo = np.ascontiguousarray(self.lo, dtype=np.float64).reshape(-1, 2)
        hi = np.ascontiguousarray(self.hi, dtype=np.float64).reshape(-1, 2)
        if lo.shape != hi.shape:
            raise ValueError(f"lo and hi differ in shape: {lo.shape} vs {hi.shape}")
        if np.any(hi < lo):
            raise ValueError("every box needs hi >= lo")
        lo.setflags(write=False)
        hi.setflags(write=False)
        object.__setattr__(self, "lo", lo)
        object.__setattr__(self, "hi", hi)

    def __len__(self) -> int:
        return int(self.lo.shape[0])

    def __deepcopy__(self, memo: dict[int, Any]) -> Boxes:
        return self  # immutable (frozen, read-only arrays): copies of a plant share their boxes

    @classmethod
    def from_centres(cls, centres: FloatArray, half_sizes: FloatArray) -> Boxes:
        """Boxes from centres (n, 2) and half sizes (n, 2) or (2,), metres."""
        centres = np.asarray(centres, dtype=np.float64).reshape(-1, 2)
        half = np.broadcast_to(np.asarray(half_sizes, dtype=np.float64), centres.shape)
        return cls(centres - half, centres + half)

    @classmethod
    def empty(cls) -> Boxes:
        """No boxes."""
        return cls(np.zeros((0, 2)), np.zeros((0, 2)))

    def concat(self, other: Boxes) -> Boxes:
        """This set followed by ``other``."""
        return Boxes(np.vstack([self.lo, other.lo]), np.vstack([self.hi, other.hi]))


def point_box_distance(points: FloatArray, boxes: Boxes) -> FloatArray:
    """Euclidean distance (m) from each point (p, 2) to each box: shape (p, n); 0 inside."""
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 1, 2)
    gap = np.maximum(np.maximum(boxes.lo[None] - pts, pts - boxes.hi[None]), 0.0)
    dist: FloatArray = np.hypot(gap[..., 0], gap[..., 1])
    return dist


def disc_hits_boxes(centre: FloatArray, radius: float, boxes: Boxes) -> bool:
    """Whether a disc (centre (2,), radius m) overlaps any box (touching counts as no hit)."""
    if len(boxes) == 0:
        return False
    gap = np.maximum(np.maximum(boxes.lo - centre, centre - boxes.hi), 0.0)
    return bool(np.any(gap[:, 0] * gap[:, 0] + gap[:, 1] * gap[:, 1] < radius * radius))


def disc_hits_discs(centre: FloatArray, radius: float, centres: FloatArray, radii: FloatArray) -> bool:
    """Whether a disc overlaps any disc of ``centres`` (k, 2) and ``radii`` (k,), metres."""
    return disc_at_hits_discs(float(centre[0]), float(centre[1]), radius, centres, radii)


def disc_at_hits_discs(north: float, east: float, radius: float, centres: FloatArray, radii: FloatArray) -> bool:
    """:func:`disc_hits_discs` for a disc at (north, east): a scalar loop, faster than numpy for the few discs
    (moving obstacles) there are, with the same arithmetic."""
    for (c_n, c_e), r in zip(centres.tolist(), radii.tolist(), strict=True):
        d_n, d_e = c_n - north, c_e - east
        reach = r + radius
        if d_n * d_n + d_e * d_e < reach * reach:
            return True
    return False


BoxList = tuple[tuple[float, float, float, float], ...]
"""Boxes as (lo north, lo east, hi north, hi east) tuples, for scalar loops over a few boxes."""


def box_list(boxes: Boxes) -> BoxList:
    """``boxes`` as a :data:`BoxList`."""
    return tuple((a, b, c, d) for (a, b), (c, d) in zip(boxes.lo.tolist(), boxes.hi.tolist(), strict=True))


def disc_at_hits_box_list(north: float, east: float, radius: float, boxes: BoxList) -> bool:
    """:func:`disc_hits_boxes` for a disc at (north, east) and a few boxes: a scalar loop, same arithmetic."""
    r2 = radius * radius
    for lo_n, lo_e, hi_n, hi_e in boxes:
        gap_n = max(max(lo_n - north, north - hi_n), 0.0)
        gap_e = max(max(lo_e - east, east - hi_e), 0.0)
        if gap_n * gap_n + gap_e * gap_e < r2:
            return True
    return False


def fan_box_distances(
    origins: FloatArray, dn: FloatArray, de: FloatArray, boxes: Boxes, *, per_ray: bool = False
) -> FloatArray:
    """Nearest box hit per fan of rays: origins (s, 2), direction components dn, de (s, m) → (s,) metres.

    Each of the ``s`` fans shares one origin; the result is the minimum over
    its ``m`` rays and all boxes (or, with ``per_ray``, per ray: shape
    (s, m)), :data:`NO_HIT` when nothing is hit. Same slab method as
    :func:`ray_box_distances`, with the origin terms computed once per fan.
    """
    if len(boxes) == 0:
        return np.full(dn.shape if per_ray else origins.shape[0], NO_HIT)
    inv_n = 1.0 / np.where(np.abs(dn) < _TINY, _TINY, dn)[:, :, None]
    inv_e = 1.0 / np.where(np.abs(de) < _TINY, _TINY, de)[:, :, None]
    on, oe = origins[:, 0:1], origins[:, 1:2]
    a = (boxes.lo[:, 0] - on)[:, None, :] * inv_n
    b = (boxes.hi[:, 0] - on)[:, None, :] * inv_n
    c = (boxes.lo[:, 1] - oe)[:, None, :] * inv_e
    d = (boxes.hi[:, 1] - oe)[:, None, :] * inv_e
    t_near = np.maximum(np.minimum(a, b), np.minimum(c, d))
    t_far = np.minimum(np.maximum(a, b), np.maximum(c, d))
    np.maximum(t_near, 0.0, out=t_near)
    t_near[t_far < t_near] = NO_HIT
    result: FloatArray = t_near.min(axis=2) if per_ray else t_near.reshape(t_near.shape[0], -1).min(axis=1)
    return result


def slab_edges(boxes: Boxes) -> FloatArray:
    """The boxes' edges as one read-only array (4, 1, n) — rows lo north, lo east, hi north, hi east — the layout
    :func:`fan_slab_distances` takes (built once per set of boxes, not per sweep)."""
    edges = np.ascontiguousarray(np.concatenate([boxes.lo.T, boxes.hi.T])[:, None, :])
    edges.setflags(write=False)
    return edges


def inverse_directions(dn: FloatArray, de: FloatArray) -> FloatArray:
    """Inverse ray directions (4, m, 1) — 1/dn, 1/de, 1/dn, 1/de — of one fan of ``m`` rays (dn, de of shape (m,)),
    with :func:`fan_box_distances`' guard against division by zero."""
    inv_n = 1.0 / np.where(np.abs(dn) < _TINY, _TINY, dn)
    inv_e = 1.0 / np.where(np.abs(de) < _TINY, _TINY, de)
    result: FloatArray = np.stack([inv_n, inv_e, inv_n, inv_e])[:, :, None]
    return result


def fan_slab_distances(north: float, east: float, inv: FloatArray, edges: FloatArray) -> FloatArray:
    """Nearest box hit per ray (m,) of one fan from (north, east): ``inv`` from :func:`inverse_directions`,
    ``edges`` from :func:`slab_edges`; :data:`NO_HIT` when nothing is hit.

    The very arithmetic of ``fan_box_distances(..., per_ray=True)`` for one fan, bit for bit, in half the numpy
    calls: the four slab products are one broadcast (4, m, n) and the pairwise min / max are taken two at a time.
    """
    if edges.shape[2] == 0:
        return np.full(inv.shape[1], NO_HIT)
    t = (edges - np.array([north, east, north, east])[:, None, None]) * inv  # rows a, c, b, d of fan_box_distances
    low, high = np.minimum(t[:2], t[2:]), np.maximum(t[:2], t[2:])  # (min(a, b), min(c, d)), (max…, max…)
    t_near = np.maximum(low[0], low[1])
    np.maximum(t_near, 0.0, out=t_near)
    t_near[np.minimum(high[0], high[1]) < t_near] = NO_HIT
    result: FloatArray = t_near.min(axis=1)
    return result


def fan_disc_distances(
    origins: FloatArray,
    dn: FloatArray,
    de: FloatArray,
    centres: FloatArray,
    radii: FloatArray,
    *,
    per_ray: bool = False,
) -> FloatArray:
    """Nearest disc hit per fan of rays (see :func:`fan_box_distances`), metres; 0 from inside a disc."""
    if centres.shape[0] == 0:
        return np.full(dn.shape if per_ray else origins.shape[0], NO_HIT)
    ocn = centres[:, 0] - origins[:, 0:1]  # (s, k)
    oce = centres[:, 1] - origins[:, 1:2]
    dist2 = ocn * ocn + oce * oce
    r2 = radii * radii
    along = ocn[:, None, :] * dn[:, :, None] + oce[:, None, :] * de[:, :, None]  # (s, m, k)
    perp2 = dist2[:, None, :] - along * along
    chord2 = r2 - perp2
    ok = (chord2 >= 0.0) & (along > 0.0)
    t = np.where(ok, along - np.sqrt(np.maximum(chord2, 0.0)), NO_HIT)
    inside = (dist2 <= r2).any(axis=1)
    result: FloatArray = t.min(axis=2) if per_ray else t.reshape(t.shape[0], -1).min(axis=1)
    result[inside] = 0.0
    return np.maximum(result, 0.0)


def fan_disc_ray_distances(
    north: float, east: float, dn: FloatArray, de: FloatArray, centres: FloatArray, radii: FloatArray
) -> FloatArray:
    """Nearest disc hit per ray (m,) of one fan from (north, east) with direction components dn, de (m, 1): the
    very arithmetic of ``fan_disc_distances(..., per_ray=True)`` for one fan, bit for bit, with fewer numpy calls
    (an origin inside a disc answers 0 for every ray at once)."""
    m = dn.shape[0]
    if centres.shape[0] == 0:
        return np.full(m, NO_HIT)
    oc = centres - np.array([north, east])
    ocn, oce = oc[:, 0], oc[:, 1]
    dist2 = ocn * ocn + oce * oce
    r2 = radii * radii
    if (dist2 <= r2).any():
        return np.zeros(m)
    along = ocn * dn + oce * de  # (m, k)
    chord2 = r2 - (dist2 - along * along)
    ok = (chord2 >= 0.0) & (along > 0.0)
    t = np.where(ok, along - np.sqrt(np.maximum(chord2, 0.0)), NO_HIT)
    result: FloatArray = np.maximum(t.min(axis=1), 0.0)
    return result


def boxes_gap(a_lo: FloatArray, a_hi: FloatArray, boxes: Boxes) -> FloatArray:
    """Euclidean gap (m) between one box ``[a_lo, a_hi]`` and each box of ``boxes``; 0 if they overlap."""
    gap = np.maximum(np.maximum(boxes.lo - a_hi, a_lo - boxes.hi), 0.0)
    result: FloatArray = np.hypot(gap[:, 0], gap[:, 1])
    return result


def wrap_angle(angle_rad: float) -> float:
    """``angle_rad`` wrapped to (−π, π], exact for an angle already in range.

    The same formula as ``controller.goal.wrap_pi`` (``sim_stub`` may not import ``controller``); a test holds
    the two equal, so the plant's bearing and the controller's agree to the last bit.
    """
    wrapped = math.fmod(angle_rad, math.tau)
    if wrapped > math.pi:
        return wrapped - math.tau
    if wrapped <= -math.pi:
        return wrapped + math.tau
    return wrapped

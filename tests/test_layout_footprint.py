"""Footprints: convex hull, minimum-area rectangle by rotating calipers, yaw alignment."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hybridfab.additive.footprint import (
    brute_force_rect,
    convex_hull_2d,
    dedupe_points,
    footprint,
    min_area_rect,
)


@st.composite
def convex_polygons(draw, max_n=12):
    gaps = np.array(draw(st.lists(st.floats(0.05, 1.0), min_size=3, max_size=max_n)))
    angles = 2 * np.pi * np.cumsum(gaps) / gaps.sum()      # vertices separated by construction
    sx = draw(st.floats(0.2, 1.0))
    poly = np.c_[np.cos(angles) * sx, np.sin(angles)] * draw(st.floats(1, 300))
    rot = draw(st.floats(0, 2 * np.pi))
    c, s = np.cos(rot), np.sin(rot)
    return poly @ np.array([[c, -s], [s, c]]).T + draw(st.floats(-500, 500))


@st.composite
def point_clouds(draw):
    """Random clouds with near-duplicates and collinear runs mixed in (what breaks Qhull)."""
    n = draw(st.integers(1, 40))
    coords = st.floats(-200, 200, allow_nan=False, allow_infinity=False)
    pts = np.array(draw(st.lists(st.tuples(coords, coords), min_size=n, max_size=n)), dtype=float)
    if draw(st.booleans()):
        k = draw(st.integers(0, len(pts) - 1))
        pts = np.vstack([pts, pts[k] + draw(st.floats(0, 1e-7))])
    if draw(st.booleans()):
        t = np.array(draw(st.lists(st.floats(-50, 50), min_size=2, max_size=6)))
        pts = np.vstack([pts, np.c_[t, 2 * t + 1]])
    return pts


def _contains(rect, pts, tol=1e-6):
    c, s = np.cos(rect.angle_rad), np.sin(rect.angle_rad)
    d = pts - np.asarray(rect.center)
    u = d @ np.array([c, s])
    v = d @ np.array([-s, c])
    scale = tol * max(1.0, np.abs(pts).max())
    return bool(np.all(np.abs(u) <= rect.width_mm / 2 + scale)
                and np.all(np.abs(v) <= rect.height_mm / 2 + scale))


@settings(max_examples=150, deadline=None)
@given(convex_polygons())
def test_mbr_contains_points_and_beats_aabb(poly):
    r = min_area_rect(poly)
    assert _contains(r, poly)
    aabb = np.prod(poly.max(0) - poly.min(0))
    assert r.area_mm2 <= aabb * (1 + 1e-9) + 1e-9
    assert -np.pi / 4 - 1e-12 <= r.angle_rad < np.pi / 4 + 1e-12


@settings(max_examples=60, deadline=None)
@given(convex_polygons())
def test_mbr_matches_brute_force_scan(poly):
    r = min_area_rect(poly)
    b = brute_force_rect(poly, n_angles=20000)
    # the scan can only be worse (it misses the exact edge angle), and not by much
    assert r.area_mm2 <= b.area_mm2 * (1 + 1e-9) + 1e-9
    assert b.area_mm2 <= r.area_mm2 * (1 + 2e-3) + 1e-6


@settings(max_examples=150, deadline=None)
@given(point_clouds())
def test_hull_never_crashes_and_contains_points(pts):
    hull = convex_hull_2d(pts)
    r = min_area_rect(pts)
    assert _contains(r, pts)
    assert 1 <= len(hull) <= len(pts)


def test_dedupe_merges_near_duplicates():
    pts = np.array([[0.0, 0.0], [3.8e-103, 0.0], [1.0, 1.0], [1.0, 1.0 + 1e-9], [2.0, 0.0]])
    assert len(dedupe_points(pts)) == 3
    # the hull of what remains is the triangle, not a Qhull error
    assert len(convex_hull_2d(pts)) == 3


def test_known_rectangle_rotated():
    rect = np.array([[0, 0], [40, 0], [40, 10], [0, 10]], float) - [20, 5]
    a = np.deg2rad(30)
    rot = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    r = min_area_rect(rect @ rot.T + [7, -3])
    assert r.area_mm2 == pytest.approx(400)
    assert np.allclose(r.center, [7, -3])
    # 30 deg is within [-45, 45): the yaw undoes exactly that rotation
    assert r.angle_rad == pytest.approx(a)
    assert sorted([r.width_mm, r.height_mm]) == pytest.approx([10, 40])


def test_footprint_yaw_aligns_rectangle():
    import trimesh

    box = trimesh.creation.box((40, 10, 5))
    box.apply_transform(trimesh.transformations.rotation_matrix(np.deg2rad(25), [0, 0, 1]))
    fp = footprint(box.vertices)
    assert np.allclose(sorted(fp.size), [10, 40], atol=1e-6)
    assert fp.yaw_rad == pytest.approx(-np.deg2rad(25))
    assert np.all(fp.outline >= fp.rect_min - 1e-9) and np.all(fp.outline <= fp.rect_max + 1e-9)

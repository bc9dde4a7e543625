"""The orient stage's compiled pieces against plain references: the landing search of the landed
estimate, the bed-contact area, the row grouping; and the support costs derived from the slicer's
settings."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from formulations.orient import OrientProblem
from formulations.orient.problem import (
    INTERFACE_MM,
    LANDING_MM,
    SLICER_INTERFACE_LAYERS,
    SLICER_LAYER_MM,
    SLICER_LINE_MM,
    SLICER_SUPPORT_SPACING_MM,
)
from formulations.orient.support import _landing, contact_area, frame, unique_rows_inverse


def _landing_reference(points, normals, u, zmin, cell, c_marg):
    """For each source (n.u <= -c_marg) the highest up-facing sample (n.u > 0) at least one cell
    below it in its grid cell, by brute force over every pair."""
    f = frame(u)
    q = points @ f
    q[:, 2] -= zmin
    cn = normals @ u
    src = np.flatnonzero(cn <= -c_marg)
    if len(src) == 0:
        return src, np.zeros(0), np.zeros(0, bool)
    zsmax = q[src, 2].max()
    land = np.flatnonzero((cn > 0) & (q[:, 2] < zsmax - cell))
    used = np.r_[src, land]
    x0, y0 = q[used, 0].min(), q[used, 1].min()
    cx = ((q[:, 0] - x0) / cell).astype(np.int64)
    cy = ((q[:, 1] - y0) / cell).astype(np.int64)
    z_land = np.zeros(len(src))
    hit = np.zeros(len(src), bool)
    for j, i in enumerate(src):
        same = land[(cx[land] == cx[i]) & (cy[land] == cy[i]) & (q[land, 2] <= q[i, 2] - cell)]
        if len(same):
            hit[j] = True
            z_land[j] = q[same, 2].max()
    return src, z_land, hit


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 10_000), st.integers(1, 300), st.floats(0.2, 5.0))
def test_landing_search_matches_brute_force(seed, n, cell):
    rng = np.random.default_rng(seed)
    pts = rng.uniform(-10, 10, (n, 3))
    nrm = rng.normal(size=(n, 3))
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    u = Rotation.random(random_state=seed).apply([0.0, 0.0, 1.0])
    zmin = float((pts @ u).min())
    c_marg = np.cos(np.deg2rad(55.0))
    src, zs, z_land, hit = _landing(pts, nrm, frame(u), zmin, cell, c_marg)
    ref_src, ref_land, ref_hit = _landing_reference(pts, nrm, u, zmin, cell, c_marg)
    np.testing.assert_array_equal(src, ref_src)
    np.testing.assert_allclose(zs, pts[src] @ u - zmin, atol=1e-9)
    np.testing.assert_array_equal(hit, ref_hit)
    np.testing.assert_allclose(z_land, ref_land, atol=1e-9)


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 10_000))
def test_contact_area_matches_numpy(seed):
    m = trimesh.creation.icosphere(subdivisions=2, radius=8.0)
    m.vertices[m.vertices[:, 2] < -5.0, 2] = -5.0          # a flat bottom
    u = Rotation.random(random_state=seed).apply([0.0, 0.0, 1.0]) if seed % 3 else np.array([0, 0, 1.0])
    p = OrientProblem(m.vertices, m.faces)
    zmin = float((p.hull_points @ u).min())
    c_bed = np.cos(np.deg2rad(p.contact_angle_deg))
    down = -(p.normals @ u)
    z = p.centroids @ u - zmin
    keep = (down >= c_bed) & (z <= p.contact_gap_mm)
    ref = float(np.sum(p.areas[keep] * down[keep]))
    assert contact_area(p.normals, p.centroids, p.areas, u, zmin, c_bed, p.contact_gap_mm) == pytest.approx(ref)
    if seed % 3 == 0:
        assert ref > 0.5 * np.pi * (8.0**2 - 5.0**2)        # the flat bottom is on the bed


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 10_000), st.integers(0, 200), st.integers(1, 5), st.integers(1, 40))
def test_unique_rows_inverse_groups_rows_like_numpy(seed, n, d, span):
    key = np.random.default_rng(seed).integers(-span, span + 1, (n, d))
    inv = unique_rows_inverse(key)
    ref = np.unique(key, axis=0, return_inverse=True)[1].ravel() if n else np.zeros(0, np.int64)
    assert inv.shape == ref.shape
    # the same partition of the rows (labels may differ)
    pairs = set(zip(inv.tolist(), ref.tolist()))
    assert len(pairs) == len(set(inv.tolist())) == len(set(ref.tolist()))


def test_unique_rows_inverse_falls_back_beyond_the_int64_code():
    key = np.array([[0, 0, 0], [2**40, 2**40, 1], [0, 0, 0], [2**40, 2**40, 2]], np.int64)
    inv = unique_rows_inverse(key)
    assert inv[0] == inv[2] and len({inv[0], inv[1], inv[3]}) == 3


def test_interface_and_landing_costs_come_from_the_slicer_settings():
    """Three dense interface layers replace base lines 2.5 mm apart: 2.7 mm of column per mm^2,
    as much again where the support stands on the part (the bottom interface)."""
    assert INTERFACE_MM == pytest.approx(
        SLICER_INTERFACE_LAYERS * SLICER_LAYER_MM * (SLICER_SUPPORT_SPACING_MM / SLICER_LINE_MM - 1))
    assert INTERFACE_MM == pytest.approx(2.73, abs=0.01)
    assert LANDING_MM == INTERFACE_MM


def test_landing_on_the_part_costs_a_bottom_interface_not_more():
    """A 30 x 30 cap over a stem on a 40 x 40 base: the cap's 800 mm^2 of overhang land on the base
    20 mm below. The cost is the columns, the top interface and a bottom interface of the same
    weight (2.7 mm of column): less than the columns would cost running 3 mm further down to the
    bed, through the base, with the top interface alone."""
    parts = [trimesh.creation.box(s).apply_translation(c) for s, c in
             (((40, 40, 3), (0, 0, 1.5)), ((10, 10, 20.5), (0, 0, 13)), ((30, 30, 3), (0, 0, 24.5)))]
    m = trimesh.boolean.union(parts)
    p = OrientProblem(m.vertices, m.faces, margin_deg=0.0)
    t = p.terms([[0.0, 0.0, 1.0]])
    cost = float(p._landed_cost(t)[0])
    assert cost == pytest.approx(800 * 20 + 2 * INTERFACE_MM * 800, rel=0.01)
    to_bed = float(t["support_mm3"][0]) + INTERFACE_MM * float(t["overhang_proj_mm2"][0])
    assert to_bed == pytest.approx(800 * 23 + INTERFACE_MM * 800, rel=0.01)
    assert cost < to_bed

"""The carving's tool axis: the surface normal, split at sharp edges (flat tops next to a
chamfer or a wall keep their plane's normal, smooth surfaces keep a continuous axis)."""

import math

import numpy as np
import trimesh
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial import Delaunay

from hybridfab.subtractive.patch import corner_angles, corner_normals, extract_patch


def _random_points_in_faces(patch, rng, n=400):
    tri = rng.integers(0, len(patch.faces), n)
    b = rng.dirichlet(np.ones(3), n)
    pts = np.einsum("ni,nij->nj", b, patch.vertices[patch.faces[tri]])
    return tri, b, pts


def _fan_tag(sections, chamfer=1.0, rings=()):
    """A round tag (R 12, 4 high) with a chamfer round its top; the top is one fan (or rings)."""
    top = [[r, 4.0] for r in rings] + [[0.0, 4.0]]
    profile = np.array([[0, 0], [12, 0], [12, 4 - chamfer], [12 - chamfer, 4]] + top, float)
    return trimesh.creation.revolve(profile, sections=sections)


def _frame(normal_theta, normal_phi):
    n = np.array([math.sin(normal_theta) * math.cos(normal_phi), math.sin(normal_theta) * math.sin(normal_phi),
                  math.cos(normal_theta)])
    a = np.array([1.0, 0, 0]) if abs(n[0]) < 0.9 else np.array([0, 1.0, 0])
    u = np.cross(n, a)
    u /= np.linalg.norm(u)
    return u, np.cross(n, u), n


@settings(max_examples=25, deadline=None)
@given(st.integers(8, 96), st.floats(0.3, 3.0), st.floats(0.0, 1.0), st.floats(0.0, 1.0))
def test_flat_fan_top_gets_the_plane_normal(sections, chamfer, u, v):
    """A flat top triangulated as one fan next to a chamfer: the axis is +Z everywhere on it."""
    m = _fan_tag(sections, chamfer)
    r = (12 - chamfer) * 0.95 * math.sqrt(u)
    at = [r * math.cos(2 * math.pi * v), r * math.sin(2 * math.pi * v), 4.0]
    patch = extract_patch(m.vertices, m.faces, at, 90.0, radius_mm=6.0)
    assert np.abs(patch.normal - [0, 0, 1]).max() < 1e-6
    top = np.flatnonzero(np.all(np.isclose(patch.vertices[patch.faces][:, :, 2], 4.0), axis=1))
    tri, b, _ = _random_points_in_faces(patch, np.random.default_rng(sections))
    tri = top[tri % len(top)]
    assert np.abs(patch.axis_at(tri, b) - [0, 0, 1]).max() < 1e-6


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 10_000), st.integers(5, 60), st.floats(0.0, 1.2), st.floats(0.0, 6.3), st.booleans())
def test_any_triangulation_of_a_plane_gets_the_plane_normal(seed, n, theta, phi, walled):
    """Random points of a tilted plane, Delaunay-triangulated (with walls round it, or not):
    every corner normal, and the axis anywhere on it, is the plane's normal within 1e-6."""
    rng = np.random.default_rng(seed)
    q = np.vstack([[[0, 0], [10, 0], [10, 10], [0, 10]], rng.uniform(0, 10, (n, 2))])
    tri = Delaunay(q).simplices
    ang = corner_angles(np.c_[q, np.zeros(len(q))], tri)
    tri = tri[ang.min(axis=1) > math.radians(0.5)]          # no needle triangles
    e1, e2, nrm = _frame(theta, phi)
    verts = q[:, :1] * e1 + q[:, 1:] * e2
    faces = tri.copy()
    faces[np.einsum("ij,j->i", np.cross(verts[faces[:, 1]] - verts[faces[:, 0]],
                                        verts[faces[:, 2]] - verts[faces[:, 0]]), nrm) < 0] = faces[:, ::-1][
        np.einsum("ij,j->i", np.cross(verts[faces[:, 1]] - verts[faces[:, 0]],
                                      verts[faces[:, 2]] - verts[faces[:, 0]]), nrm) < 0]
    if walled:                                               # a wall down the square's edge x = 0
        k = len(verts)
        down = verts[[0, 3]] - 5 * nrm
        verts = np.vstack([verts, down])
        faces = np.vstack([faces, [[0, k, 3], [3, k, k + 1]]])
    cn = corner_normals(verts, faces)[: len(tri)]
    assert np.abs(cn - nrm).max() < 1e-6
    b = rng.dirichlet(np.ones(3), len(tri))
    blend = np.einsum("ni,nij->nj", b, cn)
    blend /= np.linalg.norm(blend, axis=1, keepdims=True)
    assert np.abs(blend - nrm).max() < 1e-6


#: the axis's error (rad) against the true normal on an icosphere, per (longest edge / radius):
#: angle-weighted normals of an irregular mesh are first-order accurate (measured 0.032: 0.6 deg
#: at 2 subdivisions, 0.15 deg at 4). Away from the edge of the reachable faces (the normals there
#: are those of the reachable faces only).
SPHERE_BOUND = 0.05
#: on a cylinder's side (regular columns) the corner normals are radial: the error is rounding


@settings(max_examples=15, deadline=None)
@given(st.integers(2, 4), st.floats(10.0, 60.0), st.integers(0, 1000))
def test_sphere_axis_close_to_the_true_normal(subdiv, radius, seed):
    m = trimesh.creation.icosphere(subdivisions=subdiv, radius=radius)
    patch = extract_patch(m.vertices, m.faces, [0, 0, radius], 80.0, radius_mm=0.6 * radius)
    tri, b, pts = _random_points_in_faces(patch, np.random.default_rng(seed))
    true = pts / np.linalg.norm(pts, axis=1, keepdims=True)
    err = np.arccos(np.clip(np.sum(patch.axis_at(tri, b) * true, axis=1), -1, 1))
    edge = m.edges_unique_length.max()
    assert err.max() < SPHERE_BOUND * edge / radius, (err.max(), edge / radius)


@settings(max_examples=15, deadline=None)
@given(st.integers(16, 128), st.floats(5.0, 40.0), st.integers(0, 1000))
def test_cylinder_side_axis_close_to_the_true_normal(sections, radius, seed):
    """A cylinder lying on its side (its top and bottom caps are sharp edges, not blended)."""
    m = trimesh.creation.cylinder(radius=radius, height=30.0, sections=sections)
    m.apply_transform(trimesh.transformations.rotation_matrix(math.pi / 2, [1, 0, 0]))
    patch = extract_patch(m.vertices, m.faces, [0, 0, radius], 80.0, radius_mm=0.6 * radius)
    tri, b, pts = _random_points_in_faces(patch, np.random.default_rng(seed))
    true = np.c_[pts[:, 0], np.zeros(len(pts)), pts[:, 2]]
    true /= np.linalg.norm(true, axis=1, keepdims=True)
    err = np.arccos(np.clip(np.sum(patch.axis_at(tri, b) * true, axis=1), -1, 1))
    assert err.max() < 1e-6, err.max()


def test_frustum_top_with_reachable_walls():
    """A square frustum's top (two triangles) between walls the head reaches (45 deg)."""
    pts = np.array([[x, y, 0] for x in (-10, 10) for y in (-10, 10)] + [[x, y, 5] for x in (-5, 5) for y in (-5, 5)],
                   float)
    m = trimesh.convex.convex_hull(pts)
    patch = extract_patch(m.vertices, m.faces, [3, 2, 5], 80.0)
    top = np.flatnonzero(np.isclose(patch.vertices[patch.faces][:, :, 2], 5).all(axis=1))
    assert len(top) == 2 and len(patch.faces) > 2        # the walls are in the patch
    b = np.random.default_rng(0).dirichlet(np.ones(3), 50)
    assert np.abs(patch.axis_at(np.resize(top, 50), b) - [0, 0, 1]).max() < 1e-12


def test_a_crease_below_the_threshold_is_blended():
    """Two faces meeting at 10 deg share the normal at the common edge (mid-way)."""
    a = math.radians(10)
    v = np.array([[0, 0, 0], [0, 1, 0], [-1, 0.5, 0], [math.cos(a), 0.5, math.sin(a)]], float)
    f = np.array([[0, 1, 2], [1, 0, 3]])
    cn = corner_normals(v, f)
    assert np.allclose(cn[0, 0], cn[1, 1]) and np.allclose(cn[0, 1], cn[1, 0])
    assert math.isclose(math.degrees(math.acos(cn[0, 0] @ [0, 0, 1])), 5.0, abs_tol=1e-9) or \
        math.isclose(math.degrees(math.acos(cn[0, 0] @ [0, 0, -1])), 5.0, abs_tol=1e-9)


def test_corner_normals_chunked_equal_direct(monkeypatch):
    """Corner pairs taken in small chunks (a 200-face hub alone is 40 000 pairs, more than one
    chunk): the plane's normal on the fan top, the brute-force sum everywhere."""
    import hybridfab.subtractive.patch as patch_mod

    monkeypatch.setattr(patch_mod, "PAIRS_PER_CHUNK", 5000)
    m = _fan_tag(200, 1.0)
    cn = corner_normals(m.vertices, m.faces)
    fn = m.face_normals
    top = np.all(np.isclose(m.vertices[m.faces][:, :, 2], 4.0), axis=1)
    assert np.abs(cn[top] - [0, 0, 1]).max() < 1e-9
    ang = corner_angles(m.vertices, m.faces)
    rng = np.random.default_rng(0)
    for f in rng.choice(len(m.faces), 20, replace=False):
        for k in range(3):
            v = m.faces[f, k]
            near = np.flatnonzero(np.any(m.faces == v, axis=1))
            near = near[fn[near] @ fn[f] >= math.cos(math.radians(30))]
            w = ang[near, np.argmax(m.faces[near] == v, axis=1)]
            want = (fn[near] * w[:, None]).sum(0)
            assert np.allclose(cn[f, k], want / np.linalg.norm(want), atol=1e-9)


def test_crease_180_blends_every_face_as_vertex_normals():
    m = _fan_tag(48, 1.0)
    patch = extract_patch(m.vertices, m.faces, [0, 0, 4], 90.0, crease_deg=180.0)
    assert np.allclose(patch.corner_normals, patch.normals[patch.faces], atol=1e-12)
    rim = np.flatnonzero(np.isclose(np.hypot(*patch.vertices[:, :2].T), 11.0))
    assert rim.size and np.all(patch.normals[rim, 2] < math.cos(math.radians(10)))   # tilted by the chamfer

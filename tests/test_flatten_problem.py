"""FlattenProblem validation, objective, violations and the frozen distortion metrics."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from formulations.errors import InvalidProblem
from formulations.flatten import FlattenProblem, distortion
from formulations.flatten import meshes as M
from formulations.flatten.topology import corner_angles, local_frames


def _planar(v):
    return np.asarray(v)[:, :2].copy()


def test_thesis_meshes_have_the_thesis_sizes():
    v, f = M.hemisphere()
    assert v.shape == (145, 3) and f.shape == (264, 3)
    v, f = M.wave()
    assert v.shape == (400, 3) and f.shape == (722, 3)
    v, f = M.wave(161)
    assert f.shape == (51200, 3)


def test_flat_patch_identity_has_zero_error_and_energy():
    v, f = M.wave(8, amplitude=0.0)
    p = FlattenProblem(v, f)
    uv = _planar(v)
    assert p.objective(uv) == pytest.approx(0.0, abs=1e-24)
    assert p.violations(uv) == []
    d = distortion(v, f, uv)
    for key in ("len_err", "ang_err", "area_err", "len_err_max", "ang_err_max", "area_err_max"):
        assert d[key] == pytest.approx(0.0, abs=1e-12)
    assert d["flips"] == 0 and d["boundary_simple"] and d["scale"] == pytest.approx(1.0)


def test_mirrored_map_is_measured_like_the_map():
    v, f = M.wave(6, amplitude=0.0)
    uv = _planar(v)
    mirrored = uv * [-1.0, 1.0]
    assert FlattenProblem(v, f).violations(mirrored) == []
    assert distortion(v, f, mirrored)["flips"] == 0


def test_scaled_map_reports_scale_and_no_shape_error():
    v, f = M.wave(6, amplitude=0.0)
    d = distortion(v, f, 2.0 * _planar(v))
    assert d["scale"] == pytest.approx(0.5)
    assert d["len_err"] == pytest.approx(0.0, abs=1e-12)
    assert d["area_err"] == pytest.approx(0.0, abs=1e-12)


def test_a_folded_vertex_is_a_flip_and_a_violation():
    v, f = M.wave(6, amplitude=0.0)
    uv = _planar(v)
    inner = 2 * 6 + 2
    uv[inner] = uv[inner + 6 + 1] + [0.3, 0.3]   # pushed across its neighbours
    p = FlattenProblem(v, f)
    d = distortion(v, f, uv)
    assert d["flips"] > 0
    assert any("flipped" in s for s in p.violations(uv))
    assert p.flips(uv) == d["flips"]


def test_edge_weights_change_the_energy():
    v, f = M.wave(6)
    uv = _planar(v)
    e = {w: FlattenProblem(v, f, weights=w).objective(uv) for w in ("uniform", "inv_length", "inv_length2")}
    assert len(set(np.round(list(e.values()), 12))) == 3
    with pytest.raises(InvalidProblem, match="unknown edge weights"):
        FlattenProblem(v, f, weights="cot")


def test_custom_cost_is_the_objective():
    v, f = M.wave(6)
    p = FlattenProblem(v, f, cost=lambda prob, uv: float(np.abs(uv).sum()))
    uv = _planar(v)
    assert p.objective(uv) == pytest.approx(np.abs(uv).sum())


def test_closed_surface_is_refused():
    with pytest.raises(InvalidProblem, match="closed surface: cut it first"):
        FlattenProblem(*M.octahedron())


def test_degenerate_triangle_is_refused():
    v, f = M.wave(5)
    v = v.copy()
    v[5] = (v[0] + v[6]) / 2  # on the diagonal of its cell: face [0, 5, 6] has zero area
    with pytest.raises(InvalidProblem, match="degenerate"):
        FlattenProblem(v, f)


def test_other_bad_inputs_have_clear_messages():
    v, f = M.wave(5)
    with pytest.raises(InvalidProblem, match="outside"):
        FlattenProblem(v, f + 1)
    with pytest.raises(InvalidProblem, match="oriented"):
        FlattenProblem(v, np.vstack([f[:-1], f[-1, ::-1]]))
    with pytest.raises(InvalidProblem, match="used by no face"):
        FlattenProblem(np.vstack([v, [[9, 9, 9]]]), f)
    two = np.vstack([v, v + [5, 0, 0]]), np.vstack([f, f + len(v)])
    with pytest.raises(InvalidProblem, match="separate pieces"):
        FlattenProblem(*two)
    with pytest.raises(InvalidProblem, match="non-manifold edge"):
        FlattenProblem(v, np.vstack([f, [[6, 5, 20]]]))


def test_holes_are_supported_and_counted():
    v, f = M.punch_hole(*M.wave(12), radius=0.35)
    p = FlattenProblem(v, f)
    assert p.n_holes == 1 and len(p.boundary) == 2
    assert len(p.boundary[0]) > len(p.boundary[1])


def test_angle_sum_wrapping_twice_is_a_violation():
    # a fan of 6 triangles whose 2D images wind twice around the centre: flip-free, but 4π
    k = 6
    ang = 2 * np.pi * np.arange(k) / k
    v = np.vstack([[0, 0, 0], np.c_[np.cos(ang), np.sin(ang), np.zeros(k)]])
    f = np.array([[0, 1 + i, 1 + (i + 1) % k] for i in range(k)])
    p = FlattenProblem(v, f)
    uv = np.vstack([[0, 0], np.c_[np.cos(2 * ang), np.sin(2 * ang)]]) * 1.0
    uv[1 + 3:] *= 1.01  # break the overlap of the two turns (no zero-length edge)
    msgs = p.violations(uv)
    assert any("2π" in s for s in msgs), msgs


@st.composite
def triangles(draw):
    pts = np.array(draw(st.lists(st.tuples(*[st.floats(-10, 10)] * 3), min_size=3, max_size=3)))
    e1, e2 = pts[1] - pts[0], pts[2] - pts[0]
    area = 0.5 * np.linalg.norm(np.cross(e1, e2))
    scale = max(np.linalg.norm(e1), np.linalg.norm(e2), 1e-9)
    if area < 1e-2 * scale**2:
        pts[2] = pts[0] + np.array([-e1[1], e1[0], 0.0]) + np.array([0.0, 0.0, 1.0])
        if np.linalg.norm(np.cross(pts[1] - pts[0], pts[2] - pts[0])) < 1e-3:
            pts = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], float)
    return pts


@settings(max_examples=60, deadline=None)
@given(triangles())
def test_local_frame_is_an_isometric_unfolding(tri):
    v = tri
    f = np.array([[0, 1, 2]])
    q = local_frames(v, f)[0]
    for a, b in ((0, 1), (1, 2), (2, 0)):
        assert np.linalg.norm(q[a] - q[b]) == pytest.approx(np.linalg.norm(v[a] - v[b]), rel=1e-9, abs=1e-9)
    assert np.allclose(corner_angles(q, f), corner_angles(v, f), atol=1e-7)
    d = distortion(v, f, q)
    assert d["flips"] == 0 and d["len_err"] < 1e-7 and d["area_err"] < 1e-7

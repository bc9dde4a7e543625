"""Projection of 2D paths onto curved patches: flattening vs orthogonal (thesis §4.2.4-4.2.5)."""

import math
from pathlib import Path

import cv2
import numpy as np
import pytest
import trimesh
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from formulations.flatten import meshes
from hybridfab.driver import DEFAULT_CHAINS
from hybridfab.errors import UserError
from hybridfab.subtractive.image import raster_paths
from hybridfab.subtractive.patch import extract_patch, face_normals, flatten_patch
from hybridfab.subtractive.projection import length_errors, project, resample

SPACING = 0.5


def _letter(width_mm=32.9):
    """The outline of a letter "B" (3 closed contours), about 40 mm tall."""
    img = np.full((400, 400), 255, np.uint8)
    cv2.putText(img, "B", (60, 350), cv2.FONT_HERSHEY_SIMPLEX, 12, 0, 40)
    return raster_paths(img, width_mm).polylines


LETTER = _letter()
SLOPE = math.radians(30)
PATCHES = {
    # ~1 mm meshes, as in the thesis' Table 15 set-up
    "cylinder": (meshes.cylinder_strip(30.0, 2 * np.pi / 3, 60.0, 61, 64), (0.0, 0.0, 30.0)),
    "cone": (meshes.cone_strip(10.0, 60.0, SLOPE, 2 * np.pi / 3, 51, 65), (35.0, 0.0, -35.0 * math.tan(SLOPE))),
    "sphere": (meshes.sphere_cap(40.0, np.deg2rad(50), 35, 200), (0.0, 0.0, 40.0)),
}


def _flattened(name):
    (v, f), at = PATCHES[name]
    return flatten_patch(extract_patch(v, f, at, 90.0), list(DEFAULT_CHAINS["flatten"]))


@pytest.fixture(scope="module")
def flat():
    return {name: _flattened(name) for name in PATCHES}


def _surface_distance(patch, pts):
    m = trimesh.Trimesh(patch.vertices, patch.faces, process=False)
    _, d, _ = trimesh.proximity.closest_point(m, pts)
    return d


@pytest.mark.parametrize("name", ["cylinder", "cone"])
def test_developable_patches_keep_lengths(flat, name):
    patch = flat[name]
    mapped = project(LETTER, patch, "flatten", spacing_mm=SPACING)
    err = length_errors(mapped, SPACING)
    assert err["total_rel_error"] < 1e-4 and err["mean_rel_error"] < 1e-4, err
    assert err["length_2d_mm"] == pytest.approx(sum(np.sum(np.linalg.norm(np.diff(p, axis=0), axis=1))
                                                    for p in LETTER), rel=1e-9)
    # every point on the surface, and every chord too (segments split at triangle edges)
    assert _surface_distance(patch, mapped.points).max() < 1e-6
    same = mapped.path[1:] == mapped.path[:-1]
    mids = ((mapped.points[1:] + mapped.points[:-1]) / 2)[same]
    assert _surface_distance(patch, mids).max() < 1e-6
    ortho = length_errors(project(LETTER, patch, "orthogonal", spacing_mm=SPACING), SPACING)
    assert ortho["mean_abs_error_mm"] > 100 * err["mean_abs_error_mm"]


def test_sphere_cap_at_least_as_good_as_orthogonal(flat):
    patch = flat["sphere"]
    fl = length_errors(project(LETTER, patch, "flatten", spacing_mm=SPACING), SPACING)
    orth = project(LETTER, patch, "orthogonal", spacing_mm=SPACING)
    ot = length_errors(orth, SPACING)
    assert fl["max_abs_error_mm"] <= ot["max_abs_error_mm"], (fl, ot)
    assert _surface_distance(patch, orth.points).max() < 1e-6


def test_orthogonal_drops_straight_down(flat):
    patch = flat["cylinder"]
    mapped = project(LETTER, patch, "orthogonal", spacing_mm=SPACING)
    rows = mapped.path == 0
    xy = mapped.points[rows, :2]
    assert np.allclose(xy - patch.point[:2], mapped.logo[rows], atol=1e-9)


def test_interpolated_normals_beat_face_normals(flat):
    patch = flat["cylinder"]
    mapped = project(LETTER, patch, "flatten", spacing_mm=SPACING)
    p = mapped.points
    true = np.c_[np.zeros(len(p)), p[:, 1], p[:, 2]]
    true /= np.linalg.norm(true, axis=1, keepdims=True)
    interp = np.degrees(np.arccos(np.clip(np.sum(mapped.normals * true, 1), -1, 1)))
    face = face_normals(patch.vertices, patch.faces)[mapped.faces]
    facet = np.degrees(np.arccos(np.clip(np.sum(face * true, 1), -1, 1)))
    assert interp.max() < 0.05 < facet.max()


@pytest.mark.parametrize("angle", [0.0, 90.0, 30.0])
def test_placement_and_angle(flat, angle):
    """Logo centre -> placement point; +u along the surface's +X turned by the angle (CCW seen
    from outside), +v 90 deg further (not mirrored)."""
    patch = flat["cylinder"]
    line_u = [np.array([[0.0, 0.0], [4.0, 0.0]])]
    line_v = [np.array([[0.0, 0.0], [0.0, 4.0]])]
    pu = project(line_u, patch, "flatten", angle_deg=angle, spacing_mm=1.0).points
    pv = project(line_v, patch, "flatten", angle_deg=angle, spacing_mm=1.0).points
    assert np.allclose(pu[0], patch.point, atol=1e-9)
    du, dv = pu[1] - pu[0], pv[1] - pv[0]
    a = math.radians(angle)
    want_u = np.array([math.cos(a), math.sin(a), 0.0])
    assert np.dot(du / np.linalg.norm(du), want_u) > 0.999
    assert np.dot(np.cross(du, dv), patch.normal) > 0  # u, v, n right-handed: not mirrored


def test_resample_keeps_corners_and_spacing():
    poly = np.array([[0.0, 0], [10, 0], [10, 3.3]])
    r = resample(poly, 0.5)
    assert np.max(np.linalg.norm(np.diff(r, axis=0), axis=1)) <= 0.5 + 1e-12
    assert any(np.allclose(q, [10, 0]) for q in r) and np.allclose(r[-1], [10, 3.3])


def test_logo_that_does_not_fit(flat):
    with pytest.raises(UserError, match="does not fit"):
        project(_letter(300.0), flat["cylinder"], "flatten", spacing_mm=2.0)


def test_bad_placements():
    (v, f), _ = PATCHES["cylinder"]
    with pytest.raises(UserError, match="from the part's surface"):
        extract_patch(v, f, (0.0, 0.0, 60.0), 90.0)
    with pytest.raises(UserError, match="tilted"):
        extract_patch(v, f, (0.0, 30 * math.sin(math.radians(55)), 30 * math.cos(math.radians(55))), 40.0)
    with pytest.raises(UserError, match="reachable"):
        extract_patch(v, f[:, ::-1], (0.0, 0.0, 30.0), 90.0)  # all normals point down


def test_patch_on_a_closed_part_is_its_top():
    box = trimesh.creation.box((40, 30, 20))
    box.apply_translation((100, 100, 10))
    mesh = box.subdivide().subdivide()
    patch = extract_patch(np.asarray(mesh.vertices), np.asarray(mesh.faces), None, 90.0)
    assert np.allclose(patch.vertices[:, 2], 20.0) and np.allclose(patch.point, (100, 100, 20))
    patch = flatten_patch(patch, list(DEFAULT_CHAINS["flatten"]))
    mapped = project([np.array([[-5.0, -5.0], [5.0, 5.0]])], patch, "flatten", spacing_mm=0.5)
    assert np.allclose(mapped.points[:, 2], 20.0)
    assert length_errors(mapped, 0.5)["max_abs_error_mm"] < 1e-9


def _chord_error(case, seg):
    """Largest distance from the surface of the midpoints of the carved chords after splitting
    the segment ``seg`` (2, 2) at the triangle edges of the flattened piece ``case``."""
    from hybridfab.subtractive.projection import PlaneMesh

    mesh = PlaneMesh.build(case["uv"], case["faces"])
    pts, _, tri, bary = mesh.split_and_locate(seg, np.array([True, False]))
    assert (tri >= 0).all()
    xyz = np.einsum("ni,nij->nj", bary, case["xyz"][case["faces"][tri]])
    surface = trimesh.Trimesh(case["xyz"], case["faces"], process=False)
    _, d, _ = trimesh.proximity.closest_point(surface, (xyz[1:] + xyz[:-1]) / 2)
    return float(d.max())


FOLD = dict(np.load(Path(__file__).parent / "data" / "fold_crossing.npz"))


def test_a_chord_through_a_shared_vertex_is_split():
    """A piece of a flattened cone where a logo segment passes within rounding of a vertex
    shared by its two end triangles: no edge crossing of either triangle is found within the
    tolerances, and the chord used to be carved straight across the fold between them (4.2e-4
    mm below the surface: the failure seen with other library versions on the whole cone)."""
    assert _chord_error(FOLD, FOLD["segment"]) < 1e-9


@settings(max_examples=60, deadline=None)
@given(st.floats(0.05, 0.95), st.floats(0.05, 0.95), st.floats(-np.pi, np.pi), st.floats(0.2, 2.0))
def test_every_chord_lies_on_the_surface(s, t, heading, length):
    """Random segments through the same fold region: every chord of the split path lies on the
    surface (a mapped path never cuts across a fold of the mesh)."""
    a = FOLD["segment"][0] + (FOLD["segment"][1] - FOLD["segment"][0]) * s
    d = np.array([np.cos(heading), np.sin(heading)]) * length * t
    seg = np.array([a - d / 2, a + d / 2])
    from hybridfab.subtractive.projection import PlaneMesh

    tri, _ = PlaneMesh.build(FOLD["uv"], FOLD["faces"]).locate(seg)
    assume((tri >= 0).all())
    assert _chord_error(FOLD, seg) < 1e-9

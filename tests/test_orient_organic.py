"""Orientation of organic parts (no flat face): support that lands on the part, the footing in
place of a flat contact, the sliced ``support_area`` objective against the mesh estimate."""

from pathlib import Path

import numpy as np
import pytest
import trimesh
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from formulations.orient import OrientProblem
from formulations.orient.support import sliced_support, voxelize
from solvers import SolveOptions, get_solver, solvers_for
from tests.conformance import check_conformance

DATA = Path(__file__).parent / "data" / "organic"
CRITTER = trimesh.load(DATA / "critter.stl")
MUSHROOM = trimesh.load(DATA / "mushroom.stl")


def _terms(p, u):
    return {k: float(v[0]) for k, v in p.terms(u).items()}


def _previous_robust(p, u):
    """The robust objective before support landed on the part (every column to the bed, flat
    contact required), from the terms it was made of."""
    t = _terms(p, u)
    req = p.contact_required_mm2
    deficit = max(req - t["contact_mm2"], 0.0) / req
    return t["robust_support_mm3"] + p.total_area_mm2 * p.size_mm * deficit + 2e-3 * p.total_area_mm2 * t["height_mm"]


def _angle_deg(a, b):
    a, b = np.asarray(a) / np.linalg.norm(a), np.asarray(b) / np.linalg.norm(b)
    return np.degrees(np.arccos(np.clip(a @ b, -1, 1)))


def boxes(*specs):
    """Union of axis-aligned boxes ((sx, sy, sz), (cx, cy, cz)), watertight."""
    parts = [trimesh.creation.box(s).apply_translation(c) for s, c in specs]
    m = trimesh.boolean.union(parts) if len(parts) > 1 else parts[0]
    assert m.is_watertight
    return m


# a T: a 40 x 10 x 4 plate on a 10 x 10 x 20 stem (300 mm^2 overhang, 20 mm above the bed)
T_SHAPE = boxes(((10, 10, 20), (0, 0, 10)), ((40, 10, 4), (0, 0, 22)))
# a table-like mushroom over a base: 30 x 30 x 3 cap on a 10 x 10 stem on a 40 x 40 x 3 base
# (800 mm^2 of overhang whose support lands on the base, 20 mm below; 23 mm to the bed)
CAP_ON_BASE = boxes(((40, 40, 3), (0, 0, 1.5)), ((10, 10, 20.5), (0, 0, 13)), ((30, 30, 3), (0, 0, 24.5)))


def test_critter_lying_beats_standing_on_its_small_feet():
    """Standing on its feet needs tall support under body and head; the previous objective
    still preferred it because no other pose has the flat contact it required."""
    p = OrientProblem(CRITTER.vertices, CRITTER.faces)
    stand, back = [0, 0, 1], [0, 0, -1]
    assert p.objective(back) < 0.7 * p.objective(stand)
    assert _previous_robust(p, stand) < _previous_robust(p, back)       # the failure it fixes
    t = _terms(p, back)
    assert t["contact_mm2"] < p.contact_required_mm2 <= t["footing_mm2"]  # stands on support
    r = get_solver("orient", "sampled").solve(p, SolveOptions(time_limit_s=20))
    assert _angle_deg(r.solution, stand) > 45
    assert r.objective < 0.7 * p.objective(stand)


@pytest.mark.parametrize("objective", ["robust", "support_area"])
def test_mushroom_cap_down_beats_cap_up(objective):
    p = OrientProblem(MUSHROOM.vertices, MUSHROOM.faces, objective)
    assert p.objective([0, 0, -1]) < 0.5 * p.objective([0, 0, 1])


def test_support_lands_on_the_part():
    p = OrientProblem(CAP_ON_BASE.vertices, CAP_ON_BASE.faces, margin_deg=0.0)
    t = _terms(p, [0, 0, 1])
    assert t["support_mm3"] == pytest.approx(800 * 23, rel=1e-6)       # to the bed
    assert t["landed_support_mm3"] == pytest.approx(800 * 20, rel=0.05)   # to the base
    assert t["overhang_proj_mm2"] == pytest.approx(800, rel=0.02)
    assert t["on_part_mm2"] == pytest.approx(800, rel=0.05)
    assert t["footing_mm2"] == pytest.approx(1600, rel=0.02)            # the base, no column


@pytest.mark.parametrize("mesh, volume, area", [(T_SHAPE, 300 * 20, 300), (CAP_ON_BASE, 800 * 20, 800)],
                         ids=["T", "cap-on-base"])
def test_support_area_agrees_with_the_mesh_estimate(mesh, volume, area):
    """Without the widening, the sliced estimate is the mesh estimate within 10 % (voxels of
    size / 96: the detection's one-pixel offset eats a ring around the stem, and the layers are
    whole pixels); the 1 mm widening adds at most about the overhang's outline x 1.5 mm."""
    p = OrientProblem(mesh.vertices, mesh.faces, "support_area", margin_deg=0.0)
    t = _terms(p, [0, 0, 1])
    assert t["landed_support_mm3"] == pytest.approx(volume, rel=0.05)
    tri = p.vertices[p.faces]
    pixel = p.size_mm / 96
    v, a, _ = sliced_support(tri, pixel, 45.0, grow_mm=0.0)
    assert v == pytest.approx(t["landed_support_mm3"], rel=0.10)
    assert a == pytest.approx(t["overhang_proj_mm2"], rel=0.10)
    s = p.sliced_terms([0, 0, 1])
    assert a < s["sliced_overhang_mm2"] < a + 1.5 * 2 * (mesh.extents[0] + mesh.extents[1])


def test_support_area_ranks_final_candidates_with_the_sliced_estimate():
    p = OrientProblem(CRITTER.vertices, CRITTER.faces, "support_area")
    assert p.expensive and not OrientProblem(CRITTER.vertices, CRITTER.faces).expensive
    u = np.array([0.3, -0.2, 0.9])
    robust = OrientProblem(CRITTER.vertices, CRITTER.faces).objective(u)
    assert p.screen_many(u[None])[0] == pytest.approx(robust)
    assert p.objective(u) != pytest.approx(robust)
    for name, backend in (("sampled", {}), ("nelder_mead", {"starts": 6, "max_evals": 60})):
        r = get_solver("orient", name).solve(p, SolveOptions(time_limit_s=20, backend=backend))
        assert r.status.has_solution
        assert r.objective == pytest.approx(p.objective(r.solution))
        assert r.objective < 0.7 * p.objective([0, 0, 1])


@pytest.mark.parametrize("name", solvers_for("orient"))
def test_conformance_support_area(name):
    """Every orient solver either minimises support_area within the common contract, or (as
    declared by its supported cost kinds) refuses it before any work."""
    from formulations.errors import Unsupported
    from solvers import SolveOptions, get_solver, solver_class

    p = OrientProblem(MUSHROOM.vertices, MUSHROOM.faces, "support_area")
    if not solver_class("orient", name).supports_cost("support_area"):
        with pytest.raises(Unsupported, match="support_area"):
            get_solver("orient", name).solve(p, SolveOptions(time_limit_s=2.0))
        return
    check_conformance("orient", name, p, time_limit_s=2.0)


@settings(max_examples=12, deadline=None)
@given(st.floats(6.0, 20.0), st.integers(0, 10_000))
def test_voxel_volume_matches_the_mesh(radius, seed):
    """The parity voxelisation of a closed mesh, in any pose, has the mesh's volume."""
    m = trimesh.creation.icosphere(subdivisions=3, radius=radius)
    m.apply_scale([1.0, 0.7, 0.5])
    m.apply_transform(np.r_[np.c_[Rotation.random(random_state=seed).as_matrix(), np.zeros(3)], [[0, 0, 0, 1]]])
    tri = m.vertices[m.faces] - [0, 0, m.bounds[0, 2]]
    pixel = radius / 20
    occ = voxelize(tri, pixel, pixel)
    assert occ.sum() * pixel**3 == pytest.approx(m.volume, rel=0.06)


@settings(max_examples=5, deadline=None)
@given(st.floats(-50, 50), st.floats(-50, 50), st.floats(-20, 20), st.integers(0, 10_000))
def test_estimates_do_not_depend_on_where_the_part_is(dx, dy, dz, seed):
    """Moving the part leaves every term (and the sliced estimate) unchanged."""
    u = Rotation.random(random_state=seed).apply([0.0, 0.0, 1.0])
    a = OrientProblem(T_SHAPE.vertices, T_SHAPE.faces)
    b = OrientProblem(T_SHAPE.vertices + [dx, dy, dz], T_SHAPE.faces)
    ta, tb = _terms(a, u), _terms(b, u)
    for k in ta:
        assert tb[k] == pytest.approx(ta[k], rel=1e-4, abs=1e-6), k
    assert b.sliced_terms(u)["sliced_support_mm3"] == pytest.approx(
        a.sliced_terms(u)["sliced_support_mm3"], rel=0.03, abs=5.0)

"""Orientation: the table of the thesis, the cube, rotation invariance, the literal objective's
failure, conformance of every registered orient solver."""

import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from formulations.errors import InvalidProblem
from formulations.orient import OrientProblem, rotation_to_up
from solvers import SolveOptions, get_solver, solvers_for
from tests.conformance import check_conformance


def table_mesh():
    """A 60 x 40 x 5 mm top on four 5 x 5 x 30 mm legs, standing on its legs (watertight)."""
    parts = [trimesh.creation.box((60, 40, 5)).apply_translation((0, 0, 32.5))]
    for sx in (-1, 1):
        for sy in (-1, 1):
            parts.append(trimesh.creation.box((5, 5, 30.5)).apply_translation((sx * 27.5, sy * 17.5, 15.25)))
    m = trimesh.boolean.union(parts)
    assert m.is_watertight
    return m


TABLE = table_mesh()
CUBE = trimesh.creation.box((20, 20, 20))


def _solve(mesh, name="sampled", objective="robust", rot=None):
    v = np.asarray(mesh.vertices) if rot is None else np.asarray(mesh.vertices) @ rot.T
    p = OrientProblem(v, mesh.faces, objective)
    r = get_solver("orient", name).solve(p, SolveOptions(time_limit_s=5))
    assert r.status.has_solution
    return p, r


def _angle_deg(a, b):
    a, b = np.asarray(a) / np.linalg.norm(a), np.asarray(b) / np.linalg.norm(b)
    return np.degrees(np.arccos(np.clip(a @ b, -1, 1)))


@pytest.mark.parametrize("name", ["sampled", "nelder_mead"])
def test_table_on_its_legs_is_turned_top_down_with_zero_support(name):
    p, r = _solve(TABLE, name)
    t = {k: float(v[0]) for k, v in p.terms(r.solution).items()}
    # standing on its legs it needs support under the whole top
    legs_down = {k: float(v[0]) for k, v in p.terms([0, 0, 1]).items()}
    assert legs_down["support_mm3"] > 50_000
    # turned over: the top lies on the bed, the legs point up, nothing overhangs
    assert _angle_deg(r.solution, [0, 0, -1]) < 1.0
    assert t["support_mm3"] == pytest.approx(0, abs=1e-6)
    assert t["contact_mm2"] == pytest.approx(2400, rel=1e-6)


def test_table_given_legs_up_stays_legs_up():
    flipped = TABLE.copy().apply_transform(trimesh.transformations.rotation_matrix(np.pi, [1, 0, 0]))
    p, r = _solve(flipped)
    assert _angle_deg(r.solution, [0, 0, 1]) < 1.0
    assert float(p.terms(r.solution)["support_mm3"][0]) == pytest.approx(0, abs=1e-6)


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_same_answer_whatever_the_input_pose(seed):
    rot = Rotation.random(random_state=seed).as_matrix()
    p, r = _solve(TABLE, rot=rot)
    # the answer, taken back to the table's own frame, is the same pose: top down
    assert _angle_deg(rot.T @ r.solution, [0, 0, -1]) < 2.0
    assert float(p.terms(r.solution)["support_mm3"][0]) == pytest.approx(0, abs=1e-3)


def test_cube_stays_flat():
    p, r = _solve(CUBE)
    assert _angle_deg(r.solution, [0, 0, 1]) < 1e-6     # ties keep the pose it came in
    t = p.terms(r.solution)
    assert float(t["contact_mm2"][0]) == pytest.approx(400)
    assert float(t["support_mm3"][0]) == 0
    rot = Rotation.random(random_state=7).as_matrix()
    p2, r2 = _solve(CUBE, rot=rot)
    back = rot.T @ r2.solution
    assert np.max(np.abs(back)) == pytest.approx(1, abs=1e-3)  # some face of the cube is down
    assert float(p2.terms(r2.solution)["contact_mm2"][0]) == pytest.approx(400, rel=1e-3)


def test_literal_thesis_objective_balances_the_part():
    """The thesis' objective (overhang area beyond 45 deg) is minimised by balancing the cube on
    an edge or vertex: no bed contact, and more real support than lying flat."""
    p, r = _solve(CUBE, objective="thesis")
    t = {k: float(v[0]) for k, v in p.terms(r.solution).items()}
    flat = {k: float(v[0]) for k, v in p.terms([0, 0, 1]).items()}
    assert r.objective == 0 < flat["overhang_mm2"]       # it "beats" lying flat...
    assert t["contact_mm2"] == 0 < flat["contact_mm2"]   # ...by standing on an edge or vertex,
    assert t["robust_support_mm3"] > flat["robust_support_mm3"] == 0  # and tilts faces just past 45 deg
    # the default objective does not fall for it
    robust = OrientProblem(CUBE.vertices, CUBE.faces)
    assert robust.objective(r.solution) > robust.objective([0, 0, 1])


def test_terms_and_rotation():
    p = OrientProblem(TABLE.vertices, TABLE.faces)
    for u in ([0, 0, 1], [0, 0, -1], [1, 2, 3]):
        R = rotation_to_up(u)
        assert np.allclose(R @ (np.array(u) / np.linalg.norm(u)), [0, 0, 1])
        assert np.allclose(R @ R.T, np.eye(3)) and np.linalg.det(R) == pytest.approx(1)
    t = p.terms([0, 0, 1])
    assert float(t["height_mm"][0]) == pytest.approx(35)
    assert float(t["contact_mm2"][0]) == pytest.approx(100)      # four 5 x 5 feet
    # thesis objective counts the feet and the underside of the top (every down face)
    assert float(t["overhang_mm2"][0]) == pytest.approx(2400)


def test_callable_objective_and_bad_input():
    p = OrientProblem(CUBE.vertices, CUBE.faces, objective_name=lambda prob, u: float(u[0]))
    r = get_solver("orient", "sampled").solve(p, SolveOptions(time_limit_s=2))
    assert r.status.has_solution and r.solution[0] / np.linalg.norm(r.solution) < -0.99
    with pytest.raises(InvalidProblem, match="unknown orient objective"):
        OrientProblem(CUBE.vertices, CUBE.faces, "suport")
    with pytest.raises(InvalidProblem, match="NaN"):
        OrientProblem(np.full((3, 3), np.nan), [[0, 1, 2]])
    assert p.violations([0, 0, 0]) == ["the up direction is the zero vector"]


@pytest.mark.parametrize("name", solvers_for("orient"))
def test_conformance(name):
    """The default objective, or the first one the solver declares when it cannot encode it."""
    from solvers import solver_class

    cls = solver_class("orient", name)
    objective = "robust" if cls.supports_cost("robust") else cls.supports_costs[0]
    p = OrientProblem(TABLE.vertices, TABLE.faces, objective)
    check_conformance("orient", name, p, time_limit_s=3.0)


@pytest.mark.slow
def test_speed_30k_faces():
    from pathlib import Path

    m = trimesh.load(Path(__file__).parent / "data/layout/cup1.stl")
    assert len(m.faces) > 30_000
    p = OrientProblem(m.vertices, m.faces)
    r = get_solver("orient", "sampled").solve(p, SolveOptions(time_limit_s=10))
    # target is < 1 s; the bound leaves room for a loaded 2-core CI machine
    assert r.wall_time_s < 4.0

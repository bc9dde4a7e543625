"""Flatten solvers: conformance over the registry and the stage's contract
(no flipped triangle in a solution, true scale, every solver at least as good as its anchor)."""

from pathlib import Path

import numpy as np
import pytest
import trimesh

from formulations.errors import Unsupported
from formulations.flatten import FlattenProblem, distortion
from formulations.flatten import meshes as M
from formulations.flatten.topology import angle_sums
from hybridfab.driver import DEFAULT_CHAINS
from solvers import (
    InvalidOptions,
    SolveOptions,
    Status,
    get_solver,
    is_available,
    solve_with_chain,
    solvers_for,
)
from tests.conformance import check_conformance

SMALL = FlattenProblem(*M.wave(7, amplitude=0.15), name="wave7")
CYLINDER = FlattenProblem(*M.cylinder_strip(n_along=7, n_around=9), name="cylinder")
CONE = FlattenProblem(*M.cone_strip(n_radial=6, n_around=9), name="cone")
HEMISPHERE = FlattenProblem(*M.hemisphere(), name="hemisphere")
CURVED = FlattenProblem(*M.wave(14, amplitude=0.8), name="wave14-0.8")   # spring's averaging flips here
HOLED = FlattenProblem(*M.punch_hole(*M.wave(10), radius=0.35), name="wave-hole")


def _need(name):
    if not is_available("flatten", name):
        pytest.skip(f"backend of flatten/{name} not installed")


def test_the_stage_has_the_four_solvers():
    assert {"lscm", "arap", "spring", "ipopt"} <= set(solvers_for("flatten"))


@pytest.mark.parametrize("name", solvers_for("flatten"))
def test_conformance(name):
    _need(name)
    res = check_conformance("flatten", name, SMALL, time_limit_s=3.0)
    assert res.solution.shape == (SMALL.n, 2)
    assert res.extra["flips"] == 0


@pytest.mark.parametrize("name", solvers_for("flatten"))
@pytest.mark.parametrize("problem", [CYLINDER, CONE], ids=["cylinder", "cone"])
def test_developable_strip_flattens_exactly(name, problem):
    _need(name)
    res = get_solver("flatten", name).solve(problem, SolveOptions(time_limit_s=10))
    assert res.status.has_solution, res.log
    d = distortion(problem.vertices, problem.faces, res.solution)
    assert d["len_err_max"] < 1e-6 and d["area_err_max"] < 1e-6 and d["ang_err_max"] < 1e-6, d
    assert d["scale"] == pytest.approx(1.0, abs=1e-6)   # millimetres, not just a shape
    assert d["flips"] == 0 and d["boundary_simple"]


@pytest.mark.parametrize("name", solvers_for("flatten"))
@pytest.mark.parametrize("problem", [HEMISPHERE, CURVED, HOLED], ids=["hemisphere", "curved", "hole"])
def test_no_flip_goes_unreported(name, problem):
    _need(name)
    res = get_solver("flatten", name).solve(problem, SolveOptions(time_limit_s=3))
    assert res.solution is not None, res.log
    flips = distortion(problem.vertices, problem.faces, res.solution)["flips"]
    assert res.extra["flips"] == problem.flips(res.solution) >= flips
    if res.extra["flips"]:
        assert res.status == Status.NO_SOLUTION
        assert "flipped" in res.log and any("flipped" in v for v in res.extra["violations"])
    else:
        assert res.status.has_solution


def test_the_thesis_spring_pipeline_flips_on_a_strongly_curved_patch_and_says_so():
    res = get_solver("flatten", "spring").solve(CURVED, SolveOptions(time_limit_s=3))
    assert res.extra["flips_after_averaging"] > 0
    assert res.status == Status.NO_SOLUTION and res.extra["flips"] > 0


@pytest.mark.parametrize("problem", [HEMISPHERE, CURVED, HOLED], ids=["hemisphere", "curved", "hole"])
def test_default_chain_is_flip_free(problem):
    res, _ = solve_with_chain("flatten", list(DEFAULT_CHAINS["flatten"]), problem, SolveOptions(time_limit_s=5))
    assert res.status.has_solution, res.log
    d = distortion(problem.vertices, problem.faces, res.solution)
    assert d["flips"] == 0 and d["boundary_simple"]
    assert problem.violations(res.solution) == []


def test_arap_meets_the_hemisphere_targets():
    res = get_solver("flatten", "arap").solve(HEMISPHERE, SolveOptions(time_limit_s=5))
    d = res.extra["metrics"]
    assert d["flips"] == 0
    assert d["len_err"] <= 0.121 and d["ang_err"] <= 0.065 and d["area_err"] <= 0.177, d


def test_arap_beats_thesis_table14_on_the_wave():
    p = FlattenProblem(*M.wave())
    d = get_solver("flatten", "arap").solve(p, SolveOptions(time_limit_s=5)).extra["metrics"]
    assert d["len_err"] < 0.0204 and d["ang_err"] < 0.0313 and d["area_err"] < 0.0306, d


@pytest.mark.parametrize("problem", [SMALL, HEMISPHERE, HOLED], ids=["wave", "hemisphere", "hole"])
def test_ipopt_constraints_hold_and_objective_not_above_start(problem):
    _need("ipopt")
    res = get_solver("flatten", "ipopt").solve(problem, SolveOptions(time_limit_s=20))
    assert res.status.has_solution, res.log
    uv = res.solution
    assert res.objective <= res.extra["start_objective"]
    assert res.extra["max_constraint_violation"] <= 1e-6
    sums = angle_sums(uv, problem.faces, problem.n)[problem.interior]
    assert np.max(np.abs(sums - 2 * np.pi)) <= 1e-6                 # eq. 4-13
    assert np.min(problem.lengths_2d(uv) / problem.lengths_3d) > 0  # eq. 4-15
    assert problem.flips(uv) == 0 and problem.violations(uv) == []


def test_ipopt_improves_the_ebf_energy_of_its_start_on_a_curved_patch():
    _need("ipopt")
    res = get_solver("flatten", "ipopt").solve(HEMISPHERE, SolveOptions(time_limit_s=20))
    # a local KKT point is no proof: feasible + converged; the only bound is the certified
    # angle-defect bound every flatten solver reports (far below the answer)
    from formulations.flatten.bounds import angle_defect_bound

    assert res.status == Status.FEASIBLE and res.stop_reason == "converged"
    assert res.bound == angle_defect_bound(HEMISPHERE) and res.bound < 1e-3 * res.objective
    assert res.extra["returned_start"] is False
    assert res.objective < 0.9 * res.extra["start_objective"]
    assert res.extra["formulation"] == "lengths" and res.extra["layout_spread_mm"] < 1e-6


def test_ipopt_returns_its_start_when_cut_short():
    _need("ipopt")
    res = get_solver("flatten", "ipopt").solve(HEMISPHERE, SolveOptions(time_limit_s=20, backend={"max_iter": 1}))
    assert res.objective <= res.extra["start_objective"] + 1e-12
    assert res.extra["return_status"] == "Maximum_Iterations_Exceeded"
    if res.extra["returned_start"]:
        assert "returning the start" in res.log


def test_ipopt_refuses_a_custom_cost():
    _need("ipopt")
    p = FlattenProblem(*M.wave(5), cost=lambda prob, uv: 0.0)
    with pytest.raises(Unsupported, match="flatten/ipopt cannot minimise a 'callable' cost"):
        get_solver("flatten", "ipopt").solve(p, SolveOptions(time_limit_s=2))


def test_heuristics_accept_a_custom_cost():
    p = FlattenProblem(*M.wave(5), cost=lambda prob, uv: float(np.ptp(uv[:, 0])))
    res = get_solver("flatten", "arap").solve(p, SolveOptions(time_limit_s=2))
    assert res.objective == pytest.approx(float(np.ptp(res.solution[:, 0])))


def test_unknown_backend_option_is_refused():
    # a misspelt option is the caller's error, raised at once (not a backend crash Result)
    with pytest.raises(InvalidOptions, match=r"unknown backend option\(s\) \['iters'\].*max_iterations"):
        get_solver("flatten", "arap").solve(SMALL, SolveOptions(backend={"iters": 3}))


def test_arap_from_tutte_is_flip_free_and_close_to_arap_from_lscm():
    a = get_solver("flatten", "arap").solve(HEMISPHERE, SolveOptions(backend={"init": "tutte"}))
    b = get_solver("flatten", "arap").solve(HEMISPHERE, SolveOptions(backend={"init": "lscm"}))
    assert a.extra["flips"] == 0 and b.extra["flips"] == 0
    assert a.extra["arap_energy"] == pytest.approx(b.extra["arap_energy"], rel=0.05)


MOAI = Path(__file__).parent / "data" / "flatten" / "moai.stl"


@pytest.mark.parametrize("direction", [(0, 17, 45), (16, 0, 45)], ids=["front", "side"])
def test_real_scan_patch_is_flip_free_simple_and_true_to_scale(direction):
    mesh = trimesh.load(MOAI)
    v, f = np.asarray(mesh.vertices), np.asarray(mesh.faces)
    center = v[np.argmin(np.linalg.norm(v - np.asarray(direction, float), axis=1))]
    p = FlattenProblem(*M.cut_patch(v, f, center, 10.0))
    res, _ = solve_with_chain("flatten", list(DEFAULT_CHAINS["flatten"]), p, SolveOptions(time_limit_s=5))
    d = distortion(p.vertices, p.faces, res.solution)
    # the front patch has a notch ARAP folds over the patch unless its boundary guard holds
    assert res.status.has_solution and d["flips"] == 0 and d["boundary_simple"], d
    assert abs(d["scale"] - 1) < 0.01


def test_ipopt_never_returns_a_folded_boundary_by_default():
    _need("ipopt")
    mesh = trimesh.load(MOAI)
    v, f = np.asarray(mesh.vertices), np.asarray(mesh.faces)
    center = v[np.argmin(np.linalg.norm(v - np.array([0.0, 17.0, 45.0]), axis=1))]
    p = FlattenProblem(*M.cut_patch(v, f, center, 10.0))
    guarded = get_solver("flatten", "ipopt").solve(p, SolveOptions(time_limit_s=30))
    assert distortion(p.vertices, p.faces, guarded.solution)["boundary_simple"]
    raw = get_solver("flatten", "ipopt").solve(p, SolveOptions(time_limit_s=30,
                                                               backend={"keep_boundary_simple": False}))
    assert not distortion(p.vertices, p.faces, raw.solution)["boundary_simple"]   # the EBF optimum folds here
    assert guarded.extra["returned_start"] and "folds boundary loop" in guarded.log

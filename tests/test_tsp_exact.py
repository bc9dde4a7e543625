"""Exact TSP models (dfj, circuit, mtz): TSPLIB goldens, brute-force checks on open paths and
fixed ends, callable and asymmetric costs, honest time limits, and the model builders alone."""

import itertools
from pathlib import Path

import numpy as np
import pytest

from formulations.errors import Unsupported
from formulations.tsp import TourProblem
from formulations.tsp.circuit import build_circuit
from formulations.tsp.dfj import blossoms, build_dfj, components, min_cut_sets
from formulations.tsp.model_data import arc_data, floor_scaled_costs, successors_from_edges
from formulations.tsp.mtz import build_mtz
from formulations.tsp.tsplib import read_tsplib
from solvers import InvalidOptions, SolveOptions, Status, get_solver, solvers_for

DATA = Path(__file__).parent / "data" / "tsplib"
EXACT = ["dfj", "circuit", "mtz"]


def brute_force(problem: TourProblem) -> float:
    """Optimum by enumeration (n <= 8), honouring open paths and fixed ends."""
    n = problem.n
    best = np.inf
    for perm in itertools.permutations(range(n)):
        if problem.closed and perm[0] != 0:
            continue  # rotations of a closed tour have the same length
        if problem.violations(list(perm)) and not problem.closed:
            continue
        best = min(best, problem.objective(list(perm)))
    return float(best)


def test_exact_solvers_are_registered_as_exact():
    assert set(EXACT) <= set(solvers_for("tsp", exact=True))


@pytest.mark.golden
@pytest.mark.parametrize("solver", ["dfj", "circuit"])
@pytest.mark.parametrize("instance, optimum", [("eil51", 426), ("berlin52", 7542)])
def test_tsplib_goldens_proven_optimal(solver, instance, optimum):
    p = read_tsplib(DATA / f"{instance}.tsp")
    res = get_solver("tsp", solver).solve(p, SolveOptions(time_limit_s=30))
    assert res.status == Status.OPTIMAL, res.summary()
    assert res.objective == optimum and res.bound == optimum and res.gap == 0
    assert res.stop_reason == "proven"
    assert p.violations(res.solution) == []


@pytest.mark.slow
def test_dfj_proves_kroB100():
    p = read_tsplib(DATA / "kroB100.tsp")
    res = get_solver("tsp", "dfj").solve(p, SolveOptions(time_limit_s=120))
    assert res.status == Status.OPTIMAL and res.objective == 22141 == p.optimum


def test_mtz_time_limit_is_honest_on_100_cities():
    p = read_tsplib(DATA / "kroB100.tsp")
    res = get_solver("tsp", "mtz").solve(p, SolveOptions(time_limit_s=1.0))
    assert res.status in (Status.FEASIBLE, Status.NO_SOLUTION)
    assert res.stop_reason == "time_limit"
    assert res.wall_time_s < 1.0 + 2.0
    if res.status == Status.FEASIBLE:
        assert res.bound is not None and res.bound <= res.objective
        assert res.objective >= p.optimum and res.bound <= p.optimum
        assert res.gap > 0


@pytest.mark.parametrize("backend", ["scip", "cp-sat"])
def test_mtz_backends_prove_small_optimum(backend):
    pts = np.random.default_rng(3).integers(0, 100, (8, 2))
    p = TourProblem(points=pts, metric="euc_2d")
    res = get_solver("tsp", "mtz").solve(p, SolveOptions(time_limit_s=20, backend={"backend": backend}))
    assert res.status == Status.OPTIMAL and res.objective == brute_force(p)
    assert res.extra["backend"] == backend


def test_mtz_rejects_unknown_backend():
    p = TourProblem(points=np.eye(3, 2))
    with pytest.raises(InvalidOptions):
        get_solver("tsp", "mtz").solve(p, SolveOptions(backend={"backend": "gurobi"}))
    with pytest.raises(InvalidOptions):
        get_solver("tsp", "dfj").solve(p, SolveOptions(backend={"lpcuts": False}))
    with pytest.raises(InvalidOptions):
        get_solver("tsp", "circuit").solve(p, SolveOptions(backend={"not_a_cp_sat_parameter": 1}))


def _variants(rng, n=7):
    pts = rng.random((n, 2)) * 100
    yield TourProblem(points=pts)
    yield TourProblem(points=pts, start=3)
    yield TourProblem(points=pts, closed=False)
    yield TourProblem(points=pts, closed=False, start=2)
    yield TourProblem(points=pts, closed=False, end=5)
    yield TourProblem(points=pts, closed=False, start=1, end=4)
    yield TourProblem(points=pts, metric="chebyshev", closed=False, start=0)
    yield TourProblem(points=pts, metric="manhattan")


@pytest.mark.parametrize("solver", EXACT)
def test_open_paths_and_fixed_ends_match_brute_force(solver):
    rng = np.random.default_rng(11)
    for p in _variants(rng):
        res = get_solver("tsp", solver).solve(p, SolveOptions(time_limit_s=20))
        assert res.status == Status.OPTIMAL, (p, res.summary())
        assert p.violations(res.solution) == []
        opt = brute_force(p)
        assert res.objective == pytest.approx(opt, rel=1e-9), (p.closed, p.start, p.end)
        assert res.bound <= res.objective + 1e-9 and res.bound >= opt * (1 - 1e-6)


@pytest.mark.parametrize("solver", EXACT)
def test_asymmetric_matrix(solver):
    m = np.random.default_rng(5).integers(1, 50, (7, 7)).astype(float)
    np.fill_diagonal(m, 0)
    for p in (TourProblem(matrix=m), TourProblem(matrix=m, closed=False, start=6, end=2)):
        res = get_solver("tsp", solver).solve(p, SolveOptions(time_limit_s=20))
        assert res.status == Status.OPTIMAL and res.objective == brute_force(p)


@pytest.mark.parametrize("solver", EXACT)
def test_callable_metric_is_tabulated(solver):
    pts = np.random.default_rng(2).random((7, 2)) * 10

    def lifted(a, b):  # a gantry move: planar distance plus a fixed lift-and-lower
        return float(np.hypot(*(a - b))) + 2.0

    p = TourProblem(points=pts, metric=lifted, closed=False)
    res = get_solver("tsp", solver).solve(p, SolveOptions(time_limit_s=20))
    assert res.status == Status.OPTIMAL
    assert res.objective == pytest.approx(brute_force(p), rel=1e-9)


@pytest.mark.parametrize("solver", EXACT)
def test_callable_that_fails_is_refused(solver):
    def broken(a, b):
        raise RuntimeError("no cost here")

    p = TourProblem(points=np.eye(4, 2), metric=broken)
    with pytest.raises(Unsupported, match="could not be tabulated"):
        get_solver("tsp", solver).solve(p, SolveOptions(time_limit_s=2))


def test_too_large_for_an_exact_model_is_refused():
    p = TourProblem(points=np.random.default_rng(0).random((301, 2)))
    with pytest.raises(Unsupported, match="limited to 300 nodes"):
        get_solver("tsp", "mtz").solve(p, SolveOptions(time_limit_s=1))


@pytest.mark.parametrize("solver", EXACT)
def test_two_nodes(solver):
    for p in (TourProblem(points=[[0, 0], [3, 4]]), TourProblem(points=[[0, 0], [3, 4]], closed=False, end=0)):
        res = get_solver("tsp", solver).solve(p, SolveOptions(time_limit_s=5))
        assert res.status == Status.OPTIMAL and p.violations(res.solution) == []
        assert res.objective == (10 if p.closed else 5)


def test_float_costs_bound_is_never_above_the_optimum():
    # circuit floors scaled costs: the bound must stay <= the true optimum
    pts = np.random.default_rng(8).random((8, 2))
    p = TourProblem(points=pts)
    opt = brute_force(p)
    for solver in EXACT:
        res = get_solver("tsp", solver).solve(p, SolveOptions(time_limit_s=20))
        assert res.bound <= opt + 1e-12 and res.objective == pytest.approx(opt, rel=1e-9)


def test_floor_scaling_is_below_the_costs_and_precise():
    p = TourProblem(points=np.random.default_rng(1).random((20, 2)))
    data = arc_data(p, max_nodes=100, model="test")
    ints, scale = floor_scaled_costs(data)
    assert np.all(ints / scale <= data.cost) and np.all(data.cost - ints / scale < 1.0 / scale + 1e-15)
    assert data.closed_arcs / scale <= 1e-6 * p.objective(np.arange(20))
    assert floor_scaled_costs(arc_data(read_tsplib(DATA / "eil51.tsp"), max_nodes=100, model="t"))[1] == 1


# -- the builders alone (they build, they do not solve) ----------------------------------------

def test_builders_shapes():
    p = TourProblem(points=np.random.default_rng(0).random((6, 2)), closed=False, start=0)
    data = arc_data(p, max_nodes=10, model="t")
    assert data.n_nodes == 7 and data.dummy == 6
    assert data.allowed[6].sum() == 1 and data.allowed[6, 0]
    mtz = build_mtz(data)
    assert len(mtz.x) == int(data.allowed.sum()) and len(mtz.u) == 6 and mtz.root == 6
    dfj = build_dfj(data)
    assert not dfj.directed and len(dfj.x) == 21 and data.forced_edges() == [(0, 6)]
    circ = build_circuit(data)
    assert len(circ.x) == int(data.allowed.sum()) and circ.scale >= 1


def test_separation_routines():
    # two triangles (0,1,2) and (3,4,5): two components, and a min cut of 0 between them
    tri = {(0, 1): 1.0, (1, 2): 1.0, (0, 2): 1.0, (3, 4): 1.0, (4, 5): 1.0, (3, 5): 1.0}
    assert sorted(map(sorted, components(6, tri))) == [[0, 1, 2], [3, 4, 5]]
    assert sorted(map(sorted, min_cut_sets(6, tri))) == [[0, 1, 2], [3, 4, 5]]
    # the classic fractional point: a handle {0,1,2} with halves, three teeth at 1
    frac = {(0, 1): .5, (1, 2): .5, (0, 2): .5, (0, 3): 1, (1, 4): 1, (2, 5): 1,
            (3, 4): .5, (4, 5): .5, (3, 5): .5}
    found = blossoms(6, frac)
    assert found and sorted(found[0][0]) in ([0, 1, 2], [3, 4, 5]) and len(found[0][1]) == 3


def test_successors_from_edges_orients_fixed_start():
    p = TourProblem(points=np.random.default_rng(0).random((4, 2)), closed=False, start=2)
    data = arc_data(p, max_nodes=10, model="t")
    succ = successors_from_edges(data, [(0, 1), (1, 2), (0, 3), (2, 4), (3, 4)])
    assert succ[4] == 2


def test_exact_start_tour_is_the_nearest_neighbour_walk():
    # the exact models' start tour and the tsp/nearest_neighbour solver walk the same way
    from formulations.tsp.model_data import tour_from_successors
    from solvers._tsp_exact import nearest_neighbour
    from solvers.tsp_nearest_neighbour import nearest_tour

    pts = np.random.default_rng(11).uniform(0, 100, (14, 2))
    for p in (TourProblem(points=pts), TourProblem(points=pts, closed=False, start=3, end=9),
              TourProblem(points=pts, metric="manhattan", closed=False, start=5)):
        data = arc_data(p, max_nodes=100, model="test")
        start = tour_from_successors(data, nearest_neighbour(data))
        walk = nearest_tour(p)
        assert p.violations(walk) == []
        assert list(start) == list(walk)      # an open path: the same walk, closed through the dummy

"""Heuristic TSP solvers (two_opt, ga, routing, lkh): validity, never below a proven optimum,
OrderProblem flips, callable metrics, seeded reproducibility, time limits, refusals, crashes."""

import itertools
from pathlib import Path

import numpy as np
import pytest

from formulations.errors import Unsupported
from formulations.tsp import ItemOrder, OrderProblem, TourProblem
from formulations.tsp.fast import shortest_tour
from formulations.tsp.tsplib import read_tsplib
from solvers import SolveOptions, Status, get_solver, is_available, solvers_for
from solvers.options import InvalidOptions
from tests.conformance import check_conformance

HEURISTICS = solvers_for("tsp", exact=False)
DATA = Path(__file__).parent / "data" / "tsplib"


def _available(name):
    if not is_available("tsp", name):
        pytest.skip(f"backend of tsp/{name} not installed")


def _pts(n, seed=0):
    return np.random.default_rng(seed).random((n, 2)) * 100


def _optimum(problem):
    """Exact optimum for small instances (Held-Karp through shortest_tour, n <= 12)."""
    assert problem.n <= 12
    return shortest_tour(problem.dist_matrix(), problem.closed, problem.start, problem.end)[1]


CASES = {
    "closed": dict(closed=True),
    "closed_start": dict(closed=True, start=4),
    "open": dict(closed=False),
    "open_start": dict(closed=False, start=2),
    "open_end": dict(closed=False, end=5),
    "open_both": dict(closed=False, start=1, end=7),
}


@pytest.mark.parametrize("name", HEURISTICS)
@pytest.mark.parametrize("case", sorted(CASES))
def test_valid_and_never_below_optimum_small(name, case):
    _available(name)
    p = TourProblem(points=_pts(11, seed=len(case)), **CASES[case])
    res = check_conformance("tsp", name, p, time_limit_s=1.0, known_optimum=_optimum(p),
                            check_determinism=False)
    assert res.bound is None


@pytest.mark.parametrize("name", HEURISTICS)
@pytest.mark.parametrize("case", ["closed", "open", "open_start", "open_both"])
def test_valid_medium(name, case):
    _available(name)
    p = TourProblem(points=_pts(60, seed=3), metric="euc_2d", **CASES[case])
    # determinism has its own test (without a time limit deciding when to stop)
    res = check_conformance("tsp", name, p, time_limit_s=1.5, check_determinism=name == "two_opt")
    ident = p.objective(np.arange(p.n)) if not p.start and not p.end else np.inf
    assert res.objective <= ident


@pytest.mark.parametrize("name", HEURISTICS)
def test_callable_metric(name):
    _available(name)

    def gantry_time(a, b):  # a custom cost: slower y axis
        return max(abs(a[0] - b[0]), 2.0 * abs(a[1] - b[1]))

    p = TourProblem(points=_pts(40, seed=8), metric=gantry_time)
    res = get_solver("tsp", name).solve(p, SolveOptions(time_limit_s=1.5))
    assert res.status.has_solution and p.violations(res.solution) == []
    assert res.objective == pytest.approx(p.objective(res.solution))


@pytest.mark.parametrize("name", HEURISTICS)
def test_seeded_reproducible(name):
    _available(name)
    p = TourProblem(points=_pts(50, seed=11), closed=False)
    opts = SolveOptions(time_limit_s=20, seed=3,
                        backend={"ga": {"generations": 40}, "two_opt": {"kicks": 500},
                                 "routing": {"solution_limit": 200}, "lkh": {"runs": 1}}.get(name, {}))
    a = get_solver("tsp", name).solve(p, opts)
    b = get_solver("tsp", name).solve(p, opts)
    assert a.stop_reason != "time_limit"
    assert np.array_equal(a.solution, b.solution) and a.objective == b.objective


@pytest.mark.parametrize("name", HEURISTICS)
def test_time_limit_respected(name):
    _available(name)
    p = TourProblem(points=_pts(400, seed=2))
    res = get_solver("tsp", name).solve(p, SolveOptions(time_limit_s=0.5,
                                                        backend={"two_opt": {"kicks": 10**7}}.get(name, {})))
    assert res.wall_time_s < 0.5 + 1.5
    if res.status.has_solution:
        assert p.violations(res.solution) == []
    else:
        assert res.stop_reason == "time_limit"


# -- two_opt specifics -----------------------------------------------------------------------
@pytest.mark.parametrize("name,opt", [("eil51", 426), ("berlin52", 7542), ("kroB100", 22141)])
def test_two_opt_tsplib_gap(name, opt):
    p = read_tsplib(DATA / f"{name}.tsp")
    res = get_solver("tsp", "two_opt").solve(p, SolveOptions(time_limit_s=5))
    assert opt <= res.objective <= 1.03 * opt


def test_two_opt_large_open_path_is_linear_memory_and_good():
    rng = np.random.default_rng(4)
    p = TourProblem(points=rng.random((5000, 2)) * 1000, closed=False)
    res = get_solver("tsp", "two_opt").solve(p, SolveOptions(time_limit_s=3, backend={"kicks": 5000}))
    assert p.violations(res.solution) == []
    # a random uniform path of n points in a square of side s: about 0.7124 * s * sqrt(n)
    assert res.objective < 1.1 * 0.7124 * 1000 * np.sqrt(5000)


def _polylines(n, seed):
    """n short random segments (two-ended items), shuffled."""
    rng = np.random.default_rng(seed)
    starts = rng.random((n, 2)) * 100
    ends = starts + rng.normal(scale=5.0, size=(n, 2))
    return starts, ends


def _brute_order(p):
    best = np.inf
    for perm in itertools.permutations(range(p.n)):
        o = np.array(perm)
        for flips in itertools.product((False, True), repeat=p.n):
            r = np.array(flips)
            if np.any(r & ~p.reversible[o]):
                continue
            best = min(best, p.objective(ItemOrder(o, r)))
    return best


@pytest.mark.parametrize("n", [1, 3, 5])
def test_order_problem_optimal_when_tiny(n):
    s, e = _polylines(n, seed=n)
    p = OrderProblem(s, e, origin=np.zeros(2), finish=np.array([100.0, 0]))
    res = get_solver("tsp", "two_opt").solve(p, SolveOptions(time_limit_s=2))
    assert p.violations(res.solution) == []
    assert res.objective == pytest.approx(_brute_order(p))


@pytest.mark.parametrize("variant", ["free", "origin", "origin_finish", "some_fixed"])
def test_order_problem_flips_beat_identity(variant):
    s, e = _polylines(300, seed=7)
    kw = {}
    if variant != "free":
        kw["origin"] = np.array([0.0, 0.0])
    if variant == "origin_finish":
        kw["finish"] = np.array([50.0, 50.0])
    if variant == "some_fixed":
        kw["reversible"] = np.arange(300) % 3 != 0
    p = OrderProblem(s, e, **kw)
    res = get_solver("tsp", "two_opt").solve(p, SolveOptions(time_limit_s=3))
    assert res.status == Status.FEASIBLE and p.violations(res.solution) == []
    ident = p.objective(ItemOrder(np.arange(300), np.zeros(300, bool)))
    assert res.objective < 0.5 * ident
    if variant == "some_fixed":
        assert not np.any(res.solution.reversed & ~p.reversible[res.solution.order])
    else:
        assert res.solution.reversed.any()  # flips are used


def test_order_problem_conformance():
    s, e = _polylines(40, seed=9)
    for name in solvers_for("tsp", problem=OrderProblem(s, e)):
        if is_available("tsp", name):
            check_conformance("tsp", name, OrderProblem(s, e, origin=np.zeros(2)), time_limit_s=1.5)


@pytest.mark.parametrize("name", HEURISTICS)
def test_rejects_unknown_backend_option(name):
    with pytest.raises(InvalidOptions, match="kiks"):
        get_solver("tsp", name).solve(TourProblem(points=_pts(20)), SolveOptions(backend={"kiks": 3}))


# -- routing and lkh specifics ---------------------------------------------------------------
def test_routing_refuses_too_large_instance():
    from solvers.tsp_routing import MAX_ROUTING_NODES

    p = TourProblem(points=_pts(MAX_ROUTING_NODES + 1))
    with pytest.raises(Unsupported, match="limited to"):
        get_solver("tsp", "routing").solve(p, SolveOptions(time_limit_s=1))


def test_child_process_outcomes():
    import math
    import os
    import time

    from solvers._child import run_in_child

    assert run_in_child(math.hypot, (3.0, 4.0), 30).value == 5.0
    assert run_in_child(os.abort, (), 30).kind == "crash"
    err = run_in_child(math.sqrt, (-1.0,), 30)
    assert err.kind == "error" and "ValueError" in err.message
    slow = run_in_child(time.sleep, (30,), 0.5)
    assert slow.kind == "timeout" and slow.wall_s < 10


def test_lkh_native_crash_is_caught():
    _available("lkh")
    from solvers._child import run_in_child
    from solvers.tsp_lkh import lkh_solve

    # elkai's LKH dies on a FIXED_EDGES_SECTION (why tsp/lkh uses dummy costs instead)
    pts = _pts(20)
    rows = "\n".join(f"{i + 1} {x:.3f} {y:.3f}" for i, (x, y) in enumerate(pts))
    text = (f"TYPE : TSP\nDIMENSION : 20\nEDGE_WEIGHT_TYPE : EUC_2D\nNODE_COORD_SECTION\n{rows}\n"
            "FIXED_EDGES_SECTION\n1 2\n-1\nEOF\n")
    out = run_in_child(lkh_solve, ("PROBLEM_FILE = :stdin:\nRUNS = 1\nTRACE_LEVEL = 0\n", text), 30)
    assert out.kind in ("crash", "error")


def test_lkh_crash_becomes_error_result(monkeypatch):
    _available("lkh")
    import os

    import solvers.tsp_lkh as lkh_mod
    from solvers._child import run_in_child

    monkeypatch.setattr(lkh_mod, "run_in_child", lambda fn, args, timeout_s: run_in_child(os.abort, (), 30))
    res = get_solver("tsp", "lkh").solve(TourProblem(points=_pts(30)), SolveOptions(time_limit_s=5))
    assert res.status == Status.ERROR and "crash" in res.log and res.solution is None


def test_lkh_killed_at_deadline_is_no_solution(monkeypatch):
    _available("lkh")
    import time

    import solvers.tsp_lkh as lkh_mod
    from solvers._child import run_in_child

    monkeypatch.setattr(lkh_mod, "run_in_child",
                        lambda fn, args, timeout_s: run_in_child(time.sleep, (60,), timeout_s))
    res = get_solver("tsp", "lkh").solve(TourProblem(points=_pts(30)), SolveOptions(time_limit_s=1))
    assert res.status == Status.NO_SOLUTION and res.stop_reason == "time_limit"
    assert res.wall_time_s < 1 + 1.5


@pytest.mark.parametrize("name", HEURISTICS)
@pytest.mark.parametrize("closed", [True, False])
def test_explicit_asymmetric_matrix(name, closed):
    _available(name)
    rng = np.random.default_rng(12)
    M = rng.integers(1, 100, size=(25, 25)).astype(float)
    np.fill_diagonal(M, 0)
    p = TourProblem(matrix=M, closed=closed, start=None if closed else 3)
    res = get_solver("tsp", name).solve(p, SolveOptions(time_limit_s=1.5))
    assert res.status.has_solution and p.violations(res.solution) == []
    assert res.objective == p.objective(res.solution)


def test_two_opt_large_asymmetric_matrix_uses_kernel():
    rng = np.random.default_rng(13)
    pts = rng.random((200, 2)) * 100
    M = np.sqrt(((pts[:, None] - pts[None]) ** 2).sum(-1)) + rng.random((200, 200))
    p = TourProblem(matrix=M, closed=False)
    res = get_solver("tsp", "two_opt").solve(p, SolveOptions(time_limit_s=3))
    assert p.violations(res.solution) == []
    assert res.objective < 0.5 * p.objective(np.arange(200))


_KERNEL_CASES = [(m, 2) for m in ("euclidean", "manhattan", "chebyshev", "euc_2d", "ceil_2d", "att", "geo")] + [
    (m, 3) for m in ("euclidean", "manhattan", "chebyshev")]


@pytest.mark.parametrize("metric,dim", _KERNEL_CASES)
def test_two_opt_kernel_costs_match_the_problem(metric, dim):
    # the numba kernel recomputes every metric on the fly: it must agree with formulations
    from solvers import _tsp_graph as graph
    from solvers import _tsp_ls as ls

    pts = np.random.default_rng(21).random((40, dim)) * 60
    p = TourProblem(points=pts, metric=metric)
    m = graph.tour_model(p)
    t = ls.nearest_neighbour(m.first, m.neigh, m.partner, m.entry_ok, *m.args())
    assert m.cost(t) == pytest.approx(p.objective(graph.read_tour(p, m, t)), rel=1e-12)

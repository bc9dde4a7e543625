"""Packing: feasibility of every solver (hypothesis), conformance, golden instances, costs."""

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from formulations.errors import Unsupported
from formulations.pack import PackProblem, TourCost, TransitionTime, metric_matrix, tour_lower_bound
from formulations.tsp.fast import shortest_tour
from solvers import SolveOptions, Status, get_solver, solver_class, solvers_for
from tests.conformance import check_conformance

# Golden 1: three 10 x 10 squares, closed tour in L1. For three points the L1 tour is
# |x1-x2| + |x2-x3| + |x3-x1| + (same in y) = 2 (x span + y span). Sorting the centres by x,
# if the x span is below 20 one of the two neighbouring pairs is closer than 10 in x, so it
# must be 10 apart in y: x span + y span >= 20 in every case; an L shape reaches 20.
# Optimum 2 * 20 = 40 mm. The separation bound alone only gives 3 * 10 = 30.
THREE_SQUARES = PackProblem(np.full((3, 2), 10.0), bed_mm=(100, 100), cost="manhattan")
THREE_SQUARES_OPT = 40.0
# Golden 2: the same squares in L-infinity: every pair is >= 10 apart, so the tour is >= 30,
# and (0, 0), (10, 0), (5, 10) reach it. Optimum 30 mm.
THREE_SQUARES_INF = PackProblem(np.full((3, 2), 10.0), bed_mm=(100, 100), cost="chebyshev")
THREE_SQUARES_INF_OPT = 30.0
# Golden 3: 20 x 10 and 10 x 10: centres 15 apart in x or 10 in y; cheapest L1 is 10 (stacked
# in y); a closed tour over two points goes there and back: 20 mm.
TWO = PackProblem(np.array([[20.0, 10.0], [10.0, 10.0]]), bed_mm=(60, 60), margin_mm=3, cost="manhattan")
TWO_OPT = 20.0

SMALL = PackProblem(np.array([[30, 20], [20, 20], [40, 30], [25, 35]], float), bed_mm=(250, 210),
                    margin_mm=3, cost="chebyshev")


@pytest.mark.golden
@pytest.mark.parametrize("problem,opt", [(THREE_SQUARES, THREE_SQUARES_OPT),
                                         (THREE_SQUARES_INF, THREE_SQUARES_INF_OPT), (TWO, TWO_OPT)])
def test_cpsat_proves_golden(problem, opt):
    r = get_solver("pack", "cpsat").solve(problem, SolveOptions(time_limit_s=20))
    assert r.status == Status.OPTIMAL, r.summary()
    assert r.objective == pytest.approx(opt) and r.bound == pytest.approx(opt)
    assert problem.violations(r.solution) == []


@pytest.mark.parametrize("name", solvers_for("pack", problem=SMALL))
def test_conformance(name):
    check_conformance("pack", name, SMALL, time_limit_s=2.0)
    check_conformance("pack", name, THREE_SQUARES, time_limit_s=2.0, known_optimum=THREE_SQUARES_OPT,
                      check_determinism=False)


@st.composite
def rectangle_sets(draw):
    n = draw(st.integers(1, 7))
    sizes = draw(st.lists(st.tuples(st.floats(1, 90), st.floats(1, 90)), min_size=n, max_size=n))
    return np.array(sizes), draw(st.floats(0, 5))


@settings(max_examples=6, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(rectangle_sets())
@pytest.mark.parametrize("name", solvers_for("pack"))
def test_no_answer_overlaps_or_leaves_the_bed(name, data):
    sizes, margin = data
    p = PackProblem(sizes, bed_mm=(250, 210), margin_mm=margin, cost="chebyshev")
    if not solver_class("pack", name).accepts(p):     # a solver declared for fewer rectangles
        return
    r = get_solver("pack", name).solve(p, SolveOptions(time_limit_s=0.6, backend={}))
    if r.status.has_solution:
        assert p.violations(r.solution) == []
        c = np.asarray(r.solution)
        lo, hi = p.centre_bounds()
        assert np.all(c >= lo - 1e-6) and np.all(c <= hi + 1e-6)
        assert p.overlaps(c) == []
    else:
        # area at most 7 * 90 * 90 < 250 * 210 but a 90 mm part may still not pack; never crash
        assert r.status in (Status.NO_SOLUTION, Status.INFEASIBLE), r.log[-300:]


@pytest.mark.parametrize("name", solvers_for("pack"))
def test_infeasible_instance_returns_status(name):
    sizes = np.array([[300.0, 10.0], [10.0, 10.0]])
    p = PackProblem(sizes if solver_class("pack", name).accepts(PackProblem(sizes)) else sizes[:1],
                    bed_mm=(250, 210), cost="chebyshev")
    r = get_solver("pack", name).solve(p, SolveOptions(time_limit_s=1))
    assert r.status == Status.INFEASIBLE and "does not fit" in r.log


def test_cpsat_refuses_what_it_cannot_encode_and_heuristics_take_any_cost():
    for cost in ("euclidean", "time", lambda prob, xy: float(np.sum(xy))):
        p = PackProblem(SMALL.sizes, SMALL.bed_mm, SMALL.margin_mm, cost=cost)
        with pytest.raises(Unsupported, match="pack/cpsat cannot minimise"):
            get_solver("pack", "cpsat").solve(p, SolveOptions(time_limit_s=1))
    corner = PackProblem(SMALL.sizes, SMALL.bed_mm, 3, cost=lambda prob, xy: float(np.sum(xy)))
    for name in ("ga", "decomp"):
        r = get_solver("pack", name).solve(corner, SolveOptions(time_limit_s=1.5))
        assert r.status.has_solution and r.objective == pytest.approx(float(np.sum(r.solution)))


def test_transition_time_is_per_axis_trapezoid_max():
    tt = TransitionTime(v_max_mm_s=(150, 100), a_max_mm_s2=(1500, 1000))
    # x: 100 mm > v^2/a = 15 mm -> trapezoid 100/150 + 150/1500; y: 4 mm < 10 mm -> triangle
    assert float(tt([0, 0], [100, 4])) == pytest.approx(max(100 / 150 + 0.1, 2 * np.sqrt(4 / 1000)))
    assert float(tt([0, 0], [4, 100])) == pytest.approx(100 / 100 + 0.1)
    m = metric_matrix(tt, np.array([[0, 0], [100, 4], [4, 100]]))
    assert m.shape == (3, 3) and np.allclose(np.diag(m), 0) and np.allclose(m, m.T)
    assert np.all(tt.of_linf(np.array([5.0, 50.0])) <= [float(tt([0, 0], [5, 0])), float(tt([0, 0], [0, 50]))])


def test_tour_cost_and_lower_bound():
    rng = np.random.default_rng(3)
    for n in (5, 15):
        pts = rng.random((n, 2)) * 200
        tc = TourCost("euclidean")
        tour, length = tc.tour(pts)
        assert sorted(tour.tolist()) == list(range(n))
        assert tc(None, pts) == pytest.approx(length)
        D = metric_matrix("euclidean", pts)
        assert tour_lower_bound(D) <= shortest_tour(D)[1] + 1e-9
    p = PackProblem(np.full((15, 2), 20.0), bed_mm=(250, 210), cost="chebyshev")
    r = get_solver("pack", "cpsat").solve(p, SolveOptions(time_limit_s=2))
    assert r.status.has_solution and r.bound <= r.objective + 1e-9
    assert r.bound >= 15 * 20 - 1e-6   # the separation bound: 15 arcs of at least 20 mm

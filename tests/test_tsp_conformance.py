"""Every registered TSP solver against the common contract (tests/conformance.py), on small
TourProblem instances: closed, open, fixed start / end, a callable cost, and a TSPLIB instance
with a proven optimum. The solver list comes from the registry, filtered by what each solver
accepts, so heuristics join automatically when they are registered."""

from pathlib import Path

import numpy as np
import pytest

from formulations.tsp import TourProblem
from formulations.tsp.tsplib import read_tsplib
from solvers import SolveOptions, Status, get_solver, solvers_for
from tests.conformance import check_conformance

DATA = Path(__file__).parent / "data" / "tsplib"
_RNG = np.random.default_rng(20240611)
_PTS = _RNG.random((10, 2)) * 100
_PTS3 = _RNG.random((9, 3)) * 50


def _gantry(a, b):
    """Move time of independent axes plus a fixed tool change (a callable cost)."""
    return float(np.max(np.abs(a - b))) + 1.5


INSTANCES = {
    "closed": TourProblem(points=_PTS, name="closed10"),
    "closed_start": TourProblem(points=_PTS, start=4, name="closed10_start"),
    "open": TourProblem(points=_PTS, closed=False, name="open10"),
    "open_start": TourProblem(points=_PTS, closed=False, start=7, name="open10_start"),
    "open_end": TourProblem(points=_PTS, closed=False, end=3, name="open10_end"),
    "open_both": TourProblem(points=_PTS, closed=False, start=0, end=9, name="open10_both"),
    "chebyshev_3d": TourProblem(points=_PTS3, metric="chebyshev", name="cheb9"),
    "callable": TourProblem(points=_PTS[:8], metric=_gantry, closed=False, start=2, name="gantry8"),
    "tsplib_euc2d": TourProblem(points=np.array([[0, 0], [10, 0], [10, 7], [3, 9], [0, 6], [5, 4],
                                                 [8, 12], [1, 2]]), metric="euc_2d", name="euc8"),
}


def _cases():
    for key, problem in INSTANCES.items():
        for name in solvers_for("tsp", problem=problem):
            yield pytest.param(name, key, id=f"{name}-{key}")


@pytest.mark.parametrize("name, key", list(_cases()))
def test_conformance(name, key):
    problem = INSTANCES[key]
    res = check_conformance("tsp", name, problem, time_limit_s=3.0)
    assert res.status in (Status.OPTIMAL, Status.FEASIBLE)


_EIL51 = read_tsplib(DATA / "eil51.tsp")


@pytest.mark.parametrize("name", solvers_for("tsp", problem=_EIL51))
def test_never_better_than_the_proven_optimum(name):
    check_conformance("tsp", name, _EIL51, time_limit_s=4.0, known_optimum=426, check_determinism=False)


@pytest.mark.parametrize("name", solvers_for("tsp", problem=INSTANCES["closed"]))
def test_tiny_time_limit_is_honest(name):
    """A very short budget: an answer or an honest 'no solution', never a false proof."""
    p = TourProblem(points=np.random.default_rng(1).random((60, 2)) * 100, name="r60")
    res = get_solver("tsp", name).solve(p, SolveOptions(time_limit_s=0.2))
    assert res.wall_time_s < 0.2 + 1.5
    if res.status.has_solution:
        assert p.violations(res.solution) == []
    if res.status == Status.OPTIMAL:
        assert res.bound is not None and res.gap <= 1e-6
    if res.bound is not None and res.objective is not None:
        assert res.bound <= res.objective + 1e-9

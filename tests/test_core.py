"""SolveOptions, Result, the registry, the base solver contract and fallback chains."""

import math

import numpy as np
import pytest

from formulations.errors import Unsupported
from formulations.tsp import TourProblem
from solvers import (
    InvalidOptions,
    Raw,
    Result,
    SolveOptions,
    Solver,
    Status,
    UnknownSolver,
    get_solver,
    register,
    solve_with_chain,
    solvers_for,
)
from solvers import registry as reg


def test_options_typo_is_an_error():
    with pytest.raises(TypeError):
        SolveOptions(time_limt_s=3)
    with pytest.raises(TypeError, match="valid"):
        SolveOptions.from_dict({"sed": 1})


@pytest.mark.parametrize("bad", [dict(time_limit_s=-1), dict(time_limit_s=0),
                                 dict(time_limit_s=float("nan")), dict(threads=0),
                                 dict(rel_gap=1.5), dict(seed=1.5)])
def test_options_bad_values(bad):
    with pytest.raises(InvalidOptions):
        SolveOptions(**bad)


def test_result_gap():
    r = Result("tsp", "x", Status.FEASIBLE, objective=110.0, bound=100.0)
    assert math.isclose(r.gap, 10 / 110)
    assert Result("tsp", "x", Status.FEASIBLE, objective=5.0).gap is None
    assert Result("tsp", "x", Status.OPTIMAL, objective=0.0, bound=0.0).gap == 0.0
    d = r.to_dict()
    assert d["status"] == "feasible" and d["gap"] == pytest.approx(10 / 110)


@pytest.fixture
def dummy_stage():
    keys_before = set(reg._REGISTRY)
    reg._load_all()
    yield "dummy"
    for k in set(reg._REGISTRY) - keys_before:
        if k[0] == "dummy":
            del reg._REGISTRY[k]


def _tiny():
    return TourProblem(points=np.array([[0, 0], [1, 0], [1, 1], [0, 1]], float))


def test_registry_unknown_name_lists_known(dummy_stage):
    @register("dummy", "fine")
    class Fine(Solver):
        def _solve(self, problem, options, ctx):
            return Raw(Status.FEASIBLE, solution=np.arange(problem.n))

    with pytest.raises(UnknownSolver, match=r"known: \['fine'\]"):
        get_solver("dummy", "nope")
    with pytest.raises(UnknownSolver, match="unknown stage"):
        get_solver("no-such-stage", "x")
    with pytest.raises(ValueError, match="already registered"):
        @register("dummy", "fine")
        class Other(Solver):
            pass
    assert "fine" in solvers_for("dummy")


def test_base_recomputes_objective_and_catches_crashes(dummy_stage):
    @register("dummy", "liar")
    class Liar(Solver):
        def _solve(self, problem, options, ctx):
            return Raw(Status.OPTIMAL, solution=np.array([0, 2, 1, 3]))

    @register("dummy", "crash")
    class Crash(Solver):
        def _solve(self, problem, options, ctx):
            raise RuntimeError("backend exploded")

    @register("dummy", "invalid")
    class Invalid(Solver):
        def _solve(self, problem, options, ctx):
            return Raw(Status.FEASIBLE, solution=np.array([0, 0, 1, 3]))

    p = _tiny()
    r = get_solver("dummy", "liar").solve(p, SolveOptions(time_limit_s=1))
    assert r.objective == pytest.approx(2 + 2 * math.sqrt(2)) and r.bound == r.objective
    c = get_solver("dummy", "crash").solve(p)
    assert c.status == Status.ERROR and "backend exploded" in c.log
    i = get_solver("dummy", "invalid").solve(p)
    assert i.status == Status.NO_SOLUTION and i.objective is None and i.extra["violations"]


def test_wrong_problem_type_is_refused(dummy_stage):
    class Other:
        stage = "dummy"

    @register("dummy", "typed")
    class Typed(Solver):
        problems = (TourProblem,)

        def _solve(self, problem, options, ctx):
            return Raw(Status.NO_SOLUTION)

    with pytest.raises(Unsupported, match="accepts TourProblem"):
        get_solver("dummy", "typed").solve(Other())


def test_fallback_chain(dummy_stage):
    @register("dummy", "never")
    class Never(Solver):
        def _solve(self, problem, options, ctx):
            return Raw(Status.NO_SOLUTION, stop_reason="time_limit")

    @register("dummy", "always")
    class Always(Solver):
        def _solve(self, problem, options, ctx):
            return Raw(Status.FEASIBLE, solution=np.arange(problem.n))

    chosen, attempts = solve_with_chain("dummy", ["never", "always"], _tiny())
    assert chosen.solver == "always" and [a.solver for a in attempts] == ["never", "always"]
    with pytest.raises(UnknownSolver):
        solve_with_chain("dummy", ["never", "typo"], _tiny())


def test_a_solver_without_solve_cannot_be_built():
    class Incomplete(Solver):
        pass

    with pytest.raises(TypeError, match="abstract"):
        Incomplete()

"""What every solver declares is enforced by ``Solver.solve`` before any work, with one error
text for all: an unknown backend key (``InvalidOptions``) and a cost kind the solver does not
encode (``Unsupported``). The conformance run below is built from the declarations alone
(problem types, cost kinds, ``promises_solution``, backend availability): no solver is left out
by name."""

from __future__ import annotations

import re
import time

import numpy as np
import pytest
import trimesh

from formulations.errors import Unsupported
from formulations.flatten import FlattenProblem
from formulations.flatten import meshes as M
from formulations.orient import OrientProblem
from formulations.pack import PackProblem
from formulations.pack.sequential import ClearanceBox, SequentialPackProblem
from formulations.transition import TransitionProblem
from formulations.tsp import OrderProblem, TourProblem
from solvers import InvalidOptions, SolveOptions, describe_all, is_available, solver_class
from solvers.base import cost_kind
from tests.conformance import check_conformance

_RNG = np.random.default_rng(3)
_PTS = _RNG.uniform(0, 100, (9, 2))
_BOX = trimesh.creation.box((20, 12, 6))
_WAVE = M.wave(6, amplitude=0.15)
_SIZES = np.array([[30.0, 20.0], [20.0, 20.0], [15.0, 25.0]])

#: small instances of every stage, in several cost kinds (built-in names and callables)
SAMPLES = {
    "tsp": [TourProblem(points=_PTS, name="nine"),
            TourProblem(points=_PTS, metric="chebyshev", name="nine-linf"),
            TourProblem(matrix=np.round(np.hypot(*(_PTS[:, None] - _PTS[None]).transpose(2, 0, 1)), 3),
                        name="nine-matrix"),
            TourProblem(points=_PTS, metric=lambda a, b: float(np.abs(a - b).sum()), name="nine-callable"),
            OrderProblem(starts=_PTS[:5], ends=_PTS[4:], name="five-items")],
    "pack": [PackProblem(_SIZES, bed_mm=(150, 120), margin_mm=3, cost="chebyshev"),
             PackProblem(_SIZES, bed_mm=(150, 120), margin_mm=3, cost="euclidean"),
             PackProblem(_SIZES, bed_mm=(150, 120), margin_mm=3, cost=lambda p, xy: float(np.sum(xy))),
             PackProblem(_SIZES[:1], bed_mm=(150, 120), margin_mm=3, cost="chebyshev")],
    "orient": [OrientProblem(_BOX.vertices, _BOX.faces),
               OrientProblem(_BOX.vertices, _BOX.faces, "support"),
               OrientProblem(_BOX.vertices, _BOX.faces, objective_name=lambda p, up: float(-up[2]))],
    "flatten": [FlattenProblem(*_WAVE, name="wave6"),
                FlattenProblem(*_WAVE, cost=lambda p, uv: float(np.sum(uv * uv)), name="wave6-callable")],
    "sequential": [SequentialPackProblem(_SIZES, [30.0, 5.0, 30.0], (ClearanceBox("gantry", 20.0, y_min_mm=-20,
                                                                                   y_max_mm=20, spans_x=True),),
                                         bed_mm=(150, 120), edge_mm=2, cost=c) for c in ("manhattan", "euclidean")],
    "transition": [TransitionProblem([[0, 0, 0.2], [80, 40, 0.2]], (300, 300, 12, 120), (3000, 3000, 200, 1250))],
}
SOLVERS = [(r["stage"], r["name"]) for r in describe_all()]
IDS = [f"{s}-{n}" for s, n in SOLVERS]


def test_every_stage_has_samples_and_every_solver_accepts_one():
    assert {s for s, _ in SOLVERS} == set(SAMPLES)
    for stage, name in SOLVERS:
        cls = solver_class(stage, name)
        assert any(cls.accepts(p) and cls.supports_cost(cost_kind(p)) for p in SAMPLES[stage]), (stage, name)


@pytest.mark.parametrize("stage,name", SOLVERS, ids=IDS)
def test_unknown_backend_key_is_refused_before_any_work_with_one_text(stage, name):
    cls = solver_class(stage, name)
    problem = next(p for p in SAMPLES[stage] if cls.accepts(p) and cls.supports_cost(cost_kind(p)))
    t0 = time.perf_counter()
    with pytest.raises(InvalidOptions) as exc:
        cls().solve(problem, SolveOptions(time_limit_s=5, backend={"no_such_option_xyz": 1}))
    assert time.perf_counter() - t0 < 0.5
    assert re.match(rf"{stage}/{name}: unknown backend option\(s\) \['no_such_option_xyz'\]; valid: ", str(exc.value))


@pytest.mark.parametrize("stage,name", SOLVERS, ids=IDS)
def test_declared_backend_options_are_accepted(stage, name):
    cls = solver_class(stage, name)
    declared = {k: v for k, v in cls.backend_options.items() if v is not None}
    problem = next(p for p in SAMPLES[stage] if cls.accepts(p) and cls.supports_cost(cost_kind(p)))
    cls.check(problem, SolveOptions(backend=declared))        # raises if a declared key were refused


@pytest.mark.parametrize("stage,name", SOLVERS, ids=IDS)
def test_unsupported_cost_is_refused_before_any_work_with_one_text(stage, name):
    cls = solver_class(stage, name)
    for problem in SAMPLES[stage]:
        kind = cost_kind(problem)
        if not cls.accepts(problem) or cls.supports_cost(kind):
            continue
        t0 = time.perf_counter()
        with pytest.raises(Unsupported) as exc:
            cls().solve(problem, SolveOptions(time_limit_s=5))
        assert time.perf_counter() - t0 < 0.5
        assert str(exc.value).startswith(f"{stage}/{name} cannot minimise a {kind!r} cost; it encodes: ")


def test_the_exact_models_refuse_costs_they_cannot_encode():
    """The declarations say something: CP-SAT's pack model encodes L1/L-inf tours only, IPOPT the
    EBF energy only, and a transition is a duration."""
    assert not solver_class("pack", "cpsat").supports_cost("euclidean")
    assert not solver_class("pack", "cpsat").supports_cost("callable")
    assert not solver_class("flatten", "ipopt").supports_cost("callable")
    assert all(solver_class("transition", n).supports_costs == ("duration",)
               for s, n in SOLVERS if s == "transition")


def _conformance_cases():
    for stage, name in SOLVERS:
        cls = solver_class(stage, name)
        for k, p in enumerate(SAMPLES[stage]):
            if cls.accepts(p) and cls.supports_cost(cost_kind(p)) and cls.promises_solution(p):
                yield stage, name, k
                break


@pytest.mark.parametrize("stage,name,k", list(_conformance_cases()),
                         ids=[f"{s}-{n}" for s, n, _ in _conformance_cases()])
def test_conformance_from_declarations(stage, name, k):
    if not is_available(stage, name):
        pytest.skip(f"backend of {stage}/{name} not installed")
    check_conformance(stage, name, SAMPLES[stage][k], time_limit_s=3.0, slack_s=5.0)


def test_every_solver_gets_a_conformance_case():
    assert {(s, n) for s, n, _ in _conformance_cases()} == set(SOLVERS)


def test_one_cost_protocol_for_every_stage():
    # problem.cost is the cost itself (a name, a callable, the tsp stage's explicit matrix),
    # never a method to call with arguments; cost_kind() names it
    for stage, problems in SAMPLES.items():
        for p in problems:
            c, kind = p.cost, p.cost_kind()
            assert (kind == "callable") == callable(c), (stage, p.name, kind)
            if isinstance(c, str):
                assert kind == c, (stage, p.name)
    tour = SAMPLES["tsp"][0]
    assert tour.cost == "euclidean" and SAMPLES["tsp"][2].cost is SAMPLES["tsp"][2].matrix
    # the pairwise evaluation has its own name
    assert tour.pair_cost(0, 1) == pytest.approx(np.hypot(*(_PTS[0] - _PTS[1])))
    assert np.allclose(tour.pair_cost([0, 1], [1, 2]), [tour.pair_cost(0, 1), tour.pair_cost(1, 2)])

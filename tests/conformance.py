"""The conformance checks every registered solver of a stage must pass (the scikit-learn
``check_estimator`` idea). Stage test files parametrize over ``solvers_for(stage)`` and call
:func:`check_conformance` on their small instances."""

from __future__ import annotations

import copy
import pickle

import numpy as np

from solvers import SolveOptions, Status, get_solver


def _snapshot(problem):
    try:
        return pickle.dumps(problem)
    except Exception:  # callables (lambdas) do not pickle; compare a deep copy's arrays instead
        return copy.deepcopy({k: v for k, v in vars(problem).items() if not callable(v)})


def check_conformance(stage: str, name: str, problem, *, time_limit_s: float = 2.0,
                      known_optimum: float | None = None, rel_tol: float = 1e-9,
                      slack_s: float = 1.5, check_determinism: bool = True):
    """Run one solver on one instance and check the common contract; returns the Result."""
    solver = get_solver(stage, name)
    opts = SolveOptions(time_limit_s=time_limit_s, seed=0)
    before = _snapshot(problem)
    res = solver.solve(problem, opts)
    assert _snapshot(problem) == before, f"{name} changed the problem it was given"
    assert res.stage == stage and res.solver == name
    assert res.status.has_solution, f"{name}: {res.status} ({res.stop_reason}) {res.log[-500:]}"
    assert problem.violations(res.solution) == [], problem.violations(res.solution)
    assert res.objective == problem.objective(res.solution)
    assert res.wall_time_s <= time_limit_s + slack_s, f"{name} took {res.wall_time_s:.2f}s"
    if res.bound is not None:
        assert res.bound <= res.objective * (1 + rel_tol) + 1e-9, (res.bound, res.objective)
    if res.status == Status.OPTIMAL:
        assert res.bound is not None
        assert res.gap is not None and res.gap <= max(opts.rel_gap, 1e-6) + 1e-9
    if known_optimum is not None:
        assert res.objective >= known_optimum * (1 - rel_tol) - 1e-9, \
            f"{name} reports {res.objective} below the proven optimum {known_optimum}"
        if res.bound is not None:
            assert res.bound <= known_optimum * (1 + rel_tol) + 1e-9
    for t, v in res.history:
        assert 0 <= t <= res.wall_time_s + 1e-6 and np.isfinite(v)
    if check_determinism and getattr(solver, "deterministic", True):
        again = get_solver(stage, name).solve(problem, opts)
        if res.stop_reason != "time_limit" and again.stop_reason != "time_limit":
            tol = getattr(solver, "reproducible_rel", 0.0) * abs(res.objective)
            assert abs(again.objective - res.objective) <= tol, \
                f"{name}: same seed, different answer ({res.objective!r} then {again.objective!r})"
    return res

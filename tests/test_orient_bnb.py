"""orient/bnb: the certified branch and bound over spherical triangles, and its cap bounds."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from formulations.errors import Unsupported
from formulations.orient.bounds import cap_geometry, objective_lower_bound
from formulations.orient.problem import OrientProblem, fibonacci_sphere, unit
from hybridfab.benchmarks.study.gen_orient import primitive
from solvers import SolveOptions, get_solver

OBJS = ("support", "thesis", "contact", "height")


def _problem(shape: str, objective: str, seed: int = 0) -> OrientProblem:
    return primitive(seed, shape=shape, size_mm=30.0, objective=objective).problem


PROBLEMS = {(s, o): _problem(s, o) for s in ("box", "cone") for o in OBJS}


def _in_cap(c, r, n, rng) -> np.ndarray:
    """n directions within angle r of c (uniform in angle and azimuth)."""
    c = unit(c)
    a = np.cross(c, [1.0, 0, 0] if abs(c[0]) < 0.9 else [0, 1.0, 0])
    a = unit(a)
    b = np.cross(c, a)
    th = rng.uniform(0, r, n)
    ph = rng.uniform(0, 2 * np.pi, n)
    return unit(np.cos(th)[:, None] * c + np.sin(th)[:, None] * (np.cos(ph)[:, None] * a + np.sin(ph)[:, None] * b))


@settings(max_examples=40, deadline=None)
@given(key=st.sampled_from(sorted(PROBLEMS)), seed=st.integers(0, 10_000),
       r=st.floats(1e-3, 0.8))
def test_cap_bound_never_exceeds_the_objective_inside_the_cap(key, seed, r):
    p = PROBLEMS[key]
    rng = np.random.default_rng(seed)
    # centres near the face-down poses too, where the steps of the terms are
    c = unit(rng.normal(size=3)) if seed % 2 else unit(p.candidates[seed % len(p.candidates)] + 0.3 * r * rng.normal(size=3))
    lb = objective_lower_bound(p, c[None], np.array([r]), cap_geometry(p))[0]
    pts = np.vstack([c, _in_cap(c, r, 150, rng)])
    vals = p.evaluate_many(pts)
    assert lb <= vals.min() + 1e-9 * max(1.0, abs(vals.min())), (key, lb, vals.min())


def test_cap_bound_is_tight_for_a_tiny_cap():
    p = PROBLEMS[("box", "support")]
    u = unit(np.array([0.3, -0.2, 0.9]))
    lb = objective_lower_bound(p, u[None], np.array([1e-7]))[0]
    assert lb == pytest.approx(p.objective(u), rel=1e-4)


@pytest.mark.parametrize("shape,objective", [("box", "support"), ("box", "contact"), ("cone", "support"),
                                             ("cone", "thesis"), ("cylinder", "support"), ("box", "height")])
def test_bnb_bound_below_dense_sampling_and_answer_within_tolerance(shape, objective):
    p = _problem(shape, objective, seed=1)
    res = get_solver("orient", "bnb").solve(p, SolveOptions(time_limit_s=60, rel_gap=1e-3))
    assert res.status.value == "optimal", (res.stop_reason, res.log)
    fib = float(p.evaluate_many(fibonacci_sphere(2000)).min())
    tol = res.extra["rel_tol"] * max(abs(res.objective), 1e-6 * p.total_area_mm2 * p.size_mm)
    assert res.bound <= fib + 1e-9 * max(1.0, abs(fib))
    assert res.objective - res.bound <= tol + 1e-12
    assert res.objective <= fib + tol                 # within the tolerance of the global optimum
    assert res.objective == pytest.approx(p.objective(res.solution))


def test_bnb_without_rel_gap_stops_at_its_tolerance_and_is_not_called_optimal():
    p = _problem("cylinder", "support", seed=1)
    res = get_solver("orient", "bnb").solve(p, SolveOptions(time_limit_s=60))
    assert res.bound <= res.objective
    if res.gap > 1e-6:
        assert res.status.value == "feasible" and res.stop_reason == "tolerance"
    assert res.gap <= 1e-3


def test_bnb_work_limit_returns_a_valid_bound():
    p = _problem("cylinder", "height", seed=2)
    res = get_solver("orient", "bnb").solve(p, SolveOptions(time_limit_s=60, work_limit=200))
    assert res.stop_reason == "work_limit" and res.status.value == "feasible"
    assert res.bound <= float(p.evaluate_many(fibonacci_sphere(2000)).min()) and res.bound <= res.objective


class _Shifted(OrientProblem):
    """An objective changed without its bound (the derived bound is now above it)."""

    def evaluate_many(self, ups):
        return super().evaluate_many(ups) - 1e6


def test_a_bound_above_the_objective_is_an_error_not_a_certificate():
    base = PROBLEMS[("box", "support")]
    p = _Shifted(base.vertices, base.faces, "support")
    res = get_solver("orient", "bnb").solve(p, SolveOptions(time_limit_s=20))
    assert res.status.value == "error" and "changed without its bound" in res.log


def test_callable_costs_are_refused():
    base = PROBLEMS[("box", "support")]
    p = OrientProblem(base.vertices, base.faces, lambda prob, u: float(u[2]))
    with pytest.raises(Unsupported, match="callable"):
        get_solver("orient", "bnb").solve(p, SolveOptions(time_limit_s=5))


@pytest.mark.parametrize("objective", ["robust", "support_area"])
def test_objectives_without_a_derived_bound_are_refused(objective):
    base = PROBLEMS[("box", "support")]
    with pytest.raises(Unsupported, match=objective):
        get_solver("orient", "bnb").solve(OrientProblem(base.vertices, base.faces, objective),
                                          SolveOptions(time_limit_s=5))

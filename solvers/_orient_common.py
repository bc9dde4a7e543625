"""Shared pieces of the orient solvers: the sphere parametrisation and a local refinement."""

from __future__ import annotations

import numpy as np

from formulations.orient.problem import unit


def to_angles(u) -> np.ndarray:
    """Unit vector -> (polar, azimuth) radians."""
    u = unit(u)
    return np.array([np.arccos(np.clip(u[2], -1, 1)), np.arctan2(u[1], u[0])])


def from_angles(a) -> np.ndarray:
    t, p = a
    return np.array([np.sin(t) * np.cos(p), np.sin(t) * np.sin(p), np.cos(t)])


def refine(problem, u0, ctx, *, max_evals: int = 120, step_rad: float = 0.08):
    """Nelder-Mead (scipy) on the sphere from ``u0``; returns (u, value, evaluations). The value
    is the problem's screening objective (:meth:`OrientProblem.screen_many`): the objective
    itself unless that is too slow to search with."""
    from scipy.optimize import minimize

    a0 = to_angles(u0)
    count = [0]

    def f(a):
        count[0] += 1
        if ctx.expired():
            return np.inf
        return float(problem.screen_many(from_angles(a)[None])[0])

    simplex = np.array([a0, a0 + [step_rad, 0.0], a0 + [0.0, step_rad]])
    res = minimize(f, a0, method="Nelder-Mead",
                   options={"maxfev": max_evals, "initial_simplex": simplex,
                            "xatol": 1e-4, "fatol": 1e-9})
    u = from_angles(res.x)
    return u, float(problem.screen_many(u[None])[0]), count[0]

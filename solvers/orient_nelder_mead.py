"""Orientation by multistart Nelder-Mead on the sphere (``orient/nelder_mead``).

A continuous search only: it starts from the file's pose and from ``starts - 1`` directions
spread over the sphere (Fibonacci points), and runs scipy's Nelder-Mead from each, the start
of the lowest (screening) objective first. It does not look at the mesh's faces, so with the robust
objective (whose contact requirement is a step) it can miss exact face-down poses that the
``sampled`` solver finds; it is here as the continuous baseline to compare against.
"""

from __future__ import annotations

import numpy as np

from formulations.orient.problem import OrientProblem, fibonacci_sphere, unit
from solvers._orient_common import refine
from solvers.base import Raw, Solver
from solvers.registry import register
from solvers.result import Status, StopReason


@register("orient", "nelder_mead")
class NelderMeadOrient(Solver):
    """multistart Nelder-Mead over the sphere of up directions"""

    exact = False
    problems = (OrientProblem,)
    supports_costs = ("callable",)
    requires = ("scipy",)
    backend_options = {"starts": 14, "max_evals": 150}
    deterministic = True
    work_unit = "objective evaluations"

    def _solve(self, problem: OrientProblem, options, ctx) -> Raw:
        n_starts = int(options.backend.get("starts", 14))
        max_evals = int(options.backend.get("max_evals", 150))
        starts = np.vstack([[0.0, 0.0, 1.0], fibonacci_sphere(n_starts - 1)])
        # the most promising starts first: a run cut short by the time limit has refined them
        starts = starts[np.argsort(problem.screen_many(starts), kind="stable")]
        best_u, best_v = None, np.inf
        evals = len(starts)
        refined = []
        stop = StopReason.CONVERGED
        i = 0
        budget = options.work()
        while i < len(starts):
            if budget is not None and evals >= budget:
                stop = StopReason.WORK_LIMIT
                break
            if ctx.expired():
                stop = StopReason.TIME_LIMIT
                break
            cap = max_evals if budget is None else max(1, min(max_evals, budget - evals))
            u, v, ne = refine(problem, starts[i], ctx, max_evals=cap, step_rad=0.3)
            evals += ne
            refined.append(unit(u))
            if v < best_v - 1e-9 * max(1.0, abs(best_v)) or best_u is None:
                best_u, best_v = unit(u), v
                if not problem.expensive:
                    ctx.improve(v)
            i += 1
        if best_u is None:
            best_u = np.array([0.0, 0.0, 1.0])
        elif problem.expensive:   # the refinements ran on the screening objective: rank them
            vals = problem.evaluate_many(np.array(refined))
            best_u = refined[int(np.argmin(vals))]
            ctx.improve(float(vals.min()))
        return Raw(Status.FEASIBLE, solution=np.asarray(best_u, float), stop_reason=stop,
                   extra={"evaluations": evals, "starts": i})

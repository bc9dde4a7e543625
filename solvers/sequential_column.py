"""The one-by-one pack heuristic (``sequential/column``): shortest parts first, each placed on a
grid (``step_mm``: 1 mm, coarser on beds over 300 mm) where every part printed before it is
clear of the head boxes (bottom-left, which stacks the tall parts along Y, or nearest to the
previous part), or all in a column along Y; the cheapest feasible one. No bound: a heuristic."""

from __future__ import annotations

from formulations.pack.sequential import SequentialPackProblem
from solvers._sequential_common import best_greedy
from solvers.base import Raw, Solver
from solvers.registry import register
from solvers.result import Status


@register("sequential", "column")
class ColumnSequential(Solver):
    """Greedy: shortest first, bottom-left / nearest on a grid, or a column along Y"""

    exact = False
    problems = (SequentialPackProblem,)
    supports_costs = ("manhattan", "chebyshev", "euclidean")
    backend_options = {"step_mm": None}   # grid step; None: 1 mm, coarser on beds over 300 mm

    def _solve(self, problem: SequentialPackProblem, options, ctx) -> Raw:
        step = self.backend(options)["step_mm"]
        step = max(1.0, max(problem.bed_mm) / 300) if step is None else float(step)
        if not step > 0:
            from solvers.options import InvalidOptions

            raise InvalidOptions(f"sequential/column: step_mm must be positive, got {step}")
        sol = best_greedy(problem, step)
        if sol is None:
            return Raw(Status.NO_SOLUTION, stop_reason="converged",
                       log="no greedy placement (shortest first, bottom-left, nearest or a Y column) "
                           "keeps every earlier part clear of the head boxes")
        ctx.improve(problem.objective(sol))
        return Raw(Status.FEASIBLE, solution=sol, stop_reason="converged")

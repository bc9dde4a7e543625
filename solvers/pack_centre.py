"""``pack/centre``: one rectangle, placed at the centre of the bed.

A plate of one part has no tour to optimise: a closed tour over one centre has length 0 in
every metric, so the centre is optimal (status ``optimal``, bound 0) for any tour cost. It does
not encode a custom cost (a callable), and it places a single rectangle only; both are refused
before any work, so a chain such as ``["centre", "ga"]`` falls through to the next solver.
"""

from __future__ import annotations

import numpy as np

from formulations.errors import Unsupported
from formulations.pack import PackProblem
from solvers.base import Raw, Solver
from solvers.registry import register
from solvers.result import Status, StopReason

_TOUR_METRICS = ("euclidean", "manhattan", "chebyshev", "time")


@register("pack", "centre")
class CentrePack(Solver):
    """one rectangle at the bed centre (optimal for a tour cost: a one-point tour costs 0)"""

    exact = True
    problems = (PackProblem,)
    supports_costs = _TOUR_METRICS + tuple(f"{m} path" for m in _TOUR_METRICS)
    requires = ()
    backend_options = {}
    deterministic = True

    @classmethod
    def promises_solution(cls, problem) -> bool:
        return isinstance(problem, PackProblem) and problem.n == 1 and not problem.obviously_infeasible()

    @classmethod
    def accepts(cls, problem) -> bool:
        return isinstance(problem, PackProblem) and problem.n == 1

    @classmethod
    def check(cls, problem, options) -> None:
        if isinstance(problem, PackProblem) and problem.n != 1:
            cls.check_backend(options.backend)      # the same refusals first, in the same order
            cls.check_cost(problem)
            raise Unsupported(f"pack/centre places a single rectangle, got {problem.n}")
        super().check(problem, options)

    def _solve(self, problem: PackProblem, options, ctx) -> Raw:
        why = problem.obviously_infeasible()
        if why:
            return Raw(Status.INFEASIBLE, stop_reason=StopReason.PROVEN, log=why)
        c = np.asarray(problem.bed_mm, dtype=float) / 2
        return Raw(Status.OPTIMAL, solution=c.reshape(1, 2), bound=0.0, stop_reason=StopReason.PROVEN)

"""``transition/socp``: the convex time-optimal parametrisation (cvxpy SOCP, Clarabel).

Same rounded pieces and grid as ``toppra`` (:func:`formulations.transition.rounded_pieces`), so
it is an exact cross-check of TOPPRA on the same discretised problem. ``options.backend``: the
grid options of ``toppra`` plus ``solver`` (a cvxpy solver name, default ``CLARABEL``).
"""

from __future__ import annotations

import numpy as np

from formulations.transition import TransitionProblem, rounded_pieces
from formulations.transition.timed import grid_block
from solvers._transition_common import with_retract
from solvers.base import Raw, Solver
from solvers.registry import register
from solvers.result import Status, StopReason
from solvers.status_maps import cvxpy_status
from solvers.transition_toppra import GRID_DEFAULTS, GRID_OPTIONS, grid_options


@register("transition", "socp")
class SocpTransition(Solver):
    """convex time-optimal path parametrisation (cvxpy SOCP) on the rounded path"""

    exact = True
    problems = (TransitionProblem,)
    supports_costs = ("duration",)
    requires = ("cvxpy",)
    backend_options = {**GRID_DEFAULTS, "solver": "CLARABEL"}
    deterministic = True
    # Clarabel's answer moves within its tolerance from one process to the next (measured: the
    # first solve in a pytest process lands 2e-7 away in about 1 run of 5)
    reproducible_rel = 1e-6
    # convex, so its optimum on the rounded path and grid bounds every answer on that same path
    # and grid (toppra's), to the interior-point tolerance; other paths can be faster
    bound_kind = "same-path"
    same_path_options = GRID_OPTIONS
    #: relative allowance for Clarabel's tolerance (measured: 1.5e-6 below the proven optimum of
    #: a sharp polyline), taken off the reported bound
    BOUND_SLACK = 1e-5

    def _solve(self, problem: TransitionProblem, options, ctx) -> Raw:
        import cvxpy as cp

        from formulations.transition.socp import build_socp

        pieces = rounded_pieces(problem, **grid_options(options.backend, "socp", ("solver",)))
        prob, var = build_socp(problem, pieces)
        name = options.backend.get("solver", "CLARABEL")
        if name not in cp.installed_solvers():
            from solvers.options import InvalidOptions

            raise InvalidOptions(f"socp: cvxpy solver {name!r} is not installed; "
                                 f"installed: {cp.installed_solvers()}")
        kwargs = {"time_limit": max(ctx.time_left(), 0.1)} if name == "CLARABEL" else {}
        prob.solve(solver=name, verbose=False, **kwargs)
        status = cvxpy_status(prob.status)
        if not status.has_solution:
            return Raw(status, stop_reason=StopReason.PROVEN if status == Status.INFEASIBLE
                       else StopReason.ERROR, log=f"cvxpy status {prob.status}")
        blocks = []
        for piece, b in zip(pieces, var.b):
            sd = var.speed_scale * np.sqrt(np.maximum(np.asarray(b.value, dtype=float), 0.0))
            sd[0] = sd[-1] = 0.0
            blocks.append(grid_block(piece.path, piece.grid, sd, 0.0))
        sol = with_retract(problem, blocks)
        ctx.improve(sol.duration_s)
        exact = problem.deviation_mm == 0 and status == Status.OPTIMAL
        # optimal (sharp polyline): the proof is the bound; on a rounded path, the same-path bound
        bound = sol.duration_s * (1 - self.BOUND_SLACK) if status == Status.OPTIMAL and not exact else None
        return Raw(Status.OPTIMAL if exact else Status.FEASIBLE, sol, bound=bound,
                   stop_reason=StopReason.PROVEN if exact else StopReason.CONVERGED,
                   extra={"cvxpy_status": prob.status, "socp_value_s": float(prob.value) / var.speed_scale,
                          "solver_time_s": getattr(prob.solver_stats, "solve_time", None)})

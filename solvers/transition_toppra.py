"""``transition/toppra``: TOPPRA (seidel) on the line/arc path with corner deviation δ.

The polyline's corners become arcs of deviation at most ``problem.deviation_mm`` (corners that
cannot be rounded -- all of them when δ = 0 -- split the path into pieces that start and end at
rest); each piece is parametrised on a grid graded towards the line/arc joints. With δ = 0 every
piece is one straight segment whose trapezoid switch points are gridpoints, so the result is the
exact sharp-corner optimum (``stop``). ``options.backend``: ``h0_mm``, ``ratio``, ``h_max_mm``,
``arc_step_deg`` (grid), see :func:`formulations.transition.rounded_pieces`.
"""

from __future__ import annotations

import numpy as np

from formulations.transition import TransitionProblem, rounded_pieces
from formulations.transition.timed import grid_block
from solvers._transition_common import with_retract
from solvers.base import Raw, Solver
from solvers.registry import register
from solvers.result import Status, StopReason
from solvers.status_maps import toppra_status

GRID_OPTIONS = ("h0_mm", "ratio", "h_max_mm", "arc_step_deg")
#: the graded grid's defaults (those of :func:`formulations.transition.rounded.rounded_pieces`)
GRID_DEFAULTS = {"h0_mm": 0.005, "ratio": 1.4, "h_max_mm": 2.0, "arc_step_deg": 2.5}


def grid_options(backend: dict, solver: str = "", more: tuple = ()) -> dict:
    """The graded-grid keys of ``backend`` (the keys are checked by ``Solver.solve``)."""
    return {k: backend[k] for k in GRID_OPTIONS if k in backend}


@register("transition", "toppra")
class ToppraTransition(Solver):
    """TOPPRA on the rounded line/arc path (graded grid, seidel)"""

    exact = True
    problems = (TransitionProblem,)
    supports_costs = ("duration",)
    requires = ("toppra",)
    backend_options = GRID_DEFAULTS
    same_path_as = ("socp",)          # the SOCP's optimum on the same rounded path and grid
    same_path_options = GRID_OPTIONS
    deterministic = True

    def _solve(self, problem: TransitionProblem, options, ctx) -> Raw:
        from formulations.transition.toppra_model import build_toppra

        pieces = rounded_pieces(problem, **grid_options(options.backend, "toppra"))
        blocks, n_grid = [], 0
        for i, piece in enumerate(pieces):
            if ctx.expired():
                return Raw(Status.NO_SOLUTION, stop_reason=StopReason.TIME_LIMIT,
                           log=f"time limit after {i} of {len(pieces)} pieces")
            instance = build_toppra(problem, piece)
            instance.compute_parameterization(0.0, 0.0)
            data = instance.problem_data
            status = toppra_status(data.return_code)
            if status != Status.OPTIMAL:
                return Raw(status, stop_reason=StopReason.ERROR if status == Status.ERROR
                           else StopReason.PROVEN, log=f"piece {i}: {data.return_code}")
            sd = np.asarray(data.sd_vec, dtype=float).reshape(-1)
            sd[0] = sd[-1] = 0.0   # rest at both ends (TOPPRA returns ~1e-9 noise there)
            blocks.append(grid_block(piece.path, piece.grid, sd, 0.0))
            n_grid += piece.grid.size
        sol = with_retract(problem, blocks)
        ctx.improve(sol.duration_s)
        # optimal (proven) only for a sharp polyline, where every piece is a straight segment
        # solved exactly; on a rounded path it is optimal for that path and grid, not a bound
        # over every path within δ
        exact = problem.deviation_mm == 0
        return Raw(Status.OPTIMAL if exact else Status.FEASIBLE, sol,
                   stop_reason=StopReason.PROVEN if exact else StopReason.CONVERGED,
                   extra={"pieces": len(pieces), "gridpoints": n_grid,
                          "arcs": int(sum(int(np.sum(p.path.kind == 1)) for p in pieces))})

"""``flatten/lscm``: least-squares conformal map (Lévy et al. 2002), rescaled to the true area.

A sparse linear least-squares problem (the Cauchy–Riemann residual of each triangle, weighted
by its area) with two far-apart boundary vertices pinned; solved once through the normal
equations. Conformal maps keep angles but not size, so the map is rescaled to the 3D area
(the stage works in millimetres). Fast, a good initialiser; not flip-free in general.
"""

from __future__ import annotations

from formulations.flatten import FlattenProblem
from solvers._flatten_common import answer, lscm_uv
from solvers.base import Solver
from solvers.registry import register
from solvers.result import StopReason


@register("flatten", "lscm")
class LscmFlatten(Solver):
    """Least-squares conformal map (sparse linear solve, two pins), rescaled to the true area."""

    exact = False
    problems = (FlattenProblem,)
    supports_costs = ("callable",)   # the map ignores the cost; the objective is recomputed
    requires = ("scipy",)
    backend_options = {}
    bound_kind = "proven"   # the angle-defect bound of the EBF energy (formulations.flatten.bounds)
    deterministic = True

    def _solve(self, problem: FlattenProblem, options, ctx):
        uv = lscm_uv(problem)
        ctx.improve(problem.objective(uv))
        return answer(problem, uv, StopReason.CONVERGED, extra={"method": "lscm"})

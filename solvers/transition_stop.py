"""``transition/stop``: a rest-to-rest trapezoid per straight segment, zero speed at corners.

The exact time optimum for the sharp-cornered polyline (nothing is faster without leaving it); for many
transitions at once use :func:`formulations.transition.stop_time_batch` (vectorised).
"""

from __future__ import annotations

from formulations.transition import TransitionProblem, segment_limits
from formulations.transition.path import dedupe
from formulations.transition.timed import line_block
from solvers._transition_common import with_retract
from solvers.base import Raw, Solver
from solvers.registry import register
from solvers.result import Status, StopReason


@register("transition", "stop")
class StopTransition(Solver):
    """rest-to-rest trapezoid per straight segment (exact for a sharp polyline)"""

    exact = True
    problems = (TransitionProblem,)
    supports_costs = ("duration",)
    requires = ()
    backend_options = {}
    deterministic = True

    def _solve(self, problem: TransitionProblem, options, ctx) -> Raw:
        w = dedupe(problem.waypoints)
        L, v, a = segment_limits(w[1:] - w[:-1], problem.vmax_mm_s[:3], problem.amax_mm_s2[:3],
                                 problem.path_vmax_mm_s, problem.path_amax_mm_s2)
        blocks = [line_block(w[i], w[i + 1], 0.0, float(v[i]), float(a[i])) for i in range(len(L))]
        sol = with_retract(problem, blocks)
        ctx.improve(sol.duration_s)
        # optimal only when the problem allows no rounding: then every corner must be a stop
        status = Status.OPTIMAL if problem.deviation_mm == 0 else Status.FEASIBLE
        return Raw(status, sol, stop_reason=StopReason.PROVEN if status == Status.OPTIMAL
                   else StopReason.CONVERGED, extra={"segments": int(len(L))})

"""Alternating place / tour decomposition for packing (``pack/decomp``), for 10-20 parts.

1. start: the cheapest bottom-left placement over a few orders (largest first, random orders);
2. tour: the shortest tour over the placed centres (exact Held-Karp up to 12 parts, the fast
   heuristic beyond), in the problem's own metric;
3. re-place with that tour fixed: CP-SAT with intervals and NoOverlap2D minimising the tour's
   length in manhattan or chebyshev (no circuit variables, so it scales); metrics CP-SAT cannot
   encode use chebyshev as a surrogate for the move and ``problem.objective`` decides;
4. keep the new placement if the problem's objective improved; repeat 2-3 until no gain
   (then restart from another bottom-left order, keeping the best) or the time runs out.

A heuristic (no bound): each step is exact for its sub-problem (within its time slice) but the
alternation is a local search.
"""

from __future__ import annotations

import numpy as np

from formulations.pack.costs import TourCost
from formulations.pack.cpsat import build_pack_cpsat
from formulations.pack.problem import PackProblem
from solvers._pack_common import greedy_start
from solvers.base import Raw, Solver
from solvers.registry import register
from solvers.result import Status, StopReason


def _surrogate(problem: PackProblem) -> str:
    cost = problem.cost_fn
    if isinstance(cost, TourCost) and cost.metric in ("manhattan", "chebyshev"):
        return cost.metric
    return "chebyshev"


def _tour(problem: PackProblem, centres) -> np.ndarray:
    cost = problem.cost_fn
    tc = cost if isinstance(cost, TourCost) else TourCost(_surrogate(problem))
    return np.asarray(tc.tour(centres)[0])


@register("pack", "decomp")
class DecompPack(Solver):
    """alternating decomposition: bottom-left start, exact tour, CP-SAT re-placement, repeat"""

    exact = False
    problems = (PackProblem,)
    supports_costs = ("callable",)
    requires = ("ortools",)
    backend_options = {"grid_mm": 1.0, "rounds": 50}
    deterministic = True

    def _solve(self, problem: PackProblem, options, ctx) -> Raw:
        from ortools.sat.python import cp_model

        grid = float(options.backend.get("grid_mm", 1.0))
        max_rounds = int(options.backend.get("rounds", 50))
        why = problem.obviously_infeasible()
        if why:
            return Raw(Status.INFEASIBLE, stop_reason=StopReason.PROVEN, log=why)
        cur = greedy_start(problem, ctx.rng)
        if cur is None:
            return Raw(Status.NO_SOLUTION, stop_reason=StopReason.CONVERGED,
                       log="no bottom-left placement fits; try cpsat or ga")
        cur_v = problem.objective(cur)
        ctx.improve(cur_v)
        metric = _surrogate(problem)
        best, best_v = cur, cur_v
        rounds, restarts, slice_s = 0, 0, 1.0
        stop = StopReason.CONVERGED
        while rounds < max_rounds and problem.n >= 3:
            if ctx.time_left() < 0.05:
                stop = StopReason.TIME_LIMIT
                break
            tour = _tour(problem, cur)
            pm = build_pack_cpsat(problem, grid, hint=cur, fixed_tour=tour, metric=metric)
            if not pm.fits:
                break
            s = cp_model.CpSolver()
            s.parameters.max_time_in_seconds = max(0.05, min(ctx.time_left() - 0.05, slice_s))
            s.parameters.num_workers = max(1, options.threads)
            s.parameters.random_seed = options.seed
            code = s.Solve(pm.model)
            rounds += 1
            improved = False
            if code in (cp_model.OPTIMAL, cp_model.FEASIBLE):
                new = pm.centres(s)
                v = problem.objective(new) if not problem.violations(new) else np.inf
                if v < cur_v - 1e-9 * max(1.0, abs(cur_v)):
                    cur, cur_v, improved = new, v, True
                    if v < best_v:
                        best, best_v = new, v
                        ctx.improve(v)
            if improved:
                continue
            if code != cp_model.OPTIMAL:
                slice_s *= 2          # the re-placement was cut short: give it more time
                continue
            # a local optimum of the alternation: restart from another bottom-left order
            restarts += 1
            nxt = greedy_start(problem, ctx.rng, tries=1, fixed_orders=False)
            if nxt is None or ctx.time_left() < 0.5:
                break
            cur, cur_v, slice_s = nxt, problem.objective(nxt), 1.0
        if rounds >= max_rounds:
            stop = StopReason.ITERATIONS
        cur = best
        return Raw(Status.FEASIBLE, solution=cur, stop_reason=stop, extra={"rounds": rounds, "restarts": restarts})

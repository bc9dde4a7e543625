"""The thesis' genetic algorithm for packing (``pack/ga``, thesis §3.5, eq. 3-6, 3-7).

Chromosome: the centre coordinates of every rectangle, ``(n, 2)``. Fitness: ``1 / (1 + cost +
lambda * penalty)`` where cost is the problem's objective (by default the TSP tour over the
centres through ``formulations.tsp.fast``) and penalty the overlap and out-of-bed area left
after repair. Each generation:

- roulette-wheel selection (eq. 3-6): parent k is drawn with probability ``f_k / sum f``;
- crossover by one of three cases, drawn uniformly: x of every centre from parent A and y
  from parent B, the reverse, or the weighted average ``a A + (1 - a) B`` with ``a ~ U(0, 1)``;
- mutation (eq. 3-7): each centre moves, with probability ``p_m``, by a bounded random offset
  ``r * delta_i`` with ``r ~ U(-1, 1)`` and ``delta_i`` a fraction of the room the rectangle has
  on the bed (``bed - margin - size``), shrinking as generations pass;
- repair: clip into the bed and push overlapping pairs apart; what stays infeasible is
  penalised;
- elitism: the best individuals survive unchanged.

The best feasible cost of every generation is recorded (``ctx.improve`` and
``extra["best_per_generation"]``), as in thesis Fig. 5.1-5.
"""

from __future__ import annotations

import numpy as np

from formulations.pack.problem import PackProblem
from solvers._pack_common import bottom_left, greedy_start, penalty, repair
from solvers.base import Raw, Solver
from solvers.registry import register
from solvers.result import Status, StopReason


@register("pack", "ga")
class GeneticPack(Solver):
    """the thesis GA: centre chromosome, roulette selection, 3-case crossover, bounded mutation"""

    exact = False
    problems = (PackProblem,)
    supports_costs = ("callable",)
    requires = ()
    backend_options = {"population": 40, "generations": 100_000, "mutation_rate": 0.3, "elite": 2,
                       "patience": 400, "penalty": 10.0}
    deterministic = True   # for a fixed generation count (backend option ``generations``)
    work_unit = "generations (backend generations)"
    default_work = 300

    def _solve(self, problem: PackProblem, options, ctx) -> Raw:
        be = options.backend
        pop_size = int(be.get("population", 40))
        max_gen = options.work(int(be.get("generations", 100_000)))
        p_mut = float(be.get("mutation_rate", 0.3))
        elite = int(be.get("elite", 2))
        patience = int(be.get("patience", 400))
        lam = float(be.get("penalty", 10.0))
        rng = ctx.rng
        why = problem.obviously_infeasible()
        if why:
            return Raw(Status.INFEASIBLE, stop_reason=StopReason.PROVEN, log=why)
        lo, hi = problem.centre_bounds()
        hi = np.maximum(lo, hi)
        room = hi - lo

        def evaluate(c):
            pen = penalty(problem, c)
            cost = problem.objective(c)
            return cost, pen, 1.0 / (1.0 + cost + lam * pen)

        # initial population: bottom-left placements in random orders, then random repaired ones
        pop = []
        start = greedy_start(problem, rng)
        if start is not None:
            pop.append(start)
        while len(pop) < pop_size // 2 and not ctx.expired():
            c = bottom_left(problem, rng.permutation(problem.n))
            if c is None:
                break
            pop.append(c)
        while len(pop) < pop_size:
            pop.append(repair(problem, lo + rng.random(lo.shape) * room))
        scored = [evaluate(c) for c in pop]  # the start fits in any budget worth asking for
        best, best_cost, best_per_gen = None, np.inf, []
        gen, since = 0, 0
        stop = StopReason.WORK_LIMIT if options.work_limit is not None else StopReason.ITERATIONS
        while gen < max_gen:
            for c, (cost, pen, _) in zip(pop, scored):
                if pen == 0 and cost < best_cost and not problem.violations(c):
                    best, best_cost, since = c.copy(), cost, 0
                    ctx.improve(cost)
            best_per_gen.append(best_cost if best is not None else None)
            if ctx.expired():
                stop = StopReason.TIME_LIMIT
                break
            if since >= patience:
                stop = StopReason.CONVERGED
                break
            fit = np.array([s[2] for s in scored])
            order = np.argsort(-fit, kind="stable")
            new = [pop[k].copy() for k in order[:elite]]
            prob = fit / fit.sum()                                   # eq. 3-6
            shrink = max(0.05, 1.0 - gen / 500.0)
            while len(new) < pop_size and not ctx.expired():
                a, b = rng.choice(len(pop), size=2, p=prob)
                A, B = pop[a], pop[b]
                case = rng.integers(3)
                if case == 0:
                    child = np.c_[A[:, 0], B[:, 1]]
                elif case == 1:
                    child = np.c_[B[:, 0], A[:, 1]]
                else:
                    w = rng.random()
                    child = w * A + (1 - w) * B
                mask = rng.random(problem.n) < p_mut                 # eq. 3-7
                if mask.any():
                    r = rng.uniform(-1, 1, size=(int(mask.sum()), 2))
                    child[mask] += r * room[mask] * 0.25 * shrink
                new.append(repair(problem, child))
            pop = new
            scored = [evaluate(c) for c in pop]
            gen += 1
            since += 1
        if best is None:
            return Raw(Status.NO_SOLUTION, stop_reason=stop,
                       extra={"generations": gen, "best_per_generation": best_per_gen})
        return Raw(Status.FEASIBLE, solution=best, stop_reason=stop,
                   extra={"generations": gen, "best_per_generation": best_per_gen})

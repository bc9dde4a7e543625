"""``tsp/ga``: a genetic algorithm on permutations, as in the thesis' solver comparison.

Individuals are orders of the *free* nodes (a closed tour keeps its first node fixed, an open
path its fixed start/end), fitness is the tour length from the cost matrix. Each generation:
``elite`` best kept unchanged; parents chosen by tournament (size 3) or roulette (weights
1/length); order crossover (OX) with probability ``crossover``; then, with probability
``mutation``, an inversion (reverse a random slice) or a swap of two genes, half each.

Stops after ``generations`` generations, after ``stall`` generations without improvement
(``converged``), or at the time limit. Backend keys: ``population`` (100), ``generations``
(5000), ``stall`` (300), ``elite`` (2), ``crossover`` (0.9), ``mutation`` (0.3),
``selection`` ("tournament" | "roulette"). Seeded by ``options.seed`` only; reproducible
unless the time limit stops it. Needs the full cost matrix (any metric, callables included).
"""

from __future__ import annotations

import numpy as np

from formulations.tsp import TourProblem
from solvers.base import Raw, Solver
from solvers.options import InvalidOptions
from solvers.registry import register
from solvers.result import Status, StopReason

_DEFAULTS = {"population": 100, "generations": 5000, "stall": 300, "elite": 2, "crossover": 0.9,
             "mutation": 0.3, "selection": "tournament"}


def order_crossover(p1: np.ndarray, p2: np.ndarray, a: int, b: int) -> np.ndarray:
    """OX: the child keeps ``p1[a:b]`` in place and fills the rest in ``p2``'s order, starting
    after position b (Davis' order crossover)."""
    m = p1.size
    child = np.empty(m, dtype=p1.dtype)
    child[a:b] = p1[a:b]
    keep = np.zeros(m, dtype=bool)
    keep[p1[a:b]] = True  # genes are 0..m-1
    rolled = np.roll(p2, -b)
    fill = rolled[~keep[rolled]]
    slots = np.roll(np.arange(m), -b)
    slots = slots[(slots < a) | (slots >= b)]
    child[slots] = fill
    return child


@register("tsp", "ga")
class GeneticTSP(Solver):
    """Genetic algorithm: OX crossover, inversion/swap mutation, tournament or roulette, elitism."""

    exact = False
    problems = (TourProblem,)
    supports_costs = ("euclidean", "manhattan", "chebyshev", "euc_2d", "ceil_2d", "att", "geo",
                      "matrix", "callable")
    requires = ()
    backend_options = _DEFAULTS
    deterministic = True
    work_unit = "generations (backend generations)"
    default_work = 1000

    def _solve(self, problem: TourProblem, options, ctx) -> Raw:
        cfg = self.backend(options)
        if cfg["selection"] not in ("tournament", "roulette"):
            raise InvalidOptions(f"ga selection must be 'tournament' or 'roulette', got {cfg['selection']!r}")
        rng = ctx.rng
        D = problem.dist_matrix()
        n = problem.n
        head = [problem.start if problem.start is not None else 0] if problem.closed else (
            [problem.start] if problem.start is not None else [])
        tail = [problem.end] if problem.end is not None else []
        free = np.array([v for v in range(n) if v not in head + tail], dtype=np.int64)
        m = free.size
        head_a, tail_a = np.array(head, dtype=np.int64), np.array(tail, dtype=np.int64)

        def lengths(pop):  # pop : (P, m) int, genes index ``free``
            tours = np.concatenate([np.broadcast_to(head_a, (pop.shape[0], head_a.size)), free[pop],
                                    np.broadcast_to(tail_a, (pop.shape[0], tail_a.size))], axis=1)
            L = D[tours[:, :-1], tours[:, 1:]].sum(axis=1)
            if problem.closed:
                L = L + D[tours[:, -1], tours[:, 0]]
            return L, tours

        if m <= 1:
            _, tours = lengths(np.zeros((1, m), dtype=np.int64))
            ctx.improve(problem.objective(tours[0]))
            return Raw(Status.FEASIBLE, solution=tours[0], stop_reason=StopReason.CONVERGED)
        P = int(cfg["population"])
        elite = min(int(cfg["elite"]), P)
        pop = np.array([rng.permutation(m) for _ in range(P)])
        fit, tours = lengths(pop)
        best_i = int(np.argmin(fit))
        best, best_len = tours[best_i].copy(), float(fit[best_i])
        ctx.improve(best_len)
        stop, since, gens = StopReason.ITERATIONS, 0, 0
        max_gens = options.work(int(cfg["generations"]))
        if options.work_limit is not None:
            stop = StopReason.WORK_LIMIT
        while gens < max_gens:
            if ctx.expired():
                stop = StopReason.TIME_LIMIT
                break
            gens += 1
            order = np.argsort(fit, kind="stable")
            nxt = [pop[i].copy() for i in order[:elite]]
            if cfg["selection"] == "tournament":
                cand = rng.integers(0, P, size=(2 * (P - elite), 3))
                parents = cand[np.arange(cand.shape[0]), np.argmin(fit[cand], axis=1)]
            else:
                w = 1.0 / np.maximum(fit, 1e-300)
                parents = rng.choice(P, size=2 * (P - elite), p=w / w.sum())
            cuts = np.sort(rng.integers(0, m + 1, size=(P - elite, 2)), axis=1)
            do_x = rng.random(P - elite) < cfg["crossover"]
            do_mut = rng.random(P - elite) < cfg["mutation"]
            kind = rng.random(P - elite) < 0.5
            mpos = np.sort(rng.integers(0, m, size=(P - elite, 2)), axis=1)
            for c in range(P - elite):
                p1, p2 = pop[parents[2 * c]], pop[parents[2 * c + 1]]
                child = order_crossover(p1, p2, cuts[c, 0], cuts[c, 1]) if do_x[c] else p1.copy()
                if do_mut[c]:
                    i, j = mpos[c]
                    if kind[c]:
                        child[i:j + 1] = child[i:j + 1][::-1]
                    else:
                        child[i], child[j] = child[j], child[i]
                nxt.append(child)
            pop = np.array(nxt)
            fit, tours = lengths(pop)
            i = int(np.argmin(fit))
            if fit[i] < best_len - 1e-12:
                best, best_len, since = tours[i].copy(), float(fit[i]), 0
                ctx.improve(best_len)
            else:
                since += 1
                if since >= int(cfg["stall"]):
                    stop = StopReason.CONVERGED
                    break
        return Raw(Status.FEASIBLE, solution=best, stop_reason=stop,
                   extra={"generations": gens, "population": P})

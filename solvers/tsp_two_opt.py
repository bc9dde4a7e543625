"""``tsp/two_opt``: nearest neighbour + 2-opt + Or-opt with neighbour lists, then iterated
local search (segment-swap kicks) -- the fast heuristic for large instances.

Costs are computed on the fly from the coordinates (memory linear in n; the candidate lists
come from scipy's cKDTree), except for an explicit matrix or a callable metric, which is
evaluated into a matrix (up to ``_tsp_graph.MAX_CALLABLE_NODES`` nodes). Instances of at most
12 nodes, and asymmetric ones up to 150 nodes, go to :func:`formulations.tsp.fast.shortest_tour`
(exact Held-Karp up to 12 nodes); larger asymmetric ones are searched on their symmetric part
(D + D^T)/2 and the better direction of the result is kept. Also orders two-ended items (:class:`OrderProblem`) with
direction flips, origin and finish.

Deterministic: the kick sequence comes from ``options.seed`` and the number of kicks is fixed
(``backend={"kicks": k}``, default 30 n, at most 10^6); the time limit stops it earlier (then
``stop_reason`` is ``time_limit``). Other backend keys: ``neighbours`` (candidate list length,
default 10 for points, 8 for items), ``max_kick_seg`` (longest kicked segment, default 30).
"""

from __future__ import annotations

import itertools
import time

import numpy as np

from formulations.tsp import ItemOrder, OrderProblem, TourProblem
from formulations.tsp.fast import EXACT_MAX_N, shortest_tour
from solvers import _tsp_graph as graph
from solvers import _tsp_ls as ls
from solvers._work import counted_stop
from solvers.base import Raw, Solver
from solvers.registry import register
from solvers.result import Status, StopReason

_ASYM_DENSE_MAX = 150


def _is_symmetric(problem: TourProblem) -> bool:
    if problem.matrix is not None:
        return bool(np.allclose(problem.matrix, problem.matrix.T))
    if callable(problem.metric):
        i = np.arange(min(problem.n, 20))
        j = (i * 7 + 3) % problem.n
        return bool(np.allclose(problem.pair_cost(i, j), problem.pair_cost(j, i)))
    return True


def run_cycle(m: graph.CycleModel, options, ctx, kicks: int, max_kick_seg: int, score):
    """NN + local search + ILS on a cycle model until ``kicks`` kicks or the deadline.

    Returns (cycle, kicks done); ``score(cycle)`` (the problem's objective of the answer read
    from the cycle) of every incumbent goes to ``ctx.improve``."""
    t = ls.nearest_neighbour(m.first, m.neigh, m.partner, m.entry_ok, *m.args())
    ctx.log(f"nearest neighbour: {m.cost(t):.6g}")
    ls.local_search(t, m.neigh, m.partner, m.nonrev, m.max_seg, *m.args())
    length = m.cost(t)
    ctx.log(f"2-opt + Or-opt: {length:.6g}")
    ctx.improve(score(t))
    state = np.array([(options.seed * 0x9E3779B97F4A7C15 + 1) % 2**64 or 1], dtype=np.uint64)
    done, batch = 0, 64
    while done < kicks and not ctx.expired():
        b = min(batch, kicks - done)
        t0 = time.perf_counter()
        ls.ils(t, b, max_kick_seg, state, m.neigh, m.partner, m.nonrev, m.max_seg, *m.args())
        done += b
        dt = time.perf_counter() - t0
        # aim at ~50 ms per call, never past the deadline
        rate = b / max(dt, 1e-6)
        if options.work_limit is not None:  # batches (hence the recorded incumbents) fixed by the count
            batch = 4 * b + 64
        else:
            batch = int(max(1, min(rate * 0.05, rate * 0.5 * max(ctx.time_left(), 0.0), 4 * b + 64)))
        ctx.improve(score(t))
    ctx.log(f"ILS: {done} kicks")
    return t, done


@register("tsp", "two_opt")
class TwoOpt(Solver):
    """Nearest neighbour + 2-opt + Or-opt (neighbour lists, don't-look bits) + ILS kicks."""

    exact = False
    problems = (TourProblem, OrderProblem)
    supports_costs = ("euclidean", "manhattan", "chebyshev", "euc_2d", "ceil_2d", "att", "geo",
                      "matrix", "callable")
    requires = ("numba", "scipy")
    backend_options = {"kicks": None, "neighbours": None, "max_kick_seg": 30}   # None: min(30 n, 1e6) / 10 (8 for items)
    deterministic = True
    work_unit = "ILS kicks (backend kicks)"
    default_work = None   # the solver's own default, 30 n kicks

    def solve(self, problem, options=None):
        from solvers.options import SolveOptions

        if options is None or isinstance(options, SolveOptions):
            self.check(problem, options or SolveOptions())   # refusals come before the JIT warm-up
        # JIT compilation (first use in a process; cached on disk by numba) is not search time
        graph.warm_up()
        from formulations.tsp.fast import warm_up as fast_warm_up

        fast_warm_up()
        return super().solve(problem, options)

    def _solve(self, problem, options, ctx) -> Raw:
        if isinstance(problem, OrderProblem):
            return self._solve_order(problem, options, ctx)
        n = problem.n
        symmetric = _is_symmetric(problem)
        if n <= EXACT_MAX_N or (not symmetric and n <= _ASYM_DENSE_MAX):
            tour, _ = shortest_tour(problem.dist_matrix(), closed=problem.closed,
                                    start=problem.start, end=problem.end)
            ctx.improve(problem.objective(tour))
            ctx.log("dense path: formulations.tsp.fast.shortest_tour")
            return Raw(Status.FEASIBLE, solution=tour, stop_reason=StopReason.CONVERGED)
        k = int(options.backend.get("neighbours", 10))
        if symmetric:
            m = graph.tour_model(problem, k=k)
            return self._search(m, options, ctx, lambda t: graph.read_tour(problem, m, t), problem)
        # asymmetric costs: search the symmetric part (D + D^T) / 2, whose cycle length is the
        # mean of the two directions, then keep the better direction of the result
        D = problem.dist_matrix()
        sym = TourProblem(matrix=(D + D.T) / 2, closed=problem.closed, start=problem.start, end=problem.end)
        m = graph.tour_model(sym, k=k)
        ctx.log("asymmetric costs: searching their symmetric part, then the better direction")
        raw = self._search(m, options, ctx, lambda t: graph.read_tour(sym, m, t), problem)
        t = raw.solution
        if problem.closed:
            alt = np.r_[t[0], t[1:][::-1]]
        elif problem.start is None and problem.end is None:
            alt = t[::-1].copy()
        else:
            alt = t
        if problem.objective(alt) < problem.objective(t):
            raw.solution = alt
        return raw

    def _solve_order(self, problem: OrderProblem, options, ctx) -> Raw:
        n = problem.n
        if n <= 4:  # every order and every allowed flip pattern
            best, best_v = None, np.inf
            for perm in itertools.permutations(range(n)):
                o = np.array(perm, dtype=np.int64)
                for flips in itertools.product((False, True), repeat=n):
                    r = np.array(flips, dtype=bool)
                    if np.any(r & ~problem.reversible[o]):
                        continue
                    sol = ItemOrder(o, r)
                    v = problem.objective(sol)
                    if v < best_v:
                        best, best_v = sol, v
            ctx.improve(best_v)
            return Raw(Status.FEASIBLE, solution=best, stop_reason=StopReason.CONVERGED)
        k = int(options.backend.get("neighbours", 8))
        m = graph.order_model(problem, k=k)
        raw = self._search(m, options, ctx, lambda t: graph.read_order(problem, m, t), problem)
        ident = graph.identity_order(problem)
        if problem.objective(ident) < problem.objective(raw.solution):
            raw.solution = ident
            ctx.improve(problem.objective(ident))
        return raw

    def _search(self, m, options, ctx, read, problem) -> Raw:
        n = m.R
        kicks = options.work(int(options.backend.get("kicks", min(30 * n, 1_000_000))))
        seg = int(options.backend.get("max_kick_seg", 30))
        best, done = run_cycle(m, options, ctx, kicks, seg, lambda t: problem.objective(read(t)))
        sol = read(best)
        stop = counted_stop(options, done, kicks)
        return Raw(Status.FEASIBLE, solution=sol, stop_reason=stop,
                   extra={"kicks": done, "nodes": m.N})

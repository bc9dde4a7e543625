"""``tsp/nearest_neighbour``: the greedy baseline, for tours and for item orders.

From the fixed start (a tour: node 0 unless ``start`` is given; an item order: the ``origin``,
else item 0's start), always go to the nearest unvisited node (an item: its nearest free end,
reversing a reversible item when its end is nearer). A fixed path ``end`` is kept for last.
The baseline the carving order must not be worse than, and the reference the heuristics'
figures are quoted against; one O(n^2) pass, no backend.
"""

from __future__ import annotations

import numpy as np

from formulations.tsp.problem import ItemOrder, OrderProblem, TourProblem
from solvers.base import Raw, Solver
from solvers.registry import register
from solvers.result import Status, StopReason

_METRICS = ("euclidean", "manhattan", "chebyshev", "euc_2d", "ceil_2d", "att", "geo", "matrix", "callable")


def nearest_item_order(problem: OrderProblem) -> ItemOrder:
    """Greedy item order: from the origin (or item 0's start), always to the nearest free end.

    Its own walk, not :func:`nearest_walk`: a step chooses an item and its direction (a
    reversible item is entered at its nearer end) over the problem's point distances."""
    n = problem.n
    free = np.ones(n, bool)
    order, rev = [], []
    if problem.origin is not None:
        cur = problem.origin
    else:
        order.append(0)
        rev.append(False)
        free[0] = False
        cur = problem.ends[0]
    while free.any():
        idx = np.flatnonzero(free)
        ds = problem.dist(cur[None, :], problem.starts[idx])
        de = np.where(problem.reversible[idx], problem.dist(cur[None, :], problem.ends[idx]), np.inf)
        k_s, k_e = int(np.argmin(ds)), int(np.argmin(de))
        if de[k_e] < ds[k_s]:
            i, r = int(idx[k_e]), True
        else:
            i, r = int(idx[k_s]), False
        order.append(i)
        rev.append(r)
        free[i] = False
        cur = problem.starts[i] if r else problem.ends[i]
    return ItemOrder(np.array(order, np.int64), np.array(rev, bool))


def nearest_walk(n: int, first: int, costs, *, last: int | None = None,
                 expired=lambda: False) -> list[int] | None:
    """The one greedy node walk of the pure-Python solvers: from ``first``, always to the
    cheapest unvisited node (the lowest index on a tie), ``last`` kept for the end.

    costs(cur, idx) -> costs of the arcs cur -> idx[k] (idx ascending); an infinite cost is a
    forbidden arc. Returns the visiting order, or None when every remaining arc is forbidden
    or ``expired()`` turns true first. Used by the ``tsp/nearest_neighbour`` tour and by the
    exact solvers' start tour (:func:`solvers._tsp_exact.nearest_neighbour`); the numba walks
    of ``formulations.tsp.fast`` and ``solvers._tsp_ls`` are separate, see there."""
    free = np.ones(n, bool)
    free[first] = False
    if last is not None:
        free[last] = False
    order = [first]
    cur = first
    while free.any():
        if len(order) % 64 == 0 and expired():
            return None
        idx = np.flatnonzero(free)
        c = np.asarray(costs(cur, idx), dtype=float)
        k = int(np.argmin(c))
        if not np.isfinite(c[k]):
            return None
        cur = int(idx[k])
        free[cur] = False
        order.append(cur)
    if last is not None:
        if not np.isfinite(float(np.asarray(costs(cur, np.array([last])), dtype=float)[0])):
            return None
        order.append(int(last))
    return order


def nearest_tour(problem: TourProblem, expired=lambda: False) -> np.ndarray | None:
    """Greedy tour (or path) over the problem's own costs, fixed start and end respected
    (None when ``expired()`` turns true before the walk is complete)."""
    first = 0 if problem.start is None else int(problem.start)
    order = nearest_walk(problem.n, first, lambda cur, idx: problem.pair_cost(np.full(len(idx), cur), idx),
                         last=None if problem.end is None else int(problem.end), expired=expired)
    return None if order is None else np.array(order, np.int64)


@register("tsp", "nearest_neighbour")
class NearestNeighbour(Solver):
    """greedy nearest neighbour (the baseline; tours and item orders)"""

    exact = False
    problems = (TourProblem, OrderProblem)
    supports_costs = _METRICS
    requires = ()
    backend_options = {}
    deterministic = True

    def _solve(self, problem, options, ctx) -> Raw:
        sol = nearest_item_order(problem) if isinstance(problem, OrderProblem) else nearest_tour(problem, ctx.expired)
        if sol is None:
            return Raw(Status.NO_SOLUTION, stop_reason=StopReason.TIME_LIMIT, log="time limit before the walk ended")
        ctx.improve(problem.objective(sol))
        return Raw(Status.FEASIBLE, solution=sol, stop_reason=StopReason.CONVERGED)

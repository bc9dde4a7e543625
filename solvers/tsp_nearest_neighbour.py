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
    """Greedy item order: from the origin (or item 0's start), always to the nearest free end."""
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


def nearest_tour(problem: TourProblem, expired=lambda: False) -> np.ndarray | None:
    """Greedy tour (or path) over the problem's own costs, fixed start and end respected
    (None when ``expired()`` turns true before the walk is complete)."""
    n = problem.n
    cur = 0 if problem.start is None else int(problem.start)
    free = np.ones(n, bool)
    free[cur] = False
    if problem.end is not None:
        free[int(problem.end)] = False
    tour = [cur]
    while free.any():
        if len(tour) % 64 == 0 and expired():
            return None
        idx = np.flatnonzero(free)
        c = np.asarray(problem.pair_cost(np.full(len(idx), cur), idx), dtype=float)
        cur = int(idx[int(np.argmin(c))])
        free[cur] = False
        tour.append(cur)
    if problem.end is not None:
        tour.append(int(problem.end))
    return np.array(tour, np.int64)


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

"""Order the logo's polylines to minimise pen-up travel, through the TSP stage.

Each polyline is an item with two ends (reversible: a groove can be cut either way), ordered by
:class:`formulations.tsp.OrderProblem` with a registered solver (default ``two_opt``). Closed
loops can be entered at any vertex: after the order is fixed, each loop is re-rooted at the
vertex nearest its neighbours (a step that never lengthens the travel). Nearest neighbour
(:func:`nearest_neighbour`) is the explicit baseline the ordering must not be worse than.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from formulations.tsp.problem import ItemOrder, OrderProblem
from hybridfab.subtractive.image import Paths2D, polyline_length


@dataclass(frozen=True)
class OrderedPaths:
    """Polylines in carving order, each oriented in its carving direction.

    polylines : list of (k, 2) float, mm
    carve_mm : total length cut; penup_mm : total connecting travel; lifts : pen lifts between
    polylines (n - 1)
    solver : the TSP solver used ("nearest_neighbour" when it is the baseline)
    result : the TSP stage's Result as a dict (None for the baseline)
    """

    polylines: list
    closed: list
    order: np.ndarray
    reversed: np.ndarray
    carve_mm: float
    penup_mm: float
    lifts: int
    solver: str
    result: dict | None = None
    note: str = ""


def order_problem(paths: Paths2D) -> OrderProblem:
    starts = np.array([p[0] for p in paths.polylines])
    ends = np.array([p[-1] for p in paths.polylines])
    return OrderProblem(starts=starts, ends=ends, reversible=True, name=paths.source or "logo")


def nearest_neighbour(problem: OrderProblem) -> ItemOrder:
    """Greedy baseline: from the origin (or item 0's start), always go to the nearest free end."""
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


def penup_length(polylines: list) -> float:
    """Connecting travel between consecutive polylines (end of one -> start of the next)."""
    if len(polylines) < 2:
        return 0.0
    ends = np.array([p[-1] for p in polylines[:-1]])
    starts = np.array([p[0] for p in polylines[1:]])
    return float(np.sum(np.linalg.norm(starts - ends, axis=1)))


def _apply(paths: Paths2D, sol: ItemOrder) -> tuple[list, list]:
    polys, closed = [], []
    for i, r in zip(sol.order, sol.reversed):
        p = paths.polylines[int(i)]
        polys.append(p[::-1].copy() if r else p.copy())
        closed.append(paths.closed[int(i)])
    return polys, closed


def reroot_loops(polylines: list, closed: list) -> list:
    """Start each closed loop at the vertex minimising travel in + travel out (given its
    neighbours' current ends); each step keeps or shortens the total, so the whole pass does."""
    out = [p.copy() for p in polylines]
    for k, (p, c) in enumerate(zip(out, closed)):
        if not c or len(p) < 3:
            continue
        ring = p[:-1]
        cost = np.zeros(len(ring))
        if k > 0:
            cost += np.linalg.norm(ring - out[k - 1][-1], axis=1)
        if k + 1 < len(out):
            cost += np.linalg.norm(ring - out[k + 1][0], axis=1)
        j = int(np.argmin(cost))
        if cost[j] < cost[0] - 1e-12:
            ring = np.roll(ring, -j, axis=0)
            out[k] = np.vstack([ring, ring[:1]])
    return out


def order_paths(paths: Paths2D, solver: str = "two_opt", *, time_limit_s: float = 5.0,
                seed: int = 0) -> OrderedPaths:
    """Order ``paths`` with the TSP stage's ``solver`` (``"nearest_neighbour"`` = the baseline).

    The result is never worse than nearest neighbour: if the solver's order is longer (or the
    solver is not registered), the baseline is kept and ``note`` says so.
    """
    from solvers import SolveOptions, UnknownSolver, get_solver

    problem = order_problem(paths)
    base = nearest_neighbour(problem)
    chosen, used, res_dict, note = base, "nearest_neighbour", None, ""
    if solver != "nearest_neighbour" and problem.n > 1:
        try:
            res = get_solver("tsp", solver).solve(problem, SolveOptions(time_limit_s=time_limit_s, seed=seed))
        except UnknownSolver:
            note = f"TSP solver {solver!r} is not registered; kept the nearest-neighbour order"
        else:
            res_dict = res.to_dict()
            if res.status.has_solution and res.objective <= problem.objective(base) + 1e-9:
                chosen, used = res.solution, solver
            else:
                note = f"TSP solver {solver!r} gave no better order ({res.status}); kept nearest neighbour"
    polys, closed = _apply(paths, chosen)
    polys = reroot_loops(polys, closed)
    return OrderedPaths(polys, closed, np.asarray(chosen.order), np.asarray(chosen.reversed),
                        carve_mm=float(sum(polyline_length(p) for p in polys)),
                        penup_mm=penup_length(polys), lifts=max(len(polys) - 1, 0), solver=used,
                        result=res_dict, note=note)

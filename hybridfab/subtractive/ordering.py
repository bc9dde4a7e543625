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
    """The greedy baseline (the ``tsp/nearest_neighbour`` solver's walk): from the origin (or
    item 0's start), always go to the nearest free end."""
    from solvers.tsp_nearest_neighbour import nearest_item_order

    return nearest_item_order(problem)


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


def order_paths(paths: Paths2D, solver: str | None = None, *, time_limit_s: float = 5.0,
                seed: int = 0, driver=None) -> OrderedPaths:
    """Order ``paths`` with the driver's ``order`` plan (the tsp stage; ``solver`` names a single
    solver instead of the default chain, e.g. ``"nearest_neighbour"``, the baseline itself).

    The result is never worse than nearest neighbour: if the stage's order is longer, the
    baseline is kept and ``note`` says so. An unknown solver name is an error (UnknownSolver).
    """
    from hybridfab.driver import DEFAULT_CHAINS, Driver, StagePlan

    if driver is None:
        chain = DEFAULT_CHAINS["order"] if solver is None else (solver,)
        driver = Driver({"order": StagePlan("order", chain, time_limit_s, seed=seed)})
    problem = order_problem(paths)
    base = nearest_neighbour(problem)
    chosen, used, res_dict, note = base, "nearest_neighbour", None, ""
    if problem.n > 1:
        res = driver.solve("order", problem, label="pen-up order")
        res_dict = res.to_dict()
        if res.status.has_solution and res.objective <= problem.objective(base) + 1e-9:
            chosen, used = res.solution, res.solver
        else:
            note = f"TSP solver {res.solver!r} gave no better order ({res.status}); kept nearest neighbour"
    polys, closed = _apply(paths, chosen)
    polys = reroot_loops(polys, closed)
    return OrderedPaths(polys, closed, np.asarray(chosen.order), np.asarray(chosen.reversed),
                        carve_mm=float(sum(polyline_length(p) for p in polys)),
                        penup_mm=penup_length(polys), lifts=max(len(polys) - 1, 0), solver=used,
                        result=res_dict, note=note)

"""``tsp/routing``: OR-Tools routing (pywrapcp), PATH_CHEAPEST_ARC first solution, then
GUIDED_LOCAL_SEARCH until the time limit (GLS never stops by itself).

It needs every pairwise cost, so instances above ``MAX_ROUTING_NODES`` are refused
(``Unsupported``). Costs are scaled to integers: integer metrics/matrices as they are, float
costs multiplied by ``10^6 / max cost`` and rounded (so the search sees about six significant
digits; ``Result.objective`` is recomputed from the real costs anyway). Open paths and fixed
ends use start/end depots, with a zero-cost dummy node for a free end.

Backend keys: ``solution_limit`` (stop after that many solutions: reproducible, then
``stop_reason`` is ``iterations``), ``metaheuristic`` (default "GUIDED_LOCAL_SEARCH"),
``first_solution`` (default "PATH_CHEAPEST_ARC").
"""

from __future__ import annotations

import numpy as np

from formulations.errors import Unsupported
from formulations.tsp import TourProblem
from solvers.base import Raw, Solver
from solvers.registry import register
from solvers.result import StopReason
from solvers.status_maps import routing_status

MAX_ROUTING_NODES = 3000


def integer_costs(D: np.ndarray, integer: bool) -> tuple[np.ndarray, float]:
    """(int64 matrix, scale) with ``scaled ~= scale * D``."""
    if integer:
        return np.rint(D).astype(np.int64), 1.0
    top = float(np.max(np.abs(D))) if D.size else 0.0
    scale = 1e6 / top if top > 0 else 1.0
    return np.rint(D * scale).astype(np.int64), scale


@register("tsp", "routing")
class RoutingTSP(Solver):
    """OR-Tools routing: path-cheapest-arc start, guided local search, time-limited."""

    exact = False
    problems = (TourProblem,)
    supports_costs = ("euclidean", "manhattan", "chebyshev", "euc_2d", "ceil_2d", "att", "geo",
                      "matrix", "callable")
    requires = ("ortools",)
    backend_options = {"solution_limit": None, "metaheuristic": "GUIDED_LOCAL_SEARCH",
                       "first_solution": "PATH_CHEAPEST_ARC"}
    deterministic = True
    work_unit = "solutions found (routing solution_limit)"
    default_work = 2000

    def _solve(self, problem: TourProblem, options, ctx) -> Raw:
        n = problem.n
        if n > MAX_ROUTING_NODES:
            raise Unsupported(f"tsp/routing needs all {n}x{n} pairwise costs; it is limited to "
                              f"{MAX_ROUTING_NODES} nodes (use two_opt or lkh for larger instances)")
        from ortools.constraint_solver import pywrapcp, routing_enums_pb2

        C, scale = integer_costs(problem.dist_matrix(), problem.integer_costs)
        s, e = problem.start, problem.end
        if problem.closed:
            starts = ends = [0 if s is None else s]
        elif s is not None and e is not None:
            starts, ends = [s], [e]
        else:  # a dummy node n, free of cost, closes the open end(s)
            C = np.pad(C, ((0, 1), (0, 1)))
            starts = [n if s is None else s]
            ends = [n if e is None else e]
        size = C.shape[0]
        manager = pywrapcp.RoutingIndexManager(size, 1, starts, ends)
        routing = pywrapcp.RoutingModel(manager)
        transit = routing.RegisterTransitMatrix(C.tolist())
        routing.SetArcCostEvaluatorOfAllVehicles(transit)

        params = pywrapcp.DefaultRoutingSearchParameters()
        first = options.backend.get("first_solution", "PATH_CHEAPEST_ARC")
        meta = options.backend.get("metaheuristic", "GUIDED_LOCAL_SEARCH")
        try:
            params.first_solution_strategy = getattr(routing_enums_pb2.FirstSolutionStrategy, first)
            params.local_search_metaheuristic = getattr(routing_enums_pb2.LocalSearchMetaheuristic, meta)
        except AttributeError as exc:
            raise Unsupported(f"unknown routing strategy: {exc}") from None
        budget_ms = max(1, int(1000 * (ctx.time_left() - 0.05)))
        params.time_limit.FromMilliseconds(budget_ms)
        limit = options.work(options.backend.get("solution_limit"))
        if limit is not None:
            params.solution_limit = int(limit)
        params.log_search = bool(options.verbose)

        def on_solution():
            ctx.improve(routing.CostVar().Value() / scale)

        routing.AddAtSolutionCallback(on_solution)
        solution = routing.SolveWithParameters(params)
        status = routing_status(routing.status(), solution is not None)
        if solution is None:
            return Raw(status, stop_reason=StopReason.TIME_LIMIT if ctx.expired() else StopReason.ERROR,
                       log=f"routing status {routing.status()}")
        idx = routing.Start(0)
        order = []
        while not routing.IsEnd(idx):
            order.append(manager.IndexToNode(idx))
            idx = solution.Value(routing.NextVar(idx))
        order.append(manager.IndexToNode(idx))
        if problem.closed:
            order = order[:-1]
        tour = np.array([v for v in order if v < n], dtype=np.int64)
        if limit is not None and ctx.time_left() > 0.05:
            stop = StopReason.WORK_LIMIT if options.work_limit is not None else StopReason.ITERATIONS
        else:
            stop = StopReason.TIME_LIMIT
        return Raw(status, solution=tour, stop_reason=stop,
                   extra={"cost_scale": scale, "routing_status": int(routing.status())})

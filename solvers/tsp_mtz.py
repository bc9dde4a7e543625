"""``tsp/mtz``: the thesis' MTZ integer program (OR-Tools pywraplp; SCIP, or CP-SAT with
``options.backend = {"backend": "cp-sat"}``).

Honest by construction: the bound is the backend's best bound (divided by the cost scale for
CP-SAT; rounded up for integer costs), and an answer cut short by the time limit is FEASIBLE
(or NO_SOLUTION) with stop reason ``time_limit``, never OPTIMAL.
"""

from __future__ import annotations

import math

import numpy as np

from formulations.gap import gap
from formulations.tsp.model_data import BuildTimeout, arc_data, tour_from_successors
from formulations.tsp.mtz import BACKENDS, build_mtz
from formulations.tsp.problem import TourProblem
from solvers._tsp_exact import DECODE_MARGIN_S, backend_options, integer_bound, nearest_neighbour, start_only
from solvers.base import Raw, Solver
from solvers.options import InvalidOptions
from solvers.registry import register
from solvers.result import Status, StopReason
from solvers.status_maps import mpsolver_status

_ALIASES = {"scip": "scip", "cp-sat": "cp-sat", "cp_sat": "cp-sat", "cpsat": "cp-sat"}


@register("tsp", "mtz")
class MtzTsp(Solver):
    """MTZ integer program of the thesis (OR-Tools linear solver; SCIP, or CP-SAT); weak bound."""

    exact = True
    problems = (TourProblem,)
    supports_costs = ("euclidean", "manhattan", "chebyshev", "euc_2d", "ceil_2d", "att", "geo", "matrix",
                      "callable")
    requires = ("ortools",)
    backend_options = {"backend": "scip"}
    deterministic = True
    work_unit = "branch-and-bound nodes (SCIP limits/nodes; CP-SAT: deterministic seconds)"
    max_nodes = 300  # N^2 order constraints: beyond this the model alone outgrows any time limit

    def _solve(self, problem, options, ctx):
        from ortools.linear_solver import pywraplp

        opts = backend_options(options, {"backend": "scip"}, "mtz")
        backend = _ALIASES.get(str(opts["backend"]).lower())
        if backend is None:
            raise InvalidOptions(f"tsp/mtz: backend {opts['backend']!r} is not one of {sorted(BACKENDS)}")
        data = arc_data(problem, max_nodes=self.max_nodes, model="mtz")
        start = nearest_neighbour(data)
        try:
            m = build_mtz(data, backend, deadline=ctx.deadline - DECODE_MARGIN_S)
        except BuildTimeout:  # no time to build: the start tour is all there is
            return start_only(data, start)
        s = m.solver
        left = ctx.time_left() - DECODE_MARGIN_S
        if left <= 0:
            return start_only(data, start)
        if start is not None:  # a feasible start, so that a short time limit still has a tour
            order = tour_from_successors(data, start)
            pos = {int(v): k + 1 for k, v in enumerate(order)}
            if data.dummy is None:
                pos = {v: (k - pos[m.root]) % data.n_nodes for v, k in pos.items()}
            hint = {var: float(start[i] == j) for (i, j), var in m.x.items()}
            hint.update({var: float(pos[i]) for i, var in m.u.items()})
            s.SetHint(list(hint), list(hint.values()))
        s.SetTimeLimit(max(1, int(1000 * left)))
        s.SetNumThreads(options.threads)
        if backend == "cp-sat":
            work = "" if options.work_limit is None else f" max_deterministic_time:{float(options.work_limit)}"
            s.SetSolverSpecificParametersAsString(f"random_seed:{options.seed}{work}")
        elif options.work_limit is not None:
            s.SetSolverSpecificParametersAsString(f"limits/nodes = {options.work()}\n")
        params = pywraplp.MPSolverParameters()
        params.SetDoubleParam(params.RELATIVE_MIP_GAP, float(options.rel_gap))
        code = s.Solve(params)
        status = mpsolver_status(code)
        extra = {"backend": backend, "scale": m.scale, "code": int(code)}
        if status == Status.INFEASIBLE:
            return Raw(Status.INFEASIBLE, stop_reason=StopReason.PROVEN, extra=extra)
        if status == Status.ERROR:
            return Raw(Status.ERROR, stop_reason=StopReason.ERROR, extra=extra)
        bound = None
        if status.has_solution:
            b = s.Objective().BestBound() / m.scale
            if math.isfinite(b):
                bound = integer_bound(b, data)
        if not status.has_solution:
            return Raw(Status.NO_SOLUTION, bound=bound, stop_reason=StopReason.TIME_LIMIT, extra=extra)
        succ = np.zeros(data.n_nodes, dtype=np.int64)
        for (i, j), var in m.x.items():
            if var.solution_value() > 0.5:
                succ[i] = j
        tour = tour_from_successors(data, succ)
        objective = problem.objective(tour)
        if bound is not None:
            bound = min(bound, objective)
        g = gap(objective, bound) if bound is not None else 0.0
        if status == Status.OPTIMAL and g <= max(options.rel_gap, 1e-6):
            stop = StopReason.PROVEN if options.rel_gap == 0 else StopReason.GAP
        else:
            # stopped by the time limit (or optimal only for the scaled costs): not a proof
            status = Status.FEASIBLE
            stop = StopReason.TIME_LIMIT if code == pywraplp.Solver.FEASIBLE else StopReason.GAP
            if stop == StopReason.TIME_LIMIT and options.work_limit is not None and not ctx.expired():
                stop = StopReason.WORK_LIMIT   # the node limit stopped it before the clock did
        ctx.improve(objective)
        return Raw(status, solution=tour, bound=bound, stop_reason=stop, extra=extra)

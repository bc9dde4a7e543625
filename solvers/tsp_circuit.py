"""``tsp/circuit``: CP-SAT with ``AddCircuit`` (open paths and fixed ends via dummy arcs).

Common options map to CP-SAT parameters: ``threads`` -> ``num_workers``, ``seed`` ->
``random_seed``, ``rel_gap`` -> ``relative_gap_limit``, ``time_limit_s`` -> ``max_time_in_seconds``
(minus the time already spent building). ``options.backend`` entries are CP-SAT parameters
set as they are after those (e.g. ``{"num_workers": 8, "linearization_level": 1}``), except that
the time limit always holds; a name CP-SAT does not know is an error.
The search starts from a nearest-neighbour tour (a hint). The log is captured through
``log_callback`` (never printed).
"""

from __future__ import annotations

import math

from formulations.gap import gap
from formulations.tsp.circuit import add_tour_hint, build_circuit
from formulations.tsp.model_data import BuildTimeout, arc_data, tour_from_successors
from formulations.tsp.problem import TourProblem
from solvers._tsp_exact import DECODE_MARGIN_S, nearest_neighbour
from solvers._tsp_exact import start_only as _start_only
from solvers._work import cpsat_apply, cpsat_stop
from solvers.base import Raw, Solver
from solvers.options import InvalidOptions
from solvers.registry import register
from solvers.result import Status, StopReason
from solvers.status_maps import cpsat_status

#: CP-SAT defaults for this model unless options.backend overrides them
_DEFAULT_PARAMS = {"linearization_level": 2}


@register("tsp", "circuit")
class CircuitTsp(Solver):
    """CP-SAT AddCircuit model; integer costs (float costs scaled, bound kept honest)."""

    exact = True
    problems = (TourProblem,)
    supports_costs = ("euclidean", "manhattan", "chebyshev", "euc_2d", "ceil_2d", "att", "geo", "matrix",
                      "callable")
    requires = ("ortools",)
    backend_options = _DEFAULT_PARAMS   # and any CP-SAT parameter

    @classmethod
    def backend_passthrough(cls) -> frozenset:
        from solvers.status_maps import cpsat_parameter_names

        return cpsat_parameter_names()
    deterministic = True  # with threads=1 (CP-SAT is deterministic for a fixed worker count)
    max_nodes = 1000
    work_unit = "CP-SAT deterministic seconds (max_deterministic_time)"
    default_work = 5.0

    def _solve(self, problem, options, ctx):
        from ortools.sat.python import cp_model

        data = arc_data(problem, max_nodes=self.max_nodes, model="circuit")
        start = nearest_neighbour(data)
        if start is not None:
            ctx.improve(problem.objective(tour_from_successors(data, start)))
        try:
            m = build_circuit(data, deadline=ctx.deadline - DECODE_MARGIN_S)
        except BuildTimeout:  # no time to build: the start tour is all there is
            return _start_only(data, start)
        if start is not None:
            add_tour_hint(m, start)
        solver = cp_model.CpSolver()
        prm = solver.parameters
        prm.num_workers = options.threads
        prm.random_seed = options.seed
        prm.relative_gap_limit = float(options.rel_gap)
        prm.log_search_progress = bool(options.verbose)
        for key, value in {**_DEFAULT_PARAMS, **options.backend}.items():  # backend entries win
            if not hasattr(prm, key):
                raise InvalidOptions(f"tsp/circuit: {key!r} is not a CP-SAT parameter")
            try:
                setattr(prm, key, value)
            except (TypeError, ValueError) as exc:
                raise InvalidOptions(f"tsp/circuit: CP-SAT parameter {key}={value!r} has the wrong type "
                                     f"({str(exc).splitlines()[0] or type(exc).__name__})") from None
        cpsat_apply(prm, options)
        budget = max(ctx.time_left() - DECODE_MARGIN_S, 0.01)  # the time limit always holds
        prm.max_time_in_seconds = min(prm.max_time_in_seconds, budget)
        prm.log_to_stdout = False
        lines: list[str] = []
        solver.log_callback = lines.append

        class _Incumbents(cp_model.CpSolverSolutionCallback):
            def on_solution_callback(self):
                ctx.improve(self.ObjectiveValue() / m.scale)

        code = solver.Solve(m.model, _Incumbents())
        status = cpsat_status(code)
        extra = {"scale": m.scale, "conflicts": solver.NumConflicts(), "branches": solver.NumBranches(),
                 "cp_sat_status": solver.StatusName(code)}
        bound = None
        if status in (Status.OPTIMAL, Status.FEASIBLE, Status.NO_SOLUTION):
            b = solver.BestObjectiveBound()
            if math.isfinite(b):
                bound = b / m.scale  # floor-scaled costs: never above the true optimum
        if status == Status.INFEASIBLE:
            return Raw(Status.INFEASIBLE, stop_reason=StopReason.PROVEN, log="\n".join(lines), extra=extra)
        if not status.has_solution:
            stop = StopReason.TIME_LIMIT if status == Status.NO_SOLUTION else StopReason.ERROR
            return Raw(status, bound=bound, stop_reason=stop, log="\n".join(lines), extra=extra)
        succ = [0] * data.n_nodes
        for (i, j), lit in m.x.items():
            if solver.BooleanValue(lit):
                succ[i] = j
        tour = tour_from_successors(data, succ)
        objective = problem.objective(tour)
        if status == Status.OPTIMAL:
            if gap(objective, bound) <= max(options.rel_gap, 1e-6):
                stop = StopReason.PROVEN if options.rel_gap == 0 else StopReason.GAP
            else:  # optimal for the scaled costs only: not a proof for the true ones
                status, stop = Status.FEASIBLE, StopReason.GAP
        else:
            stop = cpsat_stop(solver, options, StopReason.TIME_LIMIT)
        if bound is not None:
            bound = min(bound, objective)
        return Raw(status, solution=tour, bound=bound, stop_reason=stop, log="\n".join(lines), extra=extra)

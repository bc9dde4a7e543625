"""CP-SAT on the joint placement + tour model (``pack/cpsat``); reports a proven bound.

See :mod:`formulations.pack.cpsat` for the model. The reported ``bound`` is always valid for
the real (continuous) problem: CP-SAT's own bound when the model is exact (manhattan metric,
data on the grid), else the TSP bound over the L-infinity separations computed from the real
sizes. Backend options: ``grid_mm`` (default 1.0), ``hint`` ((n, 2) centres), and any CP-SAT
parameter name (passed through).
"""

from __future__ import annotations

import numpy as np

from formulations.pack.costs import tour_lower_bound
from formulations.pack.cpsat import build_pack_cpsat, metric_of
from formulations.pack.problem import PackProblem
from solvers._pack_common import greedy_start
from solvers._work import cpsat_apply, cpsat_stop
from solvers.base import Raw, Solver
from solvers.options import InvalidOptions
from solvers.registry import register
from solvers.result import Status, StopReason
from solvers.status_maps import cpsat_status


def continuous_bound(problem: PackProblem) -> float:
    """The tour bound over the real sizes' L-infinity separations (valid for every metric that
    dominates L-infinity), mm."""
    sep = problem.linf_separation()
    lb = problem.cost_fn.separation_cost(sep)
    return float(tour_lower_bound(lb, closed=True)) if lb is not None and problem.n > 1 else 0.0


@register("pack", "cpsat")
class CpSatPack(Solver):
    """CP-SAT: intervals + NoOverlap2D + AddCircuit over the centres (L1 / L-inf on a grid)"""

    exact = True
    problems = (PackProblem,)
    supports_costs = ("manhattan", "chebyshev")
    requires = ("ortools",)
    backend_options = {"grid_mm": 1.0, "hint": None}   # and any CP-SAT parameter

    @classmethod
    def backend_passthrough(cls) -> frozenset:
        from solvers.status_maps import cpsat_parameter_names

        return cpsat_parameter_names()
    deterministic = True
    work_unit = "CP-SAT deterministic seconds (max_deterministic_time)"
    default_work = 5.0

    def _solve(self, problem: PackProblem, options, ctx) -> Raw:
        from ortools.sat.python import cp_model

        metric_of(problem)  # refuse what the model cannot encode, before any work
        be = dict(options.backend)
        grid = float(be.pop("grid_mm", 1.0))
        hint = be.pop("hint", None)
        why = problem.obviously_infeasible()
        if why:
            return Raw(Status.INFEASIBLE, stop_reason=StopReason.PROVEN, log=why)
        if hint is None:
            hint = greedy_start(problem)
        pm = build_pack_cpsat(problem, grid, hint=hint)
        if not pm.fits:
            return Raw(Status.NO_SOLUTION, stop_reason="grid",
                       log=f"a rectangle does not fit once rounded to the {grid} mm grid")
        solver = cp_model.CpSolver()
        p = solver.parameters
        p.max_time_in_seconds = max(0.05, ctx.time_left() - 0.1)
        p.num_workers = max(1, options.threads)
        p.random_seed = options.seed
        p.relative_gap_limit = options.rel_gap
        # the disjunction + span cuts bound anything only through the LP: full strength for
        # small instances (proofs); beyond, the LP slows the search more than it helps
        if problem.n <= 6:
            p.linearization_level = 2
        lines: list[str] = []
        if options.verbose:
            p.log_search_progress = True
            p.log_to_stdout = False
            solver.log_callback = lines.append
        for k, v in be.items():  # the rest are CP-SAT parameters
            if not hasattr(p, k):
                raise InvalidOptions(f"pack/cpsat: {k!r} is neither grid_mm, hint nor a CP-SAT parameter")
            setattr(p, k, v)
        cpsat_apply(p, options)

        cont = continuous_bound(problem)

        class _Cb(cp_model.CpSolverSolutionCallback):
            def on_solution_callback(self_cb):
                v = self_cb.ObjectiveValue() * pm.objective_scale
                ctx.improve(v)
                # an answer on the continuous bound is optimal for the real problem: stop
                if v <= cont * (1 + 1e-9) + 1e-9:
                    self_cb.StopSearch()

        code = solver.Solve(pm.model, _Cb())
        status = cpsat_status(code)
        extra = {"grid_mm": grid, "model_exact": pm.exact, "model_objective_mm": None,
                 "model_bound_mm": None, "tsp_cut_mm": pm.tour_lb_mm, "continuous_bound": cont,
                 "conflicts": solver.NumConflicts(), "branches": solver.NumBranches()}
        if status == Status.INFEASIBLE:
            if pm.exact:
                return Raw(Status.INFEASIBLE, stop_reason=StopReason.PROVEN, extra=extra)
            return Raw(Status.NO_SOLUTION, stop_reason="grid", extra=extra,
                       log="infeasible on the grid (sizes rounded up); try a finer grid_mm")
        if not status.has_solution:
            stop = cpsat_stop(solver, options, StopReason.TIME_LIMIT) if code == cp_model.UNKNOWN \
                else StopReason.ERROR
            if code == cp_model.UNKNOWN and hint is not None and not problem.violations(hint):
                # out of time before a first solution: the start it was given is still an answer
                extra["returned_start"] = True
                return Raw(Status.FEASIBLE, solution=np.asarray(hint, float), bound=min(cont, problem.objective(hint)),
                           stop_reason=stop, extra=extra,
                           log="CP-SAT found no solution in time; returning its bottom-left start")
            return Raw(status, stop_reason=stop, extra=extra, log="\n".join(lines))
        centres = pm.centres(solver)
        model_obj = solver.ObjectiveValue() * pm.objective_scale
        model_bound = solver.BestObjectiveBound() * pm.objective_scale
        extra["model_objective_mm"] = model_obj
        extra["model_bound_mm"] = model_bound
        bound = max(cont, model_bound) if pm.exact else cont
        obj = problem.objective(centres)
        bound = min(bound, obj)  # never above the answer (float noise on an exact model)
        # proven when the answer meets a valid bound: CP-SAT's own on an exact model, or the
        # continuous separation bound (often tight in L-infinity)
        tol = max(options.rel_gap, 1e-6) * max(1.0, abs(obj))
        proven = obj - bound <= tol
        stop = (StopReason.PROVEN if proven else
                StopReason.CONVERGED if status == Status.OPTIMAL else
                cpsat_stop(solver, options, StopReason.TIME_LIMIT))
        return Raw(Status.OPTIMAL if proven else Status.FEASIBLE, solution=centres, bound=bound,
                   stop_reason=stop, extra=extra, log="\n".join(lines))

"""CP-SAT on the one-by-one pack model (``sequential/cpsat``): positions and print order together.

See :mod:`formulations.pack.sequential_cpsat` for the model. Status: ``optimal`` only when the
answer meets a valid bound (CP-SAT's own on an exact model: manhattan, data on the grid; else
the separation bound over the real sizes); ``feasible`` with that bound otherwise;
``infeasible`` only with a proof: a pair that no placement separates (closed form, exact), the
exact model's proof, or a proof on the model rounded down (a relaxation of the real problem).
An infeasible answer names what cannot be placed: the pair and the box that collides, or the
smallest set of parts found infeasible together (deletion filter on proofs) and the boxes whose
removal makes that set placeable (``extra["core"]``, ``extra["boxes"]``).

Backend options: ``grid_mm`` (default 1.0), ``hint`` (a :class:`SequentialLayout`; default the
column heuristic's answer), ``explain`` (default True: look for the core), and any CP-SAT
parameter name.
"""

from __future__ import annotations

import time

import numpy as np

from formulations.pack.sequential import SequentialLayout, SequentialPackProblem
from formulations.pack.sequential_cpsat import build_sequential_cpsat, check_metric, separation_bound_mm
from solvers._sequential_common import best_greedy
from solvers._work import cpsat_apply, cpsat_stop
from solvers.base import Raw, Solver
from solvers.options import InvalidOptions
from solvers.registry import register
from solvers.result import Status, StopReason
from solvers.status_maps import cpsat_status


def _params(solver, options, be: dict, time_s: float) -> None:
    p = solver.parameters
    p.max_time_in_seconds = max(0.05, time_s)
    p.num_workers = max(1, options.threads)
    p.random_seed = options.seed
    p.relative_gap_limit = options.rel_gap
    for k, v in be.items():
        if not hasattr(p, k):
            raise InvalidOptions(f"sequential/cpsat: {k!r} is neither grid_mm, hint, explain nor a CP-SAT parameter")
        setattr(p, k, v)
    cpsat_apply(p, options)


def _infeasible(problem: SequentialPackProblem, grid: float, options, be: dict, time_s: float) -> bool | None:
    """True when no real placement exists (proven), False when one may, None when out of time.
    The exact safe model's proof counts; else the model rounded down (a relaxation) must fail."""
    from ortools.sat.python import cp_model

    if problem.n == 1:
        lo, hi = problem.centre_bounds()
        return bool(np.any(hi < lo - 1e-9))
    sm = build_sequential_cpsat(problem, grid, rounding="relaxed", objective=False)
    if not sm.fits:
        return True
    s = cp_model.CpSolver()
    _params(s, options, be, time_s)
    code = s.Solve(sm.model)
    if code == cp_model.INFEASIBLE:
        return True
    return False if code in (cp_model.FEASIBLE, cp_model.OPTIMAL) else None


def _improve_in_order(problem: SequentialPackProblem, grid: float, start: SequentialLayout, options, be: dict,
                      time_s: float, extra: dict) -> SequentialLayout:
    """The start's print order kept, its positions re-optimised by CP-SAT; the better of the two."""
    from ortools.sat.python import cp_model

    sm = build_sequential_cpsat(problem, grid, hint=start, fixed_order=start.order)
    if not sm.fits or time_s <= 0.05:
        return start
    s = cp_model.CpSolver()
    _params(s, options, be, time_s)
    code = s.Solve(sm.model)
    if code not in (cp_model.FEASIBLE, cp_model.OPTIMAL):
        return start
    sol = SequentialLayout(sm.centres(s), tuple(int(k) for k in start.order))
    if problem.violations(sol) or problem.objective(sol) >= problem.objective(start) - 1e-9:
        return start
    extra["start_improved_mm"] = (problem.objective(start), problem.objective(sol))
    return sol


def explain(problem: SequentialPackProblem, grid: float, options, be: dict, deadline_s: float, clock) -> dict:
    """The parts that cannot be placed together and the boxes that make it so: a deletion filter
    (drop a part while the rest stays proven infeasible, shortest first) then, per box, whether
    the core without it is placeable. Out of time: the core found so far (still infeasible)."""
    core = list(range(problem.n))
    n_checks = problem.n + len(problem.boxes)
    for k in sorted(range(problem.n), key=lambda i: (problem.heights[i], i)):
        left = deadline_s - clock()
        if left <= 0.05 or len(core) <= 2:
            break
        trial = [i for i in core if i != k]
        if _infeasible(problem.subset(trial), grid, options, be, max(0.05, left / n_checks)) is True:
            core = trial
    sub = problem.subset(core)
    boxes = []
    for b in problem.boxes:
        left = deadline_s - clock()
        if left <= 0.05:
            break
        if _infeasible(sub.without_box(b.name), grid, options, be, max(0.05, left / max(1, len(problem.boxes)))) is False:
            boxes.append(b.name)
    names = [problem.name(i) for i in core]
    who = f"{names[0]} and {names[1]}" if len(names) == 2 else ", ".join(names)
    if boxes:
        what = "head box " + " / ".join(repr(b) for b in boxes)
        msg = (f"{who} cannot all be printed one by one on this bed: {what} reaches an earlier part "
               f"in every order and placement")
    else:
        msg = f"{who} cannot all be placed on this bed for one-by-one printing (no single box is to blame)"
    tall = [i for i in core if any(b.spans_x and problem.active(b, i) for b in problem.boxes)]
    spans = [b for b in problem.boxes if b.spans_x and b.name in boxes]
    if spans and len(tall) > 1:
        b = spans[0]
        g = min(b.gaps(problem.margin_mm)[2:])
        need = float(problem.sizes[tall, 1].sum() + g * (len(tall) - 1))
        reach = b.z_min_mm - problem.z_clearance_mm
        msg += (f"; the {len(tall)} parts taller than {reach:g} mm (its {b.z_min_mm:g} mm above the tip less the "
                f"{problem.z_clearance_mm:g} mm clearance) must stand apart along Y by {g:g} mm: {need:.1f} mm "
                f"of the {problem.bed_mm[1] - 2 * problem.edge_mm:g} mm usable depth")
    return {"core": names, "boxes": boxes, "message": msg}


@register("sequential", "cpsat")
class CpSatSequential(Solver):
    """CP-SAT: corners, print positions, AddCircuit path, NoOverlap2D + reified box clearances"""

    exact = True
    problems = (SequentialPackProblem,)
    supports_costs = ("manhattan", "chebyshev")
    requires = ("ortools",)
    backend_options = {"grid_mm": 1.0, "hint": None, "explain": True}   # and any CP-SAT parameter
    deterministic = True
    work_unit = "CP-SAT deterministic seconds (max_deterministic_time)"
    default_work = 5.0

    @classmethod
    def backend_passthrough(cls) -> frozenset:
        from solvers.status_maps import cpsat_parameter_names

        return cpsat_parameter_names()

    def _solve(self, problem: SequentialPackProblem, options, ctx) -> Raw:
        from ortools.sat.python import cp_model

        check_metric(problem)
        be = dict(options.backend)
        grid = float(be.pop("grid_mm", 1.0))
        hint = be.pop("hint", None)
        want_core = bool(be.pop("explain", True))
        if not grid > 0:
            raise InvalidOptions(f"sequential/cpsat: grid_mm must be positive, got {grid}")
        if hint is not None and not isinstance(hint, SequentialLayout):
            raise InvalidOptions(f"sequential/cpsat: hint must be a SequentialLayout (centres, order), "
                                 f"got {type(hint).__name__}")
        cont = separation_bound_mm(problem)
        extra = {"grid_mm": grid, "separation_bound_mm": cont}
        lo, hi = problem.centre_bounds()
        for i in np.flatnonzero(np.any(hi < lo - 1e-9, axis=1)):
            w, d = problem.sizes[i]
            return Raw(Status.INFEASIBLE, stop_reason=StopReason.PROVEN, extra={**extra, "core": [problem.name(i)]},
                       log=f"{problem.name(i)} ({w:.1f} x {d:.1f} mm) does not fit on the bed "
                           f"({problem.bed_mm[0]:g} x {problem.bed_mm[1]:g} mm, {problem.edge_mm:g} mm edges)")
        # a pair no placement separates (exact, closed form): infeasible, named
        for i in range(problem.n):
            for j in range(i + 1, problem.n):
                why = problem.pair_separable(i, j)
                if why is None:
                    continue
                if isinstance(why, str):
                    return Raw(Status.INFEASIBLE, stop_reason=StopReason.PROVEN, log=why,
                               extra={**extra, "core": [problem.name(i)], "boxes": []})
                msg = (f"{problem.name(i)} and {problem.name(j)} cannot be separated on this bed in either "
                       f"order: head box {why.name!r} ({why.z_min_mm:g} mm above the tip) reaches the one "
                       f"printed first while the other is printed")
                return Raw(Status.INFEASIBLE, stop_reason=StopReason.PROVEN, log=msg,
                           extra={**extra, "core": [problem.name(i), problem.name(j)], "boxes": [why.name]})
        if problem.n == 1:
            return Raw(Status.OPTIMAL, solution=SequentialLayout(lo.copy(), (0,)), bound=0.0,
                       stop_reason=StopReason.PROVEN, extra=extra)
        if hint is None:
            hint = best_greedy(problem, max(1.0, max(problem.bed_mm) / 300))
            extra["hint_objective_mm"] = None if hint is None else problem.objective(hint)
        if hint is not None and problem.n > 3 and not problem.violations(hint):
            # improve the start's positions in its own order first (no tour to choose: quick)
            hint = _improve_in_order(problem, grid, hint, options, be, 0.25 * (ctx.time_left() - 0.1), extra)
        sm = build_sequential_cpsat(problem, grid, hint=hint)
        extra["model_exact"] = sm.exact
        solver = cp_model.CpSolver()
        lines: list[str] = []
        if options.verbose:
            solver.parameters.log_search_progress = True
            solver.parameters.log_to_stdout = False
            solver.log_callback = lines.append
        # keep a share of the budget to prove infeasibility on the relaxed model and explain it
        # (an infeasible plate is usually proven early, leaving the rest)
        main_s = ctx.time_left() - 0.1
        if not sm.fits:
            code = cp_model.INFEASIBLE
        else:
            _params(solver, options, be, main_s * (0.85 if want_core else 0.95))

            class _Cb(cp_model.CpSolverSolutionCallback):
                def on_solution_callback(self_cb):
                    ctx.improve(self_cb.ObjectiveValue() * sm.objective_scale)

            code = solver.Solve(sm.model, _Cb())
            extra.update(conflicts=solver.NumConflicts(), branches=solver.NumBranches())
        status = cpsat_status(code)
        if status == Status.INFEASIBLE:
            proven = sm.exact and sm.fits or _infeasible(problem, grid, options, be, 0.3 * ctx.time_left())
            if proven is not True:
                return Raw(Status.NO_SOLUTION, stop_reason="grid" if proven is False else StopReason.TIME_LIMIT,
                           extra=extra, log=f"infeasible on the {grid:g} mm grid (sizes and gaps rounded up) but "
                                            f"not proven for the real sizes; try a finer grid_mm")
            if want_core:
                info = explain(problem, grid, options, be, ctx.deadline - 0.05, time.perf_counter)
                extra.update(core=info["core"], boxes=info["boxes"])
                return Raw(Status.INFEASIBLE, stop_reason=StopReason.PROVEN, extra=extra, log=info["message"])
            return Raw(Status.INFEASIBLE, stop_reason=StopReason.PROVEN, extra=extra,
                       log="no one-by-one placement exists on this bed")
        if not status.has_solution:
            stop = cpsat_stop(solver, options, StopReason.TIME_LIMIT) if code == cp_model.UNKNOWN else StopReason.ERROR
            if code == cp_model.UNKNOWN and hint is not None and not problem.violations(hint):
                extra["returned_start"] = True
                return Raw(Status.FEASIBLE, solution=hint, bound=min(cont, problem.objective(hint)), stop_reason=stop,
                           extra=extra, log="CP-SAT found no solution in time; returning the column heuristic's start")
            return Raw(status, stop_reason=stop, extra=extra, log="\n".join(lines))
        sol = SequentialLayout(sm.centres(solver), sm.order(solver))
        model_obj = solver.ObjectiveValue() * sm.objective_scale
        model_bound = solver.BestObjectiveBound() * sm.objective_scale
        extra.update(model_objective_mm=model_obj, model_bound_mm=model_bound, path_cut_mm=sm.path_lb_mm)
        obj = problem.objective(sol)
        if hint is not None and not problem.violations(hint) and problem.objective(hint) < obj - 1e-9:
            # the start is better than what the rounded model found (grid rounding, or no
            # improvement in time): keep it
            sol, obj = hint, problem.objective(hint)
            extra["returned_start"] = True
        bound = min(max(cont, model_bound) if sm.exact else cont, obj)
        tol = max(options.rel_gap, 1e-6) * max(1.0, abs(obj))
        proven = obj - bound <= tol
        stop = (StopReason.PROVEN if proven else StopReason.CONVERGED if status == Status.OPTIMAL
                else cpsat_stop(solver, options, StopReason.TIME_LIMIT))
        return Raw(Status.OPTIMAL if proven else Status.FEASIBLE, solution=sol, bound=bound, stop_reason=stop,
                   extra=extra, log="\n".join(lines))


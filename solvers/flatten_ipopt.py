"""``flatten/ipopt``: the thesis' flattening as a CasADi NLP (eq. 4-12..4-15), solved by IPOPT.

Two models (:mod:`formulations.flatten.nlp`), sparse SX with exact sparse derivatives:
``lengths`` (default for disks): the EBF energy over the 2D edge lengths with the 2π
angle-sum equalities at interior vertices (law of cosines), positive lengths and triangle
inequalities (positive areas); the answer is laid out exactly by ripple unfolding.
``coordinates`` (default for patches with holes): the EBF energy over (u, v) with positive-length
and positive-area inequalities (the angle sums, degenerate in coordinates, are implied and
checked at the answer; ``angle_sums: True`` adds them). IPOPT starts from the best available map (``arap`` by default,
itself from a flip-free start). Status: IPOPT's ``return_status`` through
:func:`solvers.status_maps.ipopt_status` (``Solve_Succeeded`` is a *local* optimum, so the
status is ``feasible`` with stop reason ``converged``, never ``optimal``; ``extra["optimality"]`` says so). Non-convergence is reported in the status, the stop
reason and the log. The answer is never worse than the start: if IPOPT ends above the start's
objective or with a violated constraint, the start is returned and the log says so. The EBF
energy does not see the boundary: on real scan patches its optimum can fold a boundary notch over
the patch (flip-free but not injective); with ``keep_boundary_simple`` (default) such an answer
counts as worse than a start whose boundary was simple.
"""

from __future__ import annotations

import numpy as np

from formulations.flatten import FlattenProblem
from formulations.flatten.metrics import boundary_is_simple
from solvers._flatten_common import answer, backend_options, start_uv
from solvers.base import Solver
from solvers.registry import register
from solvers.result import Status, StopReason
from solvers.status_maps import ipopt_status

DEFAULTS = {"start": "arap", "keep_boundary_simple": True, "formulation": "auto", "angle_sums": False, "triangle_margin": 1e-4, "tol": 1e-9, "max_iter": 3000, "area_margin": 1e-4,
            "length_margin": 1e-3, "linear_solver": "mumps"}

_STOP = {"Solve_Succeeded": StopReason.CONVERGED, "Solved_To_Acceptable_Level": StopReason.CONVERGED,
         "Maximum_Iterations_Exceeded": StopReason.ITERATIONS,
         "Maximum_CpuTime_Exceeded": StopReason.TIME_LIMIT, "Maximum_WallTime_Exceeded": StopReason.TIME_LIMIT}


@register("flatten", "ipopt")
class IpoptFlatten(Solver):
    """CasADi NLP (EBF energy, angle sums = 2π, positive lengths and areas) solved by IPOPT."""

    exact = False          # a local NLP method: no global bound
    problems = (FlattenProblem,)
    supports_costs = ("ebf",)
    requires = ("casadi",)
    backend_options = DEFAULTS
    bound_kind = "proven"   # the angle-defect bound of the EBF energy (formulations.flatten.bounds)
    deterministic = True
    work_unit = "IPOPT iterations (max_iter)"

    def _solve(self, problem: FlattenProblem, options, ctx):
        import casadi as ca

        from formulations.flatten.nlp import build_nlp, build_nlp_lengths
        from formulations.flatten.unfold import layout_lengths
        from solvers.flatten_arap import arap_refine

        opts = backend_options(options, DEFAULTS)
        if opts["start"] == "arap":
            uv0, init = start_uv(problem, "auto")
            uv0, *_ = arap_refine(problem, uv0, ctx)
            init = f"arap from {init}"
        else:
            uv0, init = start_uv(problem, opts["start"])
        start_obj = problem.objective(uv0)
        start_ok = not problem.violations(uv0)
        ctx.improve(start_obj)
        ctx.log(f"ipopt: start {init}, objective {start_obj:.6g}, {problem.flips(uv0)} flips")

        form = opts["formulation"]
        if form == "auto":
            form = "coordinates" if problem.n_holes else "lengths"
        if form == "lengths":
            nlp = build_nlp_lengths(problem, length_margin=float(opts["length_margin"]),
                                    triangle_margin=float(opts["triangle_margin"]))
            x0 = problem.lengths_2d(uv0)
        elif form == "coordinates":
            nlp = build_nlp(problem, uv0, angle_sums=bool(opts["angle_sums"]),
                            length_margin=float(opts["length_margin"]), area_margin=float(opts["area_margin"]))
            x0 = np.r_[uv0[:, 0], uv0[:, 1]]
        else:
            from solvers.options import InvalidOptions

            raise InvalidOptions(f"unknown formulation {form!r}; valid: ['auto', 'lengths', 'coordinates']")
        wall = ctx.time_left() - 0.05
        if wall <= 0.05:
            ctx.log("ipopt: no time left after building the model; returning the start")
            return answer(problem, uv0, StopReason.TIME_LIMIT,
                          status=Status.FEASIBLE if start_ok else Status.NO_SOLUTION,
                          extra={"method": "ipopt", "start": init, "returned_start": True,
                                 "start_objective": start_obj, "return_status": "not_run"})
        ip = {"tol": float(opts["tol"]), "max_iter": options.work(int(opts["max_iter"])), "max_wall_time": wall,
              "print_level": 5 if options.verbose else 0, "sb": "yes", "linear_solver": opts["linear_solver"]}
        solver = ca.nlpsol("flatten", "ipopt", {"x": nlp.x, "f": nlp.f, "g": nlp.g},
                           {"ipopt": ip, "print_time": False, "error_on_fail": False})
        sol = solver(x0=x0, lbx=nlp.lbx, ubx=nlp.ubx, lbg=nlp.lbg, ubg=nlp.ubg)
        stats = solver.stats()
        rs = str(stats.get("return_status", "unknown"))
        x = np.asarray(sol["x"]).ravel()
        spread = 0.0
        if form == "lengths":
            uv, spread = layout_lengths(problem, x)
            uv = uv - uv.mean(axis=0)
        else:
            uv = np.stack([x[:problem.n], x[problem.n:]], axis=1)
        g = np.asarray(sol["g"]).ravel()
        viol = float(np.max(np.r_[nlp.lbg - g, g - nlp.ubg, 0.0]))
        extra = {"method": "ipopt", "start": init, "return_status": rs, "iterations": int(stats.get("iter_count", -1)),
                 "start_objective": start_obj, "max_constraint_violation": viol,
                 "optimality": "local (IPOPT KKT point), not global", "n_angle_constraints": nlp.n_angle,
                 "formulation": form, "layout_spread_mm": spread}
        status = ipopt_status(rs)
        stop = _STOP.get(rs, StopReason.ERROR if status == Status.ERROR else rs)
        log = f"IPOPT {rs} after {extra['iterations']} iterations, max constraint violation {viol:.2e}"
        obj = problem.objective(uv) if np.all(np.isfinite(uv)) else np.inf
        worse = (not np.isfinite(obj)) or obj > start_obj or (start_ok and problem.violations(uv))
        if not worse and opts["keep_boundary_simple"]:
            folded = [i for i, lp in enumerate(problem.boundary)
                      if boundary_is_simple(uv0, lp) and not boundary_is_simple(uv, lp)]
            if folded:
                worse = True
                log += f"; the EBF optimum folds boundary loop {folded[0]} over the patch"
        if worse:
            extra["returned_start"] = True
            log += f"; IPOPT ended at objective {obj:.6g} (start {start_obj:.6g}) or infeasible: returning the start"
            uv = uv0
            status = Status.FEASIBLE if start_ok else Status.NO_SOLUTION
            stop = "returned_start"
        else:
            extra["returned_start"] = False
            ctx.improve(obj)
        return answer(problem, uv, stop, status=status, extra=extra, log=log)

"""``tsp/dfj``: Dantzig-Fulkerson-Johnson with lazy subtour elimination (OR-Tools + SCIP).

1. (symmetric costs) LP phase: solve the degree-2 LP relaxation with GLOP and add the subtour
   cuts it violates -- connected components of the support graph, then Gomory-Hu minimum cuts
   below 2 -- until none is violated. These cuts make the MIP's root bound close to the
   Held-Karp bound, so step 2 needs few rounds.
2. MIP loop: solve the relaxation (degree constraints + cuts so far) as a MIP with SCIP; if its
   integer solution is one tour it is optimal for the TSP, otherwise add a cut for each of its
   subtours and solve again. Each relaxation's optimum is a valid lower bound; the subtours
   patched into a tour give the incumbent, passed to SCIP as a hint.

Stops at the time limit with the best patched tour (FEASIBLE) and the best bound proven so far.
Backend options: ``lp_cuts`` (bool, default True), ``mip`` (pywraplp backend, default "SCIP"),
``scip_params`` (SCIP settings "name = value; ...", default: Gomory and aggregation cuts off).
"""

from __future__ import annotations

import math

from formulations.tsp.dfj import (
                                  add_blossom_cut,
                                  add_cut,
                                  add_subtour_cut,
                                  blossoms,
                                  build_dfj,
                                  components,
                                  integer_edges,
                                  min_cut_sets,
)
from formulations.tsp.model_data import (
                                         BuildTimeout,
                                         arc_data,
                                         cycles_of,
                                         successors_from_edges,
                                         tour_from_successors,
)
from formulations.tsp.problem import TourProblem
from solvers._tsp_exact import (
                                DECODE_MARGIN_S,
                                backend_options,
                                cycle_cost,
                                integer_bound,
                                nearest_neighbour,
                                patch_subtours,
)
from solvers.base import Raw, Solver
from solvers.options import InvalidOptions
from solvers.registry import register
from solvers.result import Status, StopReason

# SCIP's Gomory and aggregation (c-MIR) cuts cost more than they help once the LP phase has
# added subtour and blossom cuts: measured CPU time to prove pr76 drops from 18.5 s to 9.2 s,
# kroB100 from 5.3 s to 4.3 s (zero-half cuts, by contrast, help pr76 and stay on)
_SCIP_PARAMS = "separating/gomory/freq = -1; separating/aggregation/freq = -1"
#: subtour cuts added per LP round (the smallest sets: fewest terms, usually the most useful)
_MAX_CUTS_PER_ROUND = 60
_DEFAULTS = {"lp_cuts": True, "mip": "SCIP", "scip_params": _SCIP_PARAMS}


def _succ_of(model, data):
    """Successor array of the model's integer solution (any number of cycles)."""
    import numpy as np

    chosen = integer_edges(model)
    succ = np.full(data.n_nodes, -1, dtype=np.int64)
    if model.directed:
        for i, j in chosen:
            succ[i] = j
        return succ if np.array_equal(np.sort(succ), np.arange(data.n_nodes)) else None
    whole = successors_from_edges(data, chosen)
    if whole is not None:
        return whole
    nbr: list[list[int]] = [[] for _ in range(data.n_nodes)]
    for i, j in chosen:
        nbr[i].append(j)
        nbr[j].append(i)
    if any(len(v) != 2 for v in nbr):
        return None  # not a 2-regular graph: the backend's values are not a solution
    for s in range(data.n_nodes):  # orient each subtour
        if succ[s] >= 0:
            continue
        prev, cur = s, nbr[s][0]
        succ[s] = cur
        while cur != s:
            a, b = nbr[cur]
            step = b if a == prev else a
            succ[cur] = step
            prev, cur = cur, step
    return succ


@register("tsp", "dfj")
class DfjTsp(Solver):
    """DFJ model with lazy subtour cuts (OR-Tools pywraplp + SCIP); proves optimality at 100 cities."""

    exact = True
    problems = (TourProblem,)
    supports_costs = ("euclidean", "manhattan", "chebyshev", "euc_2d", "ceil_2d", "att", "geo", "matrix",
                      "callable")
    requires = ("ortools",)
    backend_options = _DEFAULTS
    deterministic = True
    max_nodes = 1000

    def _solve(self, problem, options, ctx):
        from ortools.linear_solver import pywraplp

        opts = backend_options(options, _DEFAULTS, "dfj")
        data = arc_data(problem, max_nodes=self.max_nodes, model="dfj")
        best_bound = -math.inf
        incumbent, inc_cost = None, math.inf

        def offer(succ):
            nonlocal incumbent, inc_cost
            if succ is None:
                return
            c = cycle_cost(data, succ)
            if c < inc_cost - 1e-12:
                incumbent, inc_cost = succ.copy(), c
                ctx.improve(problem.objective(tour_from_successors(data, succ)))

        offer(nearest_neighbour(data))
        cuts: list = []
        lp = None
        if opts["lp_cuts"] and data.symmetric and data.n_nodes >= 3:
            try:
                lp = build_dfj(data, backend="GLOP", integer=False, deadline=ctx.deadline)
            except BuildTimeout:
                ctx.log("dfj: no time left to build the LP")
        if lp is not None:
            rounds = 0
            while ctx.time_left() > 0.3 * options.time_limit_s:
                lp.solver.SetTimeLimit(int(1000 * max(ctx.time_left(), 0.01)))
                if lp.solver.Solve() != pywraplp.Solver.OPTIMAL:
                    break
                best_bound = max(best_bound, lp.solver.Objective().Value())
                vals = lp.values()
                comps = components(data.n_nodes, vals)
                sets = comps if len(comps) > 1 else min_cut_sets(
                    data.n_nodes, vals, deadline=ctx.deadline - 0.3 * options.time_limit_s)
                sets = sorted(sets, key=len)[:_MAX_CUTS_PER_ROUND]
                combs = blossoms(data.n_nodes, vals) if len(comps) == 1 else []
                if not sets and not combs:
                    break
                for s in sets:
                    add_subtour_cut(lp, s)
                for handle, teeth in combs:
                    add_blossom_cut(lp, handle, teeth)
                rounds += 1
            cuts = list(lp.cuts)
            ctx.log(f"dfj: LP phase {rounds} rounds, {len(cuts)} cuts, LP bound {best_bound:.6g}")

        def new_mip(cut_list):
            try:
                m = build_dfj(data, backend=opts["mip"], integer=True, deadline=ctx.deadline)
            except BuildTimeout:
                ctx.log("dfj: no time left to build the MIP")
                return None
            for c in cut_list:
                if ctx.expired():
                    break  # a weaker relaxation is still a relaxation; the loop will stop anyway
                add_cut(m, c)
            if m.solver.SolverVersion().startswith("SCIP"):
                text = opts["scip_params"].replace(";", "\n")
                if data.integer:  # integer costs: a gap below 1 already proves the integer optimum
                    text += "\nlimits/absgap = 0.999"
                if not m.solver.SetSolverSpecificParametersAsString(text + "\n"):
                    raise InvalidOptions(f"tsp/dfj: SCIP rejected the parameters {opts['scip_params']!r}")
            return m

        mip = new_mip(cuts)
        params = pywraplp.MPSolverParameters()
        params.SetDoubleParam(params.RELATIVE_MIP_GAP, float(options.rel_gap))
        status, stop, rounds, retried = Status.NO_SOLUTION, StopReason.TIME_LIMIT, 0, False
        ok = (pywraplp.Solver.OPTIMAL, pywraplp.Solver.FEASIBLE)
        while mip is not None:
            left = ctx.time_left() - DECODE_MARGIN_S
            if left <= 0:
                break
            mip.solver.SetTimeLimit(max(1, int(1000 * left)))
            if incumbent is not None:
                hint = _hint(mip, data, incumbent)
                mip.solver.SetHint(list(hint), list(hint.values()))
            code = mip.solver.Solve(params)
            rounds += 1
            succ = _succ_of(mip, data) if code in ok else None
            if code in ok and succ is None or code == pywraplp.Solver.ABNORMAL:
                if retried:
                    stop = StopReason.ERROR
                    break
                # SCIP re-solves of a modified model have been seen to fail ("No memory");
                # a fresh model with the same cuts is the same relaxation
                ctx.log(f"dfj: backend failed in round {rounds}; rebuilding the model once")
                mip, retried = new_mip(list(mip.cuts)), True
                continue
            if code == pywraplp.Solver.INFEASIBLE:
                status, stop = Status.INFEASIBLE, StopReason.PROVEN
                break
            if code not in ok:  # NOT_SOLVED: the time limit came first
                break
            bb = mip.solver.Objective().BestBound()
            if math.isfinite(bb):  # the relaxation's bound is a bound of the TSP
                best_bound = max(best_bound, bb)
            cyc = cycles_of(succ)
            if len(cyc) == 1:
                offer(succ)
                if code == pywraplp.Solver.OPTIMAL:
                    status = Status.OPTIMAL
                    stop = StopReason.PROVEN if options.rel_gap == 0 else StopReason.GAP
                    incumbent, inc_cost = succ, cycle_cost(data, succ)
                break
            offer(patch_subtours(data, succ))
            if code != pywraplp.Solver.OPTIMAL:
                break  # the relaxation ran out of time
            for c in cyc:
                add_subtour_cut(mip, c)
        n_cuts = len(mip.cuts) if mip is not None else len(cuts)
        ctx.log(f"dfj: {rounds} MIP rounds, {n_cuts} cuts in all")
        bound = None
        if math.isfinite(best_bound):
            bound = integer_bound(best_bound, data)
            if incumbent is not None:
                bound = min(bound, inc_cost)  # numerical noise of the backend, never above the tour
        if status == Status.INFEASIBLE:
            return Raw(Status.INFEASIBLE, stop_reason=stop, extra={"rounds": rounds})
        if incumbent is None and stop == StopReason.ERROR:
            return Raw(Status.ERROR, stop_reason=stop, extra={"rounds": rounds})
        if incumbent is None:
            return Raw(Status.NO_SOLUTION, bound=bound, stop_reason=stop, extra={"rounds": rounds})
        if status != Status.OPTIMAL:
            status = Status.FEASIBLE
            if bound is not None and inc_cost - bound <= max(options.rel_gap, 1e-9) * abs(inc_cost):
                status, stop = Status.OPTIMAL, StopReason.GAP  # the bound closed the gap anyway
        return Raw(status, solution=tour_from_successors(data, incumbent), bound=bound,
                   stop_reason=stop, extra={"rounds": rounds, "cuts": n_cuts,
                                            "symmetric": data.symmetric})


def _hint(model, data, succ) -> dict:
    """Variable -> value of a tour, for SCIP's start solution."""
    chosen = set()
    for i in range(data.n_nodes):
        j = int(succ[i])
        chosen.add((i, j) if model.directed else (min(i, j), max(i, j)))
    return {var: (1.0 if key in chosen else 0.0) for key, var in model.x.items()}

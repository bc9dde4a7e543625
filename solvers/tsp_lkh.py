"""``tsp/lkh``: LKH-3 (Helsgaun) through the ``elkai`` package (optional extra ``lkh``), run in
a spawned child process: a crash inside it becomes an ERROR Result, and the child is killed
at the deadline (then NO_SOLUTION, stop_reason ``time_limit``; LKH gives no partial answer).

Two encodings of the instance:
- coordinates (any size, memory linear): EUC_2D/CEIL_2D/ATT/GEO exactly as TSPLIB; float
  euclidean/manhattan/chebyshev (2D or 3D) as EUC/MAN/MAX with the coordinates scaled so the
  bounding box spans 10^7 units (LKH's integer costs; the objective is recomputed anyway).
  Used for closed tours, and for open paths above ``MATRIX_MAX_NODES`` nodes: then the closed
  tour is cut at its longest edge (fixed start/end: at the longer edge there; both ends fixed
  is refused at that size).
- a full matrix (explicit matrices, callables, and open paths up to ``MATRIX_MAX_NODES``):
  integer costs (float costs scaled to at most 10^6), open ends through a dummy node whose arcs
  cost 0 to an allowed end and ``4 max + 1`` to the other nodes (more than any reconnection
  could save, so the dummy sits next to the fixed ends); asymmetric costs as ATSP.
  (elkai's LKH crashes on FIXED_EDGES_SECTION, hence the dummy costs.)

LKH's own TIME_LIMIT (CPU seconds, counted after its preprocessing) is set to 80 % of the
budget minus a margin for the child's start (50 % above 1,000 nodes), so that it usually
returns its best tour before the child is killed (on a loaded machine CPU time runs slower
than the wall clock). Above 2,000 nodes the candidate sets come from POPMUSIC with a short
ascent (INITIAL_PERIOD 100): the default ascent is quadratic.

Backend keys: ``runs`` (LKH RUNS, default 1), ``max_trials`` (default n), ``params`` (a dict
of extra LKH parameters, e.g. {"MAX_CANDIDATES": 5}).
"""

from __future__ import annotations

import numpy as np

from formulations.errors import Unsupported
from formulations.tsp import TourProblem
from solvers._child import run_in_child
from solvers.base import Raw, Solver
from solvers.registry import register
from solvers.result import Status, StopReason

MATRIX_MAX_NODES = 1500
_COORD_TYPES = {("euc_2d", 2): "EUC_2D", ("ceil_2d", 2): "CEIL_2D", ("att", 2): "ATT",
                ("geo", 2): "GEO", ("euclidean", 2): "EUC_2D", ("euclidean", 3): "EUC_3D",
                ("manhattan", 2): "MAN_2D", ("manhattan", 3): "MAN_3D", ("chebyshev", 2): "MAX_2D",
                ("chebyshev", 3): "MAX_3D"}


def lkh_solve(params: str, problem: str) -> list[int]:
    """Run LKH on a TSPLIB problem text (in the child); 0-based tour, first not repeated."""
    from elkai import _elkai

    tour = _elkai.solve_problem(params, problem)
    return [int(v) - 1 for v in tour]


def _coords_text(problem: TourProblem, kind: str) -> str:
    pts = np.asarray(problem.points, dtype=float)
    if problem.metric in ("euclidean", "manhattan", "chebyshev"):
        span = float(np.max(pts.max(axis=0) - pts.min(axis=0)))
        pts = (pts - pts.min(axis=0)) * (1e7 / span if span > 0 else 1.0)
    fmt = "%.17g" if problem.metric in ("geo", "att", "euc_2d", "ceil_2d") else "%.3f"
    rows = "\n".join(f"{i + 1} " + " ".join(fmt % v for v in p) for i, p in enumerate(pts))
    return (f"TYPE : TSP\nDIMENSION : {problem.n}\nEDGE_WEIGHT_TYPE : {kind}\n"
            f"NODE_COORD_SECTION\n{rows}\nEOF\n")


def _matrix_text(C: np.ndarray) -> str:
    sym = bool(np.array_equal(C, C.T))
    rows = "\n".join(" ".join(map(str, r)) for r in C.tolist())
    return (f"TYPE : {'TSP' if sym else 'ATSP'}\nDIMENSION : {C.shape[0]}\nEDGE_WEIGHT_TYPE : EXPLICIT\n"
            f"EDGE_WEIGHT_FORMAT : FULL_MATRIX\nEDGE_WEIGHT_SECTION\n{rows}\nEOF\n")


def _cut(problem: TourProblem, cyc: np.ndarray) -> np.ndarray:
    """An open path from a closed cycle: cut where the problem's ends allow, at the longest arc."""
    cyc = np.asarray(cyc, dtype=np.int64)
    n = cyc.size
    s, e = problem.start, problem.end
    nxt = np.roll(cyc, -1)
    arcs = problem.pair_cost(cyc, nxt)
    if s is not None or e is not None:
        v = s if s is not None else e
        i = int(np.flatnonzero(cyc == v)[0])
        k = i if arcs[i] >= arcs[(i - 1) % n] else (i - 1) % n
    else:
        k = int(np.argmax(arcs))
    path = np.roll(cyc, -(k + 1))  # starts after the cut arc
    if s is not None and path[0] != s:
        path = path[::-1]
    if e is not None and path[-1] != e:
        path = path[::-1]
    return path


@register("tsp", "lkh")
class LkhTSP(Solver):
    """LKH-3 via elkai, in a child process (crash -> error Result, killed at the deadline)."""

    exact = False
    problems = (TourProblem,)
    supports_costs = ("euclidean", "manhattan", "chebyshev", "euc_2d", "ceil_2d", "att", "geo",
                      "matrix", "callable")
    requires = ("elkai",)
    backend_options = {"runs": 1, "max_trials": None, "params": {}}   # None: n trials
    deterministic = True
    work_unit = "LKH trials per run (MAX_TRIALS)"

    def _solve(self, problem: TourProblem, options, ctx) -> Raw:
        n = problem.n
        if n < 3:
            tour = np.arange(n) if problem.start in (None, 0) else np.array([1, 0])
            return Raw(Status.FEASIBLE, solution=tour, stop_reason=StopReason.CONVERGED)
        s, e = problem.start, problem.end
        runs = int(options.backend.get("runs", 1))
        # LKH's TIME_LIMIT starts after its preprocessing (the ascent), which takes a good part
        # of the budget on large instances: keep a share of the budget for it
        left = ctx.time_left()
        search_s = max(0.1, (left - min(1.0, 0.3 * left)) * (0.5 if n > 1000 else 0.8))
        params = {"RUNS": runs, "SEED": options.seed + 1, "TRACE_LEVEL": 0,
                  "MAX_TRIALS": options.work(int(options.backend.get("max_trials", n))),
                  "TIME_LIMIT": round(search_s, 3), "TOTAL_TIME_LIMIT": round(search_s, 3)}
        if n > 2000:  # the default subgradient ascent is quadratic: shorten it
            params.update({"INITIAL_PERIOD": 100, "CANDIDATE_SET_TYPE": "POPMUSIC"})
        params.update(options.backend.get("params", {}))
        kind = None
        if problem.points is not None and isinstance(problem.metric, str):
            kind = _COORD_TYPES.get((problem.metric, problem.points.shape[1]))
        dummy = False
        use_coords = kind is not None and (problem.closed or n > MATRIX_MAX_NODES)
        if use_coords:
            if not problem.closed and s is not None and e is not None:
                raise Unsupported(f"tsp/lkh: an open path with both ends fixed is limited to "
                                  f"{MATRIX_MAX_NODES} nodes (got {n})")
            text = _coords_text(problem, kind)
        else:
            if n > MATRIX_MAX_NODES and kind is None:
                raise Unsupported(f"tsp/lkh passes a {problem.metric_name} cost as a full matrix, "
                                  f"limited to {MATRIX_MAX_NODES} nodes (got {n})")
            D = problem.dist_matrix()
            if problem.integer_costs:
                C = np.rint(D).astype(np.int64)
            else:
                top = float(np.max(np.abs(D)))
                C = np.rint(D * (1e6 / top if top > 0 else 1.0)).astype(np.int64)
            if not problem.closed:
                big = 4 * int(np.abs(C).max()) + 1
                sym = bool(np.array_equal(C, C.T))
                first = np.zeros(n, dtype=np.int64) if s is None else np.full(n, big)
                last = np.zeros(n, dtype=np.int64) if e is None else np.full(n, big)
                if s is not None:
                    first[s] = 0
                if e is not None:
                    last[e] = 0
                if sym:  # keep it symmetric: the dummy's two arcs are interchangeable
                    ends = [v for v in (s, e) if v is not None]
                    first = np.zeros(n, dtype=np.int64) if not ends else np.full(n, big)
                    first[ends] = 0
                    last = first
                C = np.pad(C, ((0, 1), (0, 1)))  # dummy node n
                C[n, :n], C[:n, n] = first, last
                dummy = True
            text = _matrix_text(C)
        ptext = "PROBLEM_FILE = :stdin:\n" + "".join(f"{k} = {v}\n" for k, v in params.items())
        ctx.log(f"LKH {'coordinates ' + kind if use_coords else 'matrix'}, n={n}, {params}")
        out = run_in_child(lkh_solve, (ptext, text), timeout_s=max(0.0, ctx.time_left()))
        if out.kind == "timeout":
            return Raw(Status.NO_SOLUTION, stop_reason=StopReason.TIME_LIMIT, log=out.message)
        if out.kind != "ok":
            return Raw(Status.ERROR, stop_reason=StopReason.ERROR, log=f"LKH {out.kind}: {out.message}")
        cyc = np.array(out.value, dtype=np.int64)
        size = n + 1 if dummy else n
        if cyc.size != size or not np.array_equal(np.sort(cyc), np.arange(size)):
            # LKH hit its own time limit before it had a tour (it then returns an empty one)
            return Raw(Status.NO_SOLUTION, stop_reason=StopReason.TIME_LIMIT,
                       log=f"LKH returned {cyc.size} nodes for {size} (out of time)")
        if dummy:
            k = int(np.flatnonzero(cyc == n)[0])
            path = np.r_[cyc[k + 1:], cyc[:k]]
            if (s is not None and path[0] != s) or (e is not None and path[-1] != e):
                path = path[::-1]
            tour = path
        elif problem.closed:
            anchor = 0 if s is None else s
            tour = np.roll(cyc, -int(np.flatnonzero(cyc == anchor)[0]))
        else:
            tour = _cut(problem, cyc)
        ctx.improve(problem.objective(tour))
        stop = StopReason.TIME_LIMIT if out.wall_s >= params["TOTAL_TIME_LIMIT"] else \
            StopReason.WORK_LIMIT if options.work_limit is not None else StopReason.ITERATIONS
        return Raw(Status.FEASIBLE, solution=tour, stop_reason=stop, extra={"lkh_wall_s": out.wall_s})

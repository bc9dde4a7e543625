"""Global orientation by branch and bound over spherical triangles (``orient/bnb``).

The sphere of up directions starts as the 20 faces of an icosahedron; a triangle is bounded
by the cap around it (centre: its normalised centroid; radius: the largest angle to a corner)
with :func:`formulations.orient.bounds.objective_lower_bound`, and split into four at its
edge midpoints. The incumbent is evaluated through the problem's own
``evaluate_many`` (the face-down candidates first, then each triangle's centre and corners),
so the answer is always the formulation's objective; the search keeps the triangles with the
least bounds first and drops any whose bound is within the tolerance of the incumbent.

It stops when incumbent - least open bound <= tol (``rel_tol`` x max(|incumbent|, scale),
``scale`` a millionth of total area x size; ``rel_tol`` is ``max(options.rel_gap, backend
rel_tol)``, default 1e-3), with that bound: status ``optimal`` when the gap is within
``options.rel_gap`` (or 1e-6), else ``feasible`` with stop reason ``tolerance`` (the answer is
then within the stated tolerance of the global optimum, and the bound says how close). Triangles smaller than
``min_radius_rad`` (default 1e-4) are not split (their bound stays in the final bound); at the
work limit (nodes) or the time limit it returns ``feasible`` with the least open bound.

Each bounded cap's centre is also evaluated, and a bound above the objective there is a
broken derivation (the formulation's objective changed without its bound): the run ends in
``error`` rather than certify anything.
"""

from __future__ import annotations

import heapq

import numpy as np

from formulations.orient.bounds import BOUNDED_OBJECTIVES, cap_geometry, objective_lower_bound
from formulations.orient.problem import OrientProblem, unit
from solvers.base import Raw, Solver
from solvers.registry import register
from solvers.result import Status, StopReason

_DEFAULTS = {"rel_tol": 1e-3, "min_radius_rad": 1e-4, "batch": 32}


def icosahedron() -> tuple[np.ndarray, np.ndarray]:
    """(12, 3) unit vertices and (20, 3) faces of the regular icosahedron."""
    t = (1 + 5 ** 0.5) / 2
    v = unit(np.array([[-1, t, 0], [1, t, 0], [-1, -t, 0], [1, -t, 0], [0, -1, t], [0, 1, t],
                       [0, -1, -t], [0, 1, -t], [t, 0, -1], [t, 0, 1], [-t, 0, -1], [-t, 0, 1]], float))
    f = np.array([[0, 11, 5], [0, 5, 1], [0, 1, 7], [0, 7, 10], [0, 10, 11], [1, 5, 9], [5, 11, 4],
                  [11, 10, 2], [10, 7, 6], [7, 1, 8], [3, 9, 4], [3, 4, 2], [3, 2, 6], [3, 6, 8],
                  [3, 8, 9], [4, 9, 5], [2, 4, 11], [6, 2, 10], [8, 6, 7], [9, 8, 1]])
    return v, f


def caps(tris: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(k, 3, 3) spherical triangles -> (k, 3) centres and (k,) angular radii covering them."""
    c = unit(tris.sum(axis=1))
    cosang = np.clip(np.einsum("kij,kj->ki", tris, c), -1.0, 1.0)
    return c, np.arccos(cosang.min(axis=1)) * (1 + 1e-9) + 1e-12


def split(tri: np.ndarray) -> np.ndarray:
    """One spherical triangle (3, 3) -> its four children (4, 3, 3)."""
    a, b, c = tri
    ab, bc, ca = unit(a + b), unit(b + c), unit(c + a)
    return np.array([[a, ab, ca], [ab, b, bc], [ca, bc, c], [ab, bc, ca]])


@register("orient", "bnb")
class BranchAndBoundOrient(Solver):
    """global branch and bound over spherical triangles of up directions (certified bound)"""

    exact = True
    problems = (OrientProblem,)
    # the objectives whose bounds are derived (formulations.orient.bounds): face-by-face sums;
    # "robust" and "support_area" (support landing on the part, a footing, slicing) and callables
    # have none
    supports_costs = BOUNDED_OBJECTIVES
    requires = ()
    deterministic = True
    work_unit = "branch-and-bound nodes (triangles bounded)"
    default_work = 20_000
    backend_options = _DEFAULTS

    def _solve(self, problem: OrientProblem, options, ctx) -> Raw:
        from formulations.errors import Unsupported

        if callable(problem.objective_name):
            raise Unsupported("orient/bnb bounds the built-in objectives only "
                              f"({', '.join(BOUNDED_OBJECTIVES)}); a callable cost has no derived bound")
        opts = options.backend_over(_DEFAULTS, "orient/bnb")
        rel_tol = max(float(options.rel_gap), float(opts["rel_tol"]))
        r_min = float(opts["min_radius_rad"])
        batch = max(1, int(opts["batch"]))
        max_nodes = options.work(None)
        geo = cap_geometry(problem)
        scale = 1e-6 * problem.total_area_mm2 * problem.size_mm

        # incumbent: the face-down candidates and the pose the file came in
        starts = unit(np.vstack([[0.0, 0.0, 1.0], problem.candidate_directions()]))
        vals = problem.evaluate_many(starts)
        k = int(np.argmin(vals))
        best_u, best_v = starts[k].copy(), float(vals[k])
        ctx.improve(best_v)

        def tol() -> float:
            return rel_tol * max(abs(best_v), scale)

        v, f = icosahedron()
        tris = v[f]
        heap: list = []
        frozen: list[float] = []     # bounds of triangles too small to split
        pruned = [np.inf]            # least bound of the triangles dropped (>= incumbent - tol then)
        nodes, counter, stop = 0, 0, StopReason.PROVEN
        bad = None

        def push(children: np.ndarray, corners: bool = False) -> None:
            nonlocal best_u, best_v, nodes, counter, bad
            c, r = caps(children)
            lb = objective_lower_bound(problem, c, r, geo)
            pts = np.concatenate([c, children.reshape(-1, 3)]) if corners else c
            pv = problem.evaluate_many(pts)
            nodes += len(children)
            cv = pv[:len(c)]
            wrong = lb > cv + 1e-9 * max(1.0, float(np.max(np.abs(cv))))
            if np.any(wrong):
                j = int(np.flatnonzero(wrong)[0])
                bad = (c[j], float(lb[j]), float(cv[j]))
            j = int(np.argmin(pv))
            if pv[j] < best_v:
                best_u, best_v = pts[j].copy(), float(pv[j])
                ctx.improve(best_v)
            for i in range(len(children)):
                if lb[i] >= best_v - tol():
                    pruned[0] = min(pruned[0], float(lb[i]))
                    continue                       # cannot hold anything better than tol
                if r[i] < r_min:
                    frozen.append(float(lb[i]))
                    continue
                counter += 1
                heapq.heappush(heap, (float(lb[i]), counter, children[i]))

        push(tris, corners=True)
        while heap and bad is None:
            if heap[0][0] >= best_v - tol():
                break
            if max_nodes is not None and nodes >= max_nodes:
                stop = StopReason.WORK_LIMIT
                break
            if ctx.expired():
                stop = StopReason.TIME_LIMIT
                break
            take = [heapq.heappop(heap) for _ in range(min(batch, len(heap)))]
            push(np.concatenate([split(t[2]) for t in take]))
        if bad is not None:
            u, lb, val = bad
            return Raw(Status.ERROR, stop_reason=StopReason.ERROR,
                       log=f"orient/bnb: bound {lb:.9g} above the objective {val:.9g} at {np.round(u, 6).tolist()}; "
                           "the objective changed without its bound (formulations.orient.bounds)")
        bound = min([best_v, pruned[0]] + [h[0] for h in heap] + frozen)
        extra = {"nodes": nodes, "open": len(heap), "unsplit": len(frozen), "rel_tol": rel_tol}
        if best_v - bound <= tol() and stop == StopReason.PROVEN:
            proven = best_v - bound <= max(float(options.rel_gap), 1e-6) * max(abs(best_v), scale)
            return Raw(Status.OPTIMAL if proven else Status.FEASIBLE, solution=best_u, bound=bound,
                       stop_reason=StopReason.PROVEN if proven else "tolerance", extra=extra)
        if stop == StopReason.PROVEN:
            stop = "min_radius"                    # every open triangle below min_radius_rad
        return Raw(Status.FEASIBLE, solution=best_u, bound=bound, stop_reason=stop, extra=extra)

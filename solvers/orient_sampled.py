"""Orientation by candidate directions + local refinement (``orient/sampled``).

Candidates: the up directions that put each large flat region of the mesh, or of its convex
hull, on the bed (area-clustered face normals), then a Fibonacci sampling of the sphere, and
the pose the file came in. All are scored at once (vectorised); the best few are refined by
scipy's Nelder-Mead on the sphere. With an expensive objective (``support_area``) the scoring and
refinement use the problem's screening objective, and the ``final`` best distinct poses found
(refined ones first) are ranked by the objective itself. The face-normal candidates make the answer independent of
the pose the file came in; the sphere sampling covers parts without flat faces.
"""

from __future__ import annotations

import numpy as np

from formulations.orient.problem import OrientProblem, fibonacci_sphere, unit
from solvers._orient_common import refine
from solvers.base import Raw, Solver
from solvers.registry import register
from solvers.result import Status, StopReason


@register("orient", "sampled")
class SampledOrient(Solver):
    """candidate directions (face-normal clusters + sphere) and Nelder-Mead refinement"""

    exact = False
    problems = (OrientProblem,)
    supports_costs = ("callable",)
    requires = ("scipy",)
    backend_options = {"sphere_samples": None, "refine": None,   # None: 250 / 3 (150 / 2 beyond 10k faces)
                       "final": 6}                             # distinct best poses re-ranked by the objective
    deterministic = True
    work_unit = "refinement evaluations (after the candidates)"

    def _solve(self, problem: OrientProblem, options, ctx) -> Raw:
        be = options.backend
        big = len(problem.normals) > 10_000   # fewer samples: the face candidates carry big meshes
        n_sphere = int(be.get("sphere_samples", 150 if big else 250))
        n_refine = int(be.get("refine", 2 if big else 3))
        cands = np.vstack([[0.0, 0.0, 1.0], problem.candidate_directions(), fibonacci_sphere(n_sphere)])
        cands = unit(cands)
        vals = problem.screen_many(cands)
        order = np.argsort(vals, kind="stable")
        best_u, best_v = cands[order[0]], float(vals[order[0]])
        if not problem.expensive:
            ctx.improve(best_v)
        evals = len(cands)
        refined = []
        stop = StopReason.CONVERGED
        budget = options.work()
        for k in order[:n_refine]:
            if budget is not None and evals - len(cands) >= budget:
                stop = StopReason.WORK_LIMIT
                break
            if ctx.expired():
                stop = StopReason.TIME_LIMIT
                break
            cap = 80 if budget is None else max(1, min(80, budget - (evals - len(cands))))
            u, v, ne = refine(problem, cands[k], ctx, max_evals=cap)
            evals += ne
            refined.append(u)
            # keep a refined pose only when strictly better: ties keep the flat-face candidate
            if v < best_v - 1e-9 * max(1.0, abs(best_v)):
                best_u, best_v = u, v
                if not problem.expensive:
                    ctx.improve(v)
        extra = {"evaluations": evals, "candidates": len(cands)}
        if problem.expensive:
            n_final = int(be.get("final", 6))
            finals = _distinct([best_u, *refined, *cands[order]], n_final)
            fv = problem.evaluate_many(finals)
            j = int(np.argmin(fv))
            best_u = finals[j]
            ctx.improve(float(fv[j]))
            extra["final_candidates"] = len(finals)
        return Raw(Status.FEASIBLE, solution=np.asarray(best_u, float), stop_reason=stop, extra=extra)


def _distinct(ups, n: int, min_deg: float = 5.0) -> np.ndarray:
    """The first ``n`` of ``ups`` at least ``min_deg`` apart, in order."""
    c = np.cos(np.deg2rad(min_deg))
    out: list[np.ndarray] = []
    for u in ups:
        u = unit(u)
        if all(float(u @ w) < c for w in out):
            out.append(u)
            if len(out) == n:
                break
    return np.array(out)

"""``flatten/spring``: the thesis pipeline (§4.2), implemented faithfully as the baseline.

1. Conformal unfolding (eq. 4-3..4-10): a seed triangle (the one nearest the patch's centroid)
   is laid in the plane isometrically; the others follow in breadth-first (ripple) order, each
   attached to an edge of its already placed parent by the similarity that maps its own edge
   onto the parent's (angles kept). Every triangle carries its own 2D copy of its vertices.
2. Vertex averaging (eq. 4-11): a vertex with several 2D copies gets their mean.
3. Spring-mass relaxation (eq. 4-16): t_i ← t_i + Σ_j w_e (L_ij − |t_i t_j|) n_ij, with n_ij the
   unit vector from t_j to t_i and a step 1/(2·degree) per vertex (Jacobi), until the largest
   update is below ε·(mean edge length). A step guard never lets a positively oriented triangle
   flip or collapse: the moves of its vertices are halved (and finally frozen) instead.
   Triangles already flipped by the averaging may unflip; any left are reported (the base class
   turns them into NO_SOLUTION, ``extra["flips"]`` counts them).
"""

from __future__ import annotations

import numpy as np

from formulations.flatten import FlattenProblem
from formulations.flatten import topology as topo
from formulations.flatten.unfold import average_copies, ripple_unfold
from solvers._flatten_common import answer, backend_options
from solvers._work import work_stop
from solvers.base import Solver
from solvers.registry import register
from solvers.result import StopReason

DEFAULTS = {"epsilon": 1e-6, "max_iterations": 200000, "damping": 0.5}


def spring_relax(problem: FlattenProblem, uv: np.ndarray, ctx, *, epsilon: float, max_iterations: int,
                 damping: float) -> tuple[np.ndarray, str, int]:
    """Eq. 4-16 with the flip guard; returns (uv, stop_reason, iterations)."""
    e = problem.edges
    L, w = problem.lengths_3d, problem.edge_weights
    faces = problem.faces
    deg = np.bincount(e.ravel(), minlength=problem.n).astype(float)
    step_w = damping / (deg * np.max(w))
    tol_move = epsilon * float(L.mean())
    area_tol = 1e-10 * problem.areas_3d
    uv = np.array(uv, dtype=float, copy=True)
    area = topo.signed_areas_2d(uv, faces)
    stop, it = StopReason.ITERATIONS, 0
    while it < max_iterations:
        if it % 64 == 0:
            if ctx.expired():
                stop = StopReason.TIME_LIMIT
                break
            if it % 1024 == 0:
                ctx.improve(problem.ebf_energy(uv))
        d = uv[e[:, 0]] - uv[e[:, 1]]
        length = np.linalg.norm(d, axis=1)
        push = (w * (L - length) / np.maximum(length, 1e-300))[:, None] * d   # along n_ij for i = e[:, 0]
        force = np.zeros_like(uv)
        np.add.at(force, e[:, 0], push)
        np.add.at(force, e[:, 1], -push)
        move = step_w[:, None] * force
        scale = np.ones(problem.n)
        ok_before = area > area_tol
        for _ in range(60):
            cand = uv + scale[:, None] * move
            cand_area = topo.signed_areas_2d(cand, faces)
            bad = ok_before & (cand_area <= area_tol)
            if not bad.any():
                break
            verts = np.unique(faces[bad])
            scale[verts] = 0.0 if _ > 20 else scale[verts] * 0.5
        else:
            cand, cand_area = uv, area
        moved = float(np.max(np.linalg.norm(cand - uv, axis=1)))
        uv, area = cand, cand_area
        it += 1
        if moved < tol_move:
            stop = StopReason.CONVERGED
            break
    ctx.improve(problem.ebf_energy(uv))
    return uv, stop, it


@register("flatten", "spring")
class SpringFlatten(Solver):
    """Thesis baseline: ripple-order conformal unfolding, copy averaging, guarded spring-mass relaxation."""

    exact = False
    problems = (FlattenProblem,)
    supports_costs = ("callable",)   # relaxes the EBF energy; the objective is recomputed
    requires = ()
    backend_options = DEFAULTS
    bound_kind = "proven"   # the angle-defect bound of the EBF energy (formulations.flatten.bounds)
    deterministic = True
    work_unit = "iterations (backend max_iterations)"

    def _solve(self, problem: FlattenProblem, options, ctx):
        opts = backend_options(options, DEFAULTS)
        copies, _ = ripple_unfold(problem)
        uv0 = average_copies(problem, copies)
        flips0 = problem.flips(uv0)
        ctx.log(f"spring: unfolded and averaged, {flips0} flipped triangles before relaxation")
        uv, stop, iterations = spring_relax(problem, uv0, ctx, epsilon=float(opts["epsilon"]),
                                            max_iterations=options.work(int(opts["max_iterations"])),
                                            damping=float(opts["damping"]))
        uv = uv - uv.mean(axis=0)
        stop = work_stop(options, stop)
        return answer(problem, uv, stop, extra={"method": "spring", "iterations": iterations,
                                                "flips_after_averaging": flips0})

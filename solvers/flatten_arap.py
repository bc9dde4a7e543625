"""``flatten/arap``: as-rigid-as-possible parametrisation (Liu et al. 2008), local/global.

Local step: the closest rotation to each triangle's Jacobian (closed form in 2D). Global step:
one sparse solve with the cotangent Laplacian, factorised once (``splu``) and reused by every
iteration, until the energy drops by less than ``rel_tol`` (relative) in one iteration. Starts
from a flip-free map: the Tutte embedding for a disk, LSCM for a patch with holes.
A step guard keeps the map flip-free: if a global step would flip a triangle that was not
flipped, the step is shortened along the segment (the global energy is convex for fixed
rotations, so the shortened step still does not increase it). ARAP keeps the true size: no
rescaling. The same guard keeps every boundary loop a simple polygon if it was one at the start
(flip-free is only local: without it, ARAP can fold a notch of the boundary over the patch).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse.linalg as spla

from formulations.flatten import FlattenProblem
from formulations.flatten import operators as ops
from formulations.flatten import topology as topo
from formulations.flatten.metrics import boundary_is_simple
from solvers._flatten_common import answer, backend_options, start_uv
from solvers._work import work_stop
from solvers.base import Solver
from solvers.registry import register
from solvers.result import StopReason

DEFAULTS = {"init": "auto", "max_iterations": 500, "rel_tol": 1e-5}


def arap_energy(Gx, Gy, area, uv) -> tuple[float, np.ndarray, np.ndarray]:
    """Σ A_t ‖J_t − R_t‖² with R_t the closest rotation; returns (energy, cos, sin) per face."""
    a, b = Gx @ uv[:, 0], Gy @ uv[:, 0]
    c, d = Gx @ uv[:, 1], Gy @ uv[:, 1]
    th = np.arctan2(c - b, a + d)
    co, si = np.cos(th), np.sin(th)
    e = (a - co) ** 2 + (b + si) ** 2 + (c - si) ** 2 + (d - co) ** 2
    return float(np.sum(area * e)), co, si


def arap_refine(problem: FlattenProblem, uv0: np.ndarray, ctx, *, max_iterations: int = 500,
                rel_tol: float = 1e-5) -> tuple[np.ndarray, str, int, float]:
    """Local/global ARAP from ``uv0``; returns (uv, stop_reason, iterations, energy)."""
    L, Gx, Gy, area = ops.cotan_laplacian(problem.vertices, problem.faces)
    n = problem.n
    pin = int(problem.boundary[0][0])
    free = np.setdiff1d(np.arange(n), [pin])
    lu = spla.splu(L[free][:, free].tocsc(), permc_spec="MMD_AT_PLUS_A")  # symmetric: fill-in ~0.6x COLAMD
    Lfp = L[free][:, [pin]]
    GxT, GyT = (Gx.T @ _diag(area)).tocsr(), (Gy.T @ _diag(area)).tocsr()
    uv = np.array(uv0, dtype=float, copy=True)
    flips = topo.signed_areas_2d(uv, problem.faces) <= 0
    loops = [loop for loop in problem.boundary if boundary_is_simple(uv, loop)]   # keep these simple
    energy, co, si = arap_energy(Gx, Gy, area, uv)
    ctx.improve(energy)
    stop, it = StopReason.ITERATIONS, 0
    while it < max_iterations:
        if ctx.expired():
            stop = StopReason.TIME_LIMIT
            break
        rhs = np.stack([GxT @ co - GyT @ si, GxT @ si + GyT @ co], axis=1)
        new = uv.copy()
        new[free] = lu.solve(np.ascontiguousarray(rhs[free] - Lfp @ uv[[pin]]))
        t = 1.0
        while True:
            cand = uv + t * (new - uv)
            cand_flips = topo.signed_areas_2d(cand, problem.faces) <= 0
            if not np.any(cand_flips & ~flips) and all(boundary_is_simple(cand, lp) for lp in loops):
                break
            t *= 0.5
            if t < 1e-6:
                cand = uv
                break
        if cand is uv:
            stop = StopReason.CONVERGED  # the guard allows no progress
            break
        new_energy, co, si = arap_energy(Gx, Gy, area, cand)
        uv, flips = cand, cand_flips
        it += 1
        done = energy - new_energy <= rel_tol * max(energy, 1e-300)
        energy = new_energy
        ctx.improve(energy)
        if done:
            stop = StopReason.CONVERGED
            break
    return uv, stop, it, energy


def _diag(x):
    import scipy.sparse as sp

    return sp.diags(x)


@register("flatten", "arap")
class ArapFlatten(Solver):
    """As-rigid-as-possible local/global iterations (factorisation reused), flip-guarded."""

    exact = False
    problems = (FlattenProblem,)
    supports_costs = ("callable",)
    requires = ("scipy",)
    backend_options = DEFAULTS
    bound_kind = "proven"   # the angle-defect bound of the EBF energy (formulations.flatten.bounds)
    deterministic = True
    work_unit = "iterations (backend max_iterations)"

    def _solve(self, problem: FlattenProblem, options, ctx):
        opts = backend_options(options, DEFAULTS)
        uv0, init = start_uv(problem, opts["init"])
        ctx.log(f"arap: start {init}, {problem.flips(uv0)} flips")
        uv, stop, iterations, energy = arap_refine(problem, uv0, ctx, max_iterations=options.work(int(opts["max_iterations"])),
                                                   rel_tol=float(opts["rel_tol"]))
        stop = work_stop(options, stop)
        return answer(problem, uv, stop, extra={"method": "arap", "init": init, "iterations": iterations,
                                                "arap_energy": energy})

"""``flatten/slim``: symmetric Dirichlet energy by scalable locally injective mappings (SLIM).

Symmetric Dirichlet: E = Σ_t A_t (σ1² + σ1⁻² + σ2² + σ2⁻²), σ the singular values of the
triangle's Jacobian; infinite at a flip, so a flip-free start (Tutte) stays flip-free. Each
iteration (Rabinovich et al. 2017) solves a reweighted as-rigid-as-possible problem (weights from
the energy's derivatives in σ, a coupled 2n × 2n sparse solve with a small proximal term), then
line-searches along the result: first the largest step that flips no triangle (the smallest
positive root of each triangle's area along the step, Smith & Schaefer 2015, times 0.8), then
Armijo backtracking on E; the step also keeps every boundary loop simple. The quality anchor (the
SLIM-class numbers that bench/bench_flatten.py compares with); slower than ARAP (the matrix changes every iteration), so by
default it starts from the ARAP answer (itself from Tutte: flip-free).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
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

DEFAULTS = {"init": "arap", "max_iterations": 300, "rel_tol": 1e-5, "proximal": 1e-5}


def _jacobians(Gx, Gy, uv):
    return Gx @ uv[:, 0], Gy @ uv[:, 0], Gx @ uv[:, 1], Gy @ uv[:, 1]


def symmetric_dirichlet(Gx, Gy, area, uv) -> float:
    """Σ A (‖J‖² + ‖J⁻¹‖²); inf if a triangle is flipped or collapsed."""
    a, b, c, d = _jacobians(Gx, Gy, uv)
    det = a * d - b * c
    if np.any(det <= 0):
        return np.inf
    fro = a * a + b * b + c * c + d * d
    return float(np.sum(area * (fro + fro / (det * det))))


def max_step(faces, uv, d) -> float:
    """Largest t in (0, 1] such that no triangle's signed area reaches 0 along uv + t d (× 0.8)."""
    p, q = uv[faces], d[faces]
    x1, x2 = p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]
    d1, d2 = q[:, 1] - q[:, 0], q[:, 2] - q[:, 0]

    def cross(u, v):
        return u[:, 0] * v[:, 1] - u[:, 1] * v[:, 0]

    c0, c1, c2 = cross(x1, x2), cross(x1, d2) + cross(d1, x2), cross(d1, d2)
    t = np.full(len(faces), np.inf)
    lin = np.abs(c2) < 1e-14 * np.maximum(np.abs(c0), 1e-300)
    with np.errstate(divide="ignore", invalid="ignore"):
        tl = -c0[lin] / c1[lin]
        t[lin] = np.where(tl > 0, tl, np.inf)
        disc = c1 * c1 - 4 * c2 * c0
        ok = ~lin & (disc >= 0)
        s = np.sqrt(disc[ok])
        r1 = (-c1[ok] - s) / (2 * c2[ok])
        r2 = (-c1[ok] + s) / (2 * c2[ok])
        r1 = np.where(r1 > 0, r1, np.inf)
        r2 = np.where(r2 > 0, r2, np.inf)
        t[ok] = np.minimum(r1, r2)
    return float(min(1.0, 0.8 * np.min(t)))


def slim_refine(problem: FlattenProblem, uv0, ctx, *, max_iterations=300, rel_tol=1e-6, proximal=1e-5):
    faces, n = problem.faces, problem.n
    Gx, Gy, area = ops.gradient_operator(problem.vertices, faces)
    sq = np.sqrt(area)
    pin = int(problem.boundary[0][0])
    free = np.setdiff1d(np.arange(2 * n), [pin, n + pin])
    uv = np.array(uv0, dtype=float, copy=True)
    energy = symmetric_dirichlet(Gx, Gy, area, uv)
    ctx.improve(energy)
    loops = [lp for lp in problem.boundary if boundary_is_simple(uv, lp)]
    stop, it = StopReason.ITERATIONS, 0
    lam = proximal * float(area.sum())
    floor = 4.0 * float(area.sum())   # E of an isometry: stop on the relative decrease of E - floor
    while it < max_iterations:
        if ctx.expired():
            stop = StopReason.TIME_LIMIT
            break
        a, b, c, d = _jacobians(Gx, Gy, uv)
        J = np.stack([np.stack([a, b], -1), np.stack([c, d], -1)], -2)
        U, S, Vt = np.linalg.svd(J)
        R = U @ Vt
        Sw = np.sqrt(np.where(np.abs(S - 1) < 1e-8, 4.0, (S - S**-3) / np.where(S == 1, 1, S - 1)))
        W = U @ (Sw[:, :, None] * np.transpose(U, (0, 2, 1)))
        target = W @ R                                            # (m, 2, 2)
        w11, w12, w22 = W[:, 0, 0] * sq, W[:, 0, 1] * sq, W[:, 1, 1] * sq
        D = sp.diags
        A = sp.bmat([[D(w11) @ Gx, D(w12) @ Gx], [D(w11) @ Gy, D(w12) @ Gy],
                     [D(w12) @ Gx, D(w22) @ Gx], [D(w12) @ Gy, D(w22) @ Gy]], format="csr")
        rhs = np.concatenate([target[:, 0, 0], target[:, 0, 1], target[:, 1, 0], target[:, 1, 1]]) \
            * np.tile(sq, 4)
        x = np.r_[uv[:, 0], uv[:, 1]]
        Af = A[:, free]
        N = (Af.T @ Af + lam * sp.identity(len(free))).tocsc()
        sol = spla.spsolve(N, Af.T @ (rhs - A[:, [pin, n + pin]] @ x[[pin, n + pin]]) + lam * x[free])
        new = x.copy()
        new[free] = sol
        step = np.stack([new[:n], new[n:]], 1) - uv
        t = max_step(faces, uv, step)
        cand_e = np.inf
        while t > 1e-10:
            cand = uv + t * step
            cand_e = symmetric_dirichlet(Gx, Gy, area, cand)
            if cand_e <= energy and all(boundary_is_simple(cand, lp) for lp in loops):
                break
            t *= 0.5
        if t <= 1e-10:
            stop = StopReason.CONVERGED
            break
        done = energy - cand_e <= rel_tol * max(energy - floor, 1e-300 * floor)
        uv, energy = cand, cand_e
        it += 1
        ctx.improve(energy)
        if done:
            stop = StopReason.CONVERGED
            break
    return uv, stop, it, energy


@register("flatten", "slim")
class SlimFlatten(Solver):
    """Symmetric Dirichlet (SLIM reweighting, flip-preventing line search) from the ARAP answer."""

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
        if opts["init"] == "arap":
            from solvers.flatten_arap import arap_refine

            uv0, init = start_uv(problem, "auto")
            uv0, *_ = arap_refine(problem, uv0, ctx)
            init = f"arap from {init}"
        else:
            uv0, init = start_uv(problem, opts["init"])
        if topo.signed_areas_2d(uv0, problem.faces).min() <= 0:
            ctx.log(f"slim: the {init} start has flips; symmetric Dirichlet needs a flip-free start")
            return answer(problem, uv0, StopReason.ERROR, extra={"method": "slim", "init": init})
        uv, stop, iterations, energy = slim_refine(problem, uv0, ctx, max_iterations=options.work(int(opts["max_iterations"])),
                                                   rel_tol=float(opts["rel_tol"]),
                                                   proximal=float(opts["proximal"]))
        stop = work_stop(options, stop)
        return answer(problem, uv, stop, extra={"method": "slim", "init": init, "iterations": iterations,
                                                "symmetric_dirichlet": energy})

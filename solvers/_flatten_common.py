"""Shared pieces of the flatten solvers: the LSCM and Tutte starts, rescaling, the Raw answer."""

from __future__ import annotations

import numpy as np
import scipy.sparse.linalg as spla

from formulations.flatten import FlattenProblem, distortion
from formulations.flatten import operators as ops
from formulations.flatten import topology as topo
from solvers.base import Raw
from solvers.result import Status


def orient_and_scale(problem: FlattenProblem, uv: np.ndarray, *, scale: bool = True) -> np.ndarray:
    """Mirror a negatively oriented map, rescale it to the true 3D area (mm), centre it at 0."""
    uv = np.array(uv, dtype=float, copy=True)
    a = topo.signed_areas_2d(uv, problem.faces)
    if a.sum() < 0:
        uv[:, 0] = -uv[:, 0]
    if scale:
        total = float(np.abs(a).sum())
        if total > 0:
            uv *= np.sqrt(problem.total_area_3d / total)
    return uv - uv.mean(axis=0)


def lscm_uv(problem: FlattenProblem) -> np.ndarray:
    """Least-squares conformal map with two far boundary vertices pinned, rescaled to the true area."""
    M = ops.lscm_system(problem.vertices, problem.faces)
    n = problem.n
    a, b = ops.far_pair(problem.vertices, problem.boundary[0])
    dist = float(np.linalg.norm(problem.vertices[b] - problem.vertices[a]))
    pinned = np.array([a, b, n + a, n + b])
    values = np.array([0.0, dist, 0.0, 0.0])
    free = np.setdiff1d(np.arange(2 * n), pinned)
    Mf, Mp = M[:, free], M[:, pinned]
    x = np.zeros(2 * n)
    x[pinned] = values
    x[free] = spla.spsolve((Mf.T @ Mf).tocsc(), -(Mf.T @ (Mp @ values)))
    return orient_and_scale(problem, np.stack([x[:n], x[n:]], axis=1))


def tutte_uv(problem: FlattenProblem) -> np.ndarray:
    """Tutte embedding: outer boundary on a circle (arc length), interior by uniform averaging.

    Flip-free for a disk (convex boundary, positive weights); rescaled to the true area.
    """
    if problem.n_holes:
        raise ValueError("a Tutte embedding needs a single boundary loop (the patch has holes)")
    L = ops.tutte_system(problem.faces, problem.n)
    loop = problem.boundary[0]
    inner = problem.interior
    uv = np.zeros((problem.n, 2))
    uv[loop] = ops.boundary_on_circle(problem.vertices, loop)
    if len(inner):
        Lii = L[inner][:, inner].tocsc()
        rhs = -(L[inner][:, loop] @ uv[loop])
        lu = spla.splu(Lii, permc_spec="MMD_AT_PLUS_A")
        uv[inner] = np.stack([lu.solve(rhs[:, 0]), lu.solve(rhs[:, 1])], axis=1)
    return orient_and_scale(problem, uv)


def answer(problem: FlattenProblem, uv: np.ndarray, stop_reason: str, *, status: Status = Status.FEASIBLE,
           extra: dict | None = None, log: str = "") -> Raw:
    """A Raw with the distortion metrics and the flip count in ``extra`` (flips are never silent:
    the base class also turns any violation into NO_SOLUTION)."""
    out = dict(extra or {})
    metrics = distortion(problem.vertices, problem.faces, uv)
    out["flips"] = problem.flips(uv)
    out["metrics"] = metrics
    if out["flips"]:
        log = (log + "\n" if log else "") + f"{out['flips']} flipped or collapsed triangles"
    bound = None
    if problem.cost is None:   # the EBF energy: its certified (weak) angle-defect bound
        from formulations.flatten.bounds import angle_defect_bound

        bound = angle_defect_bound(problem)
    return Raw(status=status, solution=uv, stop_reason=stop_reason, extra=out, log=log, bound=bound)


def backend_options(options, defaults: dict) -> dict:
    """The solver's backend options merged over ``defaults`` (the keys are checked by
    ``Solver.solve`` against the class's declared ``backend_options`` before any work)."""
    return {**defaults, **options.backend}


def start_uv(problem: FlattenProblem, init: str) -> tuple[np.ndarray, str]:
    """A flip-free start when one exists: ``lscm``, ``tutte`` or ``auto`` (the Tutte embedding for
    a disk: flip-free by construction and one n × n factorisation, cheaper than LSCM's 2n × 2n;
    LSCM for a patch with holes, where Tutte's theorem does not apply)."""
    if init not in ("auto", "lscm", "tutte"):
        from solvers.options import InvalidOptions

        raise InvalidOptions(f"unknown init {init!r}; valid: ['auto', 'lscm', 'tutte']")
    if init == "tutte" or (init == "auto" and not problem.n_holes):
        return tutte_uv(problem), "tutte"
    return lscm_uv(problem), "lscm"

"""The convex time-optimal path parametrisation as a cvxpy SOCP (builds; does not solve).

Variables per piece (Verscheure et al. 2009): ``b_i = ṡ(s_i)^2`` at the N+1 gridpoints and the
constant path acceleration ``a_i = s̈`` on each of the N intervals, with
``b_{i+1} = b_i + 2 Δs_i a_i`` and ``b = 0`` at both ends of every piece. With unit tangent q'
and curvature vector q'' (arc-length path), axis k's velocity is ``q'_k ṡ`` and its
acceleration ``q'_k s̈ + q''_k ṡ^2`` -- linear in (a, b):

- velocity   ``q'_k(s_i)^2 b_i <= vmax_k^2`` (and ``b_i <= v_path^2``)
- acceleration ``|q'_k(s_j) a_i + q''_k(s_j) b_j| <= amax_k`` for j = i and i+1 (the same
  interpolation discretisation TOPPRA uses) with the curvature of both sides of a joint, and
  ``|a_i| <= a_path``
- ``b_0 = b_N = 0`` and ``a`` are substituted, so the only variables are the interior ``b`` and
  the cone variables ``c``
- time ``T = sum_i 2 Δs_i / (sqrt(b_i) + sqrt(b_{i+1}))``: with ``c_i <= sqrt(b_i)`` (a second
  order cone) the objective ``sum 2 Δs_i inv_pos(c_i + c_{i+1})`` is convex.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from formulations.transition.problem import TransitionProblem
from formulations.transition.rounded import Piece, path_caps


@dataclass(frozen=True)
class SocpVars:
    """One (b, a, c) triple of cvxpy variables per piece, in path order."""

    b: tuple
    a: tuple
    c: tuple
    speed_scale: float


def build_socp(problem: TransitionProblem, pieces: list[Piece]):
    """(cvxpy.Problem, SocpVars) over all pieces; after solving, ``speed_scale * sqrt(b.value)``
    is ṡ in mm/s and ``prob.value / speed_scale`` the duration in s.

    Speeds are scaled by ``speed_scale`` (the largest axis feed rate) so that every variable is
    of order one: unscaled, ``b`` reaches 1e5 while the time terms are 1e-5 and the conic
    solver stops at an inaccurate point.
    """
    import cvxpy as cp

    caps = path_caps(problem)
    vmax = np.asarray(problem.vmax_mm_s[:3], dtype=float)
    amax = np.asarray(problem.amax_mm_s2[:3], dtype=float)
    V = float(np.max(problem.vmax_mm_s[:3]))
    vmax = vmax / V
    amax = amax / V ** 2
    cons, bs, as_, cs, time_terms = [], [], [], [], []
    for piece in pieces:
        g = np.asarray(piece.grid, dtype=float)
        ds = np.diff(g)
        n = g.size
        qd, qdd_l, qdd_r = piece.derivatives()
        # b = 0 at both ends is substituted, and a_i = (b_{i+1} - b_i) / (2 Δs_i) eliminated:
        # no equality constraints, which keeps the interior-point iterations well conditioned
        b_in = cp.Variable(n - 2, nonneg=True)
        c_in = cp.Variable(n - 2, nonneg=True)
        zero = np.zeros(1)
        b = cp.hstack([zero, b_in, zero])
        c = cp.hstack([zero, c_in, zero])
        a = cp.multiply(1.0 / (2 * ds), b[1:] - b[:-1])
        cons += [c_in <= cp.sqrt(b_in)]
        vb = np.min(np.where(qd ** 2 > 0, vmax ** 2 / np.where(qd ** 2 > 0, qd ** 2, 1.0), np.inf), axis=1)
        if caps is not None:
            vb = np.minimum(vb, (caps[0] / V) ** 2)
            cons.append(cp.abs(a) <= caps[1] / V ** 2)
        cons.append(b_in <= vb[1:-1])
        for k in range(3):
            for side in (slice(None, -1), slice(1, None)):
                for qdd in (qdd_l, qdd_r):
                    cons.append(cp.abs(cp.multiply(qd[side, k], a) + cp.multiply(qdd[side, k], b[side]))
                                <= amax[k])
        time_terms.append(cp.sum(cp.multiply(2 * ds, cp.inv_pos(c[:-1] + c[1:]))))
        bs.append(b)
        as_.append(a)
        cs.append(c)
    prob = cp.Problem(cp.Minimize(cp.sum(cp.hstack(time_terms))), cons)
    return prob, SocpVars(tuple(bs), tuple(as_), tuple(cs), V)

"""A certified lower bound of the EBF energy C = sum w_e (L_e - l_e)^2 from the angle defects.

In any flip-free planar map the corner angles around an interior vertex ``v`` sum to 2 pi,
while on the surface they sum to ``Theta_v``; the angles are functions of the edge lengths
(law of cosines), so the lengths of the triangles around ``v`` (its *star*) must change.

For a triangle with sides a, b, c (area K) the angle A opposite a has
``dA = a / (2K) (da - cos C db - cos B dc)``, so ``|dA/dl| <= a / (2K)`` for each side. If every
side of the star changes by a relative amount ``<= s <= s0``, the sides stay within
``(1 +- s0)`` of their surface lengths, the area stays above ``K_min`` (Heron's formula with
each factor at its least value), and along the straight path between the two sets of lengths

    |Delta Theta_v| <= s * M_v,   M_v = sum over the corners of v of (1 + s0) a_0 P_0 / (2 K_min)

(``a_0`` the side opposite the corner, ``P_0`` the perimeter). Reaching 2 pi needs
``|Delta Theta_v| = delta_v = |2 pi - Theta_v|``, so some side of the star changes by at least
``s* = min(s0, delta_v / M_v)`` of its length, and the star's edges alone cost at least
``min_e (w_e L_e^2) s*^2``. Stars that share no edge add up: the bound sums a greedy set of
edge-disjoint stars (the largest first).

The bound is honest and weak: it sees each vertex's defect alone (the real cost of closing
the defects couples them across the patch), and it is 0 for a developable patch, where the
optimum is 0 too.
"""

from __future__ import annotations

import numpy as np

from formulations.flatten.problem import FlattenProblem


def angle_defect_bound(problem: FlattenProblem, s0: float = 0.05) -> float:
    """The lower bound of the module docstring (mm^2 times the weights' unit); 0 when nothing
    is proven. Only for the EBF energy (``problem.cost is None``)."""
    if problem.cost is not None:
        raise TypeError("the angle-defect bound is derived for the EBF energy, not a custom cost")
    v, f = problem.vertices, problem.faces
    P = v[f]
    a = np.stack([np.linalg.norm(P[:, 1] - P[:, 2], axis=1), np.linalg.norm(P[:, 2] - P[:, 0], axis=1),
                  np.linalg.norm(P[:, 0] - P[:, 1], axis=1)], axis=1)           # side opposite corner k
    lo, hi = (1 - s0) * a, (1 + s0) * a
    h1 = lo.sum(axis=1)
    h2 = -hi[:, 0] + lo[:, 1] + lo[:, 2]
    h3 = lo[:, 0] - hi[:, 1] + lo[:, 2]
    h4 = lo[:, 0] + lo[:, 1] - hi[:, 2]
    ok = (h2 > 0) & (h3 > 0) & (h4 > 0)
    kmin = np.where(ok, np.sqrt(np.clip(h1 * h2 * h3 * h4, 0, None)) / 4, 0.0)
    per = a.sum(axis=1)
    with np.errstate(divide="ignore"):
        m_corner = np.where(ok[:, None], (1 + s0) * a * per[:, None] / (2 * kmin[:, None]), np.inf)
    n = len(v)
    theta = np.bincount(f.ravel(), weights=problem.angles_3d.ravel(), minlength=n)
    M = np.bincount(f.ravel(), weights=np.where(np.isfinite(m_corner), m_corner, 0.0).ravel(), minlength=n)
    bad = np.bincount(f.ravel(), weights=(~np.isfinite(m_corner)).ravel().astype(float), minlength=n) > 0
    edge_id = {(int(i), int(j)): k for k, (i, j) in enumerate(np.sort(problem.edges, axis=1))}
    wl2 = problem.edge_weights * problem.lengths_3d ** 2
    star_faces: dict[int, list[int]] = {}
    for t, tri in enumerate(f):
        for x in tri:
            star_faces.setdefault(int(x), []).append(t)
    cands = []
    for x in problem.interior:
        x = int(x)
        if bad[x] or M[x] <= 0:
            continue
        delta = abs(2 * np.pi - theta[x])
        s = min(s0, delta / M[x])
        if s <= 0:
            continue
        edges = set()
        for t in star_faces.get(x, []):
            i, j, k = (int(q) for q in f[t])
            edges.update(edge_id[tuple(sorted(e))] for e in ((i, j), (j, k), (k, i)))
        lb = float(min(wl2[e] for e in edges)) * s * s
        cands.append((lb, x, edges))
    cands.sort(key=lambda c: -c[0])
    used: set[int] = set()
    total = 0.0
    for lb, _, edges in cands:
        if edges & used:
            continue
        used |= edges
        total += lb
    return total

"""Sparse linear operators on a patch (pure builders; the solvers factorise and solve them).

- :func:`gradient_operator`: per-face gradient of a piecewise-linear function in each
  triangle's own isometric frame (the basis of LSCM and ARAP).
- :func:`lscm_system`: the least-squares conformal energy (Lévy et al. 2002) as a sparse
  matrix over (u, v), minimised with two pinned vertices.
- :func:`tutte_system`: the uniform-weight (Tutte) Laplacian; with the boundary on a convex
  polygon its solution is a flip-free embedding (Tutte 1963, Floater 2003).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from formulations.flatten import topology as topo


def gradient_operator(vertices: np.ndarray, faces: np.ndarray) -> tuple[sp.csr_matrix, sp.csr_matrix,
                                                                        np.ndarray]:
    """Gx, Gy : (m, n) sparse -- d/dx and d/dy in each face's local frame; areas : (m,) mm²."""
    q = topo.local_frames(vertices, faces)
    m, n = len(faces), len(vertices)
    area = 0.5 * (q[:, 1, 0] * q[:, 2, 1])
    gx = np.empty((m, 3))
    gy = np.empty((m, 3))
    for j in range(3):
        d = q[:, (j + 2) % 3] - q[:, (j + 1) % 3]   # grad phi_j = perp(d) / (2A), perp = (-y, x)
        gx[:, j] = -d[:, 1] / (2 * area)
        gy[:, j] = d[:, 0] / (2 * area)
    rows = np.repeat(np.arange(m), 3)
    cols = faces.ravel()
    Gx = sp.csr_matrix((gx.ravel(), (rows, cols)), shape=(m, n))
    Gy = sp.csr_matrix((gy.ravel(), (rows, cols)), shape=(m, n))
    return Gx, Gy, area


def lscm_system(vertices: np.ndarray, faces: np.ndarray) -> sp.csr_matrix:
    """M : (2m, 2n) sparse with ‖M [u; v]‖² = Σ_t A_t |Cauchy–Riemann residual|² (conformal energy)."""
    Gx, Gy, area = gradient_operator(vertices, faces)
    W = sp.diags(np.sqrt(area))
    return sp.bmat([[W @ Gx, -(W @ Gy)], [W @ Gy, W @ Gx]], format="csr")


def cotan_laplacian(vertices: np.ndarray, faces: np.ndarray) -> tuple[sp.csc_matrix, sp.csr_matrix,
                                                                      sp.csr_matrix, np.ndarray]:
    """L = Gxᵀ A Gx + Gyᵀ A Gy (the cotangent Laplacian), with Gx, Gy and the areas."""
    Gx, Gy, area = gradient_operator(vertices, faces)
    A = sp.diags(area)
    L = (Gx.T @ A @ Gx + Gy.T @ A @ Gy).tocsc()
    return L, Gx, Gy, area


def tutte_system(faces: np.ndarray, n_vertices: int) -> sp.csr_matrix:
    """Uniform graph Laplacian D − Adj, (n, n) sparse."""
    edges, _ = topo.unique_edges(faces)
    i, j = edges[:, 0], edges[:, 1]
    adj = sp.coo_matrix((np.ones(2 * len(edges)), (np.r_[i, j], np.r_[j, i])),
                        shape=(n_vertices, n_vertices)).tocsr()
    deg = np.asarray(adj.sum(axis=1)).ravel()
    return (sp.diags(deg) - adj).tocsr()


def boundary_on_circle(vertices: np.ndarray, loop: np.ndarray) -> np.ndarray:
    """Boundary loop placed on a circle by arc length (same perimeter as in 3D), (k, 2) float, mm."""
    p = vertices[loop]
    seg = np.linalg.norm(np.roll(p, -1, axis=0) - p, axis=1)
    t = np.r_[0.0, np.cumsum(seg)[:-1]] / seg.sum()
    r = seg.sum() / (2 * np.pi)
    return r * np.stack([np.cos(2 * np.pi * t), np.sin(2 * np.pi * t)], axis=1)


def far_pair(vertices: np.ndarray, loop: np.ndarray) -> tuple[int, int]:
    """Two boundary vertices far apart (two sweeps of farthest point), for LSCM's pins."""
    p = vertices[loop]
    a = int(np.argmax(np.linalg.norm(p - p[0], axis=1)))
    b = int(np.argmax(np.linalg.norm(p - p[a], axis=1)))
    return int(loop[a]), int(loop[b])

"""Triangle-by-triangle unfolding (thesis eq. 4-3..4-11) and layout of a flat edge-length metric.

:func:`ripple_unfold` lays a seed triangle in the plane and attaches the others in breadth-first
(ripple) order, each to an already placed edge of its parent by the similarity that maps its own
edge onto the parent's (its angles are kept: the thesis' conformal unfolding). Each triangle keeps
its own 2D copy of its corners; :func:`average_copies` merges them (eq. 4-11). When the triangle
shapes come from a flat metric (edge lengths whose angles sum to 2π at every interior vertex of a
disk) the copies coincide and the result is the exact layout of that metric.
"""

from __future__ import annotations

from collections import deque

import numpy as np

from formulations.flatten import topology as topo
from formulations.flatten.problem import FlattenProblem


def frames_from_lengths(faces: np.ndarray, lengths: np.ndarray) -> np.ndarray:
    """Each triangle laid out from its three edge lengths: (m, 3, 2) float, mm (corner 0 at 0,
    corner 1 on +x, corner 2 above). ``lengths`` is indexed like ``topology.unique_edges(faces)``;
    lengths violating the triangle inequality give y = 0."""
    _, face_edges = topo.unique_edges(faces)
    l01, l12, l20 = (lengths[face_edges[:, k]] for k in range(3))
    x2 = (l01**2 + l20**2 - l12**2) / (2 * l01)
    y2 = np.sqrt(np.maximum(l20**2 - x2**2, 0.0))
    out = np.zeros((len(faces), 3, 2))
    out[:, 1, 0] = l01
    out[:, 2, 0] = x2
    out[:, 2, 1] = y2
    return out


def ripple_unfold(problem: FlattenProblem, local: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Per-face 2D copies (m, 3, 2) from breadth-first conformal unfolding, and the BFS order.

    local : (m, 3, 2) triangle shapes to unfold; default the 3D triangles (isometric frames).
    """
    faces = problem.faces
    if local is None:
        local = topo.local_frames(problem.vertices, faces)
    centroids = problem.vertices[faces].mean(axis=1)
    seed = int(np.argmin(np.linalg.norm(centroids - problem.vertices.mean(axis=0), axis=1)))
    pairs, _ = topo.face_adjacency(faces)
    nbrs: list[list[int]] = [[] for _ in range(len(faces))]
    for a, b in pairs:
        nbrs[a].append(int(b))
        nbrs[b].append(int(a))
    copies = np.full((len(faces), 3, 2), np.nan)
    copies[seed] = local[seed]
    order, queue, placed = [seed], deque([seed]), np.zeros(len(faces), dtype=bool)
    placed[seed] = True
    while queue:
        p = queue.popleft()
        for c in nbrs[p]:
            if placed[c]:
                continue
            shared = [int(x) for x in faces[c] if x in faces[p]]
            ci = [int(np.nonzero(faces[c] == x)[0][0]) for x in shared]
            pi = [int(np.nonzero(faces[p] == x)[0][0]) for x in shared]
            # similarity z -> alpha z + beta taking the child's edge onto the parent's 2D edge
            qz = local[c, :, 0] + 1j * local[c, :, 1]
            pz = copies[p, pi, 0] + 1j * copies[p, pi, 1]
            alpha = (pz[1] - pz[0]) / (qz[ci[1]] - qz[ci[0]])
            z = alpha * (qz - qz[ci[0]]) + pz[0]
            copies[c] = np.stack([z.real, z.imag], axis=1)
            placed[c] = True
            order.append(c)
            queue.append(c)
    return copies, np.array(order)


def average_copies(problem: FlattenProblem, copies: np.ndarray) -> np.ndarray:
    """Eq. 4-11: each vertex at the mean of its 2D copies, (n, 2) float, mm."""
    f = problem.faces.ravel()
    cnt = np.bincount(f, minlength=problem.n)
    uv = np.stack([np.bincount(f, weights=copies[:, :, k].ravel(), minlength=problem.n) for k in range(2)],
                  axis=1)
    return uv / cnt[:, None]


def layout_lengths(problem: FlattenProblem, lengths: np.ndarray) -> tuple[np.ndarray, float]:
    """2D positions of a flat edge-length metric (ripple unfolding + averaging), and the largest
    distance between two copies of a vertex (0 for an exactly flat metric on a disk), mm."""
    copies, _ = ripple_unfold(problem, frames_from_lengths(problem.faces, lengths))
    uv = average_copies(problem, copies)
    spread = float(np.max(np.linalg.norm(copies - uv[problem.faces], axis=2)))
    return uv, spread

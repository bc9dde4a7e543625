"""Mesh topology and per-triangle geometry for the flattening stage (stateless numpy functions).

faces : (m, 3) int -- vertex indices, counter-clockwise seen from the surface's outside.
"""

from __future__ import annotations

import numpy as np


def unique_edges(faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Undirected edges and, for every face corner, the edge opposite to it.

    Returns
    -------
    edges : (E, 2) int -- sorted vertex pairs (a < b), each edge once
    face_edges : (m, 3) int -- ``face_edges[t, k]`` is the edge from corner k to corner k+1
    """
    f = np.asarray(faces, dtype=np.int64)
    directed = np.stack([f, np.roll(f, -1, axis=1)], axis=2).reshape(-1, 2)
    edges, inverse, _ = _unique_pairs(np.sort(directed, axis=1))
    return edges, inverse.reshape(-1, 3)


def _unique_pairs(pairs: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """np.unique(pairs, axis=0, return_inverse, return_counts) through one int64 key (much faster)."""
    base = int(pairs.max()) + 1 if len(pairs) else 1
    key = pairs[:, 0] * base + pairs[:, 1]
    uniq, inverse, count = np.unique(key, return_inverse=True, return_counts=True)
    return np.stack([uniq // base, uniq % base], axis=1), inverse.ravel(), count


def edge_face_counts(faces: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Edges, how many faces use each, and how many use it in its (a < b) direction."""
    f = np.asarray(faces, dtype=np.int64)
    directed = np.stack([f, np.roll(f, -1, axis=1)], axis=2).reshape(-1, 2)
    forward = directed[:, 0] < directed[:, 1]
    edges, inverse, count = _unique_pairs(np.sort(directed, axis=1))
    fwd = np.bincount(inverse, weights=forward, minlength=len(edges)).astype(np.int64)
    return edges, count, fwd


def boundary_edges_directed(faces: np.ndarray) -> np.ndarray:
    """Boundary half-edges (a -> b) in the direction of their single face, (k, 2) int."""
    f = np.asarray(faces, dtype=np.int64)
    directed = np.stack([f, np.roll(f, -1, axis=1)], axis=2).reshape(-1, 2)
    _, inverse, count = _unique_pairs(np.sort(directed, axis=1))
    return directed[count[inverse] == 1]


def boundary_loops(faces: np.ndarray) -> list[np.ndarray]:
    """Boundary loops as ordered vertex cycles (first vertex not repeated), longest first.

    Assumes a manifold, consistently oriented mesh (each boundary vertex has one outgoing
    boundary half-edge); :class:`~formulations.flatten.problem.FlattenProblem` checks that.
    """
    half = boundary_edges_directed(faces)
    nxt = {int(a): int(b) for a, b in half}
    loops, seen = [], set()
    for start in nxt:
        if start in seen:
            continue
        loop, v = [], start
        while v not in seen:
            seen.add(v)
            loop.append(v)
            v = nxt[v]
        loops.append(np.array(loop, dtype=np.int64))
    loops.sort(key=len, reverse=True)
    return loops


def face_adjacency(faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pairs of faces sharing an edge, and that edge: (p, 2) face indices, (p, 2) vertex ids."""
    f = np.asarray(faces, dtype=np.int64)
    edges, face_edges = unique_edges(f)
    owner = np.repeat(np.arange(len(f)), 3)
    eid = face_edges.ravel()
    order = np.argsort(eid, kind="stable")
    eid_s, own_s = eid[order], owner[order]
    same = np.nonzero(eid_s[1:] == eid_s[:-1])[0]
    pairs = np.stack([own_s[same], own_s[same + 1]], axis=1)
    return pairs, edges[eid_s[same]]


def triangle_areas_3d(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Face areas, (m,) float, mm^2."""
    p = vertices[faces]
    return 0.5 * np.linalg.norm(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), axis=1)


def signed_areas_2d(uv: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Signed 2D face areas (positive = counter-clockwise), (m,) float, mm^2."""
    u, v = uv[:, 0], uv[:, 1]
    u0, v0 = u[faces[:, 0]], v[faces[:, 0]]
    return 0.5 * ((u[faces[:, 1]] - u0) * (v[faces[:, 2]] - v0) - (v[faces[:, 1]] - v0) * (u[faces[:, 2]] - u0))


def corner_angles(points: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Unsigned interior angle at each face corner, (m, 3) float, rad (2D or 3D points)."""
    p = points[faces]
    out = np.empty(faces.shape, dtype=float)
    for k in range(3):
        a = p[:, (k + 1) % 3] - p[:, k]
        b = p[:, (k + 2) % 3] - p[:, k]
        if p.shape[2] == 2:
            cross = np.abs(a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0])
        else:
            cross = np.linalg.norm(np.cross(a, b), axis=1)
        out[:, k] = np.arctan2(cross, np.einsum("ij,ij->i", a, b))
    return out


def local_frames(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Each triangle laid isometrically in its own plane: (m, 3, 2) float, mm.

    Corner 0 at the origin, corner 1 on the +x axis, corner 2 above it (counter-clockwise).
    """
    p = vertices[faces]
    e1, e2 = p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]
    l1 = np.linalg.norm(e1, axis=1)
    x2 = np.einsum("ij,ij->i", e1, e2) / l1
    y2 = np.linalg.norm(np.cross(e1, e2), axis=1) / l1
    out = np.zeros((len(faces), 3, 2))
    out[:, 1, 0] = l1
    out[:, 2, 0] = x2
    out[:, 2, 1] = y2
    return out


def angle_sums(points: np.ndarray, faces: np.ndarray, n_vertices: int) -> np.ndarray:
    """Sum of the corner angles around each vertex, (n,) float, rad."""
    ang = corner_angles(points, faces)
    return np.bincount(faces.ravel(), weights=ang.ravel(), minlength=n_vertices)


def connected_components(faces: np.ndarray, n_vertices: int) -> int:
    """Number of edge-connected components of the faces."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components as cc

    edges, _ = unique_edges(faces)
    used = np.unique(faces)
    g = coo_matrix((np.ones(len(edges)), (edges[:, 0], edges[:, 1])), shape=(n_vertices,) * 2)
    n_comp, labels = cc(g, directed=False)
    return len(np.unique(labels[used]))

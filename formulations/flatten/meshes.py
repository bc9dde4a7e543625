"""Test patches generated in code: the thesis' hemisphere and wave, developable strips, caps.

Each generator returns ``(vertices (n, 3) float mm, faces (m, 3) int)``, faces counter-clockwise
seen from outside (normals pointing away from the axis / upwards).
"""

from __future__ import annotations

import numpy as np


def _grid_faces(n_s: int, n_t: int, wrap_t: bool = False) -> np.ndarray:
    """Two triangles per cell of an n_s × n_t grid (index = i * n_t + j), CCW in (s, t)."""
    cols_t = n_t if wrap_t else n_t - 1
    i, j = np.meshgrid(np.arange(n_s - 1), np.arange(cols_t), indexing="ij")
    i, j = i.ravel(), j.ravel()
    j1 = (j + 1) % n_t
    a, b, c, d = i * n_t + j, (i + 1) * n_t + j, (i + 1) * n_t + j1, i * n_t + j1
    return np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)]).astype(np.int64)


def wave(n: int = 20, amplitude: float = 0.2, scale_mm: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """Height field z = amplitude·sin(πx)·cos(πy) on [−1, 1]², n × n vertices (thesis Table 14).

    n = 20 gives 400 vertices / 722 faces; n = 161 gives 25,921 / 51,200.
    """
    x = np.linspace(-1.0, 1.0, n)
    xx, yy = np.meshgrid(x, x, indexing="ij")
    z = amplitude * np.sin(np.pi * xx) * np.cos(np.pi * yy)
    v = np.stack([xx.ravel(), yy.ravel(), z.ravel()], axis=1) * scale_mm
    return v, _grid_faces(n, n)


def sphere_cap(radius_mm: float = 40.0, max_polar_rad: float = np.deg2rad(50.0), n_rings: int = 10,
               n_per_ring: int = 48) -> tuple[np.ndarray, np.ndarray]:
    """A cap of a sphere: a pole and ``n_rings`` rings of ``n_per_ring`` vertices."""
    theta = np.linspace(0.0, max_polar_rad, n_rings + 1)[1:]
    phi = np.linspace(0.0, 2 * np.pi, n_per_ring, endpoint=False)
    tt, pp = np.meshgrid(theta, phi, indexing="ij")
    ring = np.stack([np.sin(tt) * np.cos(pp), np.sin(tt) * np.sin(pp), np.cos(tt)], -1).reshape(-1, 3)
    v = np.vstack([[0.0, 0.0, 1.0], ring]) * radius_mm
    j = np.arange(n_per_ring)
    fan = np.stack([np.zeros(n_per_ring, np.int64), 1 + j, 1 + (j + 1) % n_per_ring], axis=1)
    bands = _grid_faces(n_rings, n_per_ring, wrap_t=True) + 1
    return v, np.concatenate([fan, bands])


def hemisphere(radius_mm: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """The thesis' hemisphere (Table 13): a pole and 6 rings of 24, 145 vertices / 264 faces."""
    return sphere_cap(radius_mm, np.pi / 2, 6, 24)


def cylinder_strip(radius_mm: float = 30.0, angle_rad: float = 2 * np.pi / 3, length_mm: float = 60.0,
                   n_along: int = 13, n_around: int = 17) -> tuple[np.ndarray, np.ndarray]:
    """Part of a cylinder (axis x, centred on the top): developable, exact development known."""
    x = np.linspace(-length_mm / 2, length_mm / 2, n_along)
    phi = np.linspace(-angle_rad / 2, angle_rad / 2, n_around)
    xx, pp = np.meshgrid(x, phi, indexing="ij")
    v = np.stack([xx, radius_mm * np.sin(pp), radius_mm * np.cos(pp)], -1).reshape(-1, 3)
    return v, _grid_faces(n_along, n_around)


def cone_strip(r_min_mm: float = 10.0, r_max_mm: float = 60.0, slope_rad: float = np.deg2rad(30.0),
               angle_rad: float = 2 * np.pi / 3, n_radial: int = 11,
               n_around: int = 17) -> tuple[np.ndarray, np.ndarray]:
    """Part of a cone, apex up (z = −r·tan(slope)): developable."""
    r = np.linspace(r_min_mm, r_max_mm, n_radial)
    th = np.linspace(-angle_rad / 2, angle_rad / 2, n_around)
    rr, tt = np.meshgrid(r, th, indexing="ij")
    v = np.stack([rr * np.cos(tt), rr * np.sin(tt), -rr * np.tan(slope_rad)], -1).reshape(-1, 3)
    return v, _grid_faces(n_radial, n_around)


def remove_faces(vertices: np.ndarray, faces: np.ndarray, keep: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Keep the faces where ``keep`` is True and drop the vertices no longer used (reindexed)."""
    f = np.asarray(faces)[np.asarray(keep, dtype=bool)]
    used = np.unique(f)
    remap = -np.ones(len(vertices), dtype=np.int64)
    remap[used] = np.arange(len(used))
    return np.asarray(vertices)[used], remap[f]


def punch_hole(vertices: np.ndarray, faces: np.ndarray, center_xy=(0.0, 0.0),
               radius: float = 0.3) -> tuple[np.ndarray, np.ndarray]:
    """Remove the faces whose centroid lies within ``radius`` (in x, y) of ``center_xy``."""
    c = np.asarray(vertices)[np.asarray(faces)].mean(axis=1)[:, :2]
    keep = np.linalg.norm(c - np.asarray(center_xy, dtype=float), axis=1) > radius
    return remove_faces(vertices, faces, keep)


def octahedron(radius_mm: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """A closed surface (for the 'cut it first' error path)."""
    v = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], float)
    f = np.array([[0, 2, 4], [2, 1, 4], [1, 3, 4], [3, 0, 4],
                  [2, 0, 5], [1, 2, 5], [3, 1, 5], [0, 3, 5]], dtype=np.int64)
    return v * radius_mm, f


def cut_patch(vertices: np.ndarray, faces: np.ndarray, center, radius_mm: float,
              max_repairs: int = 50) -> tuple[np.ndarray, np.ndarray]:
    """A disk-like patch of a mesh: the faces edge-connected to the one nearest ``center`` whose
    centroids lie within ``radius_mm`` of it; faces at non-manifold vertices (two fans meeting at
    a point) are dropped until none is left. Returns the reindexed (vertices, faces)."""
    from collections import deque

    from formulations.flatten.topology import boundary_edges_directed, face_adjacency

    v, f = np.asarray(vertices, dtype=float), np.asarray(faces, dtype=np.int64)
    centroids = v[f].mean(axis=1)
    inside = np.linalg.norm(centroids - np.asarray(center, dtype=float), axis=1) <= radius_mm
    for _ in range(max_repairs):
        seed = int(np.argmin(np.where(inside, np.linalg.norm(centroids - center, axis=1), np.inf)))
        pairs, _ = face_adjacency(f[inside])
        idx = np.nonzero(inside)[0]
        nbrs: dict[int, list[int]] = {}
        for a, b in idx[pairs]:
            nbrs.setdefault(int(a), []).append(int(b))
            nbrs.setdefault(int(b), []).append(int(a))
        keep, queue = {seed}, deque([seed])
        while queue:
            for c in nbrs.get(queue.popleft(), []):
                if c not in keep:
                    keep.add(c)
                    queue.append(c)
        inside = np.zeros(len(f), dtype=bool)
        inside[list(keep)] = True
        half = boundary_edges_directed(f[inside])
        out_deg = np.bincount(half[:, 0], minlength=len(v))
        bad = np.nonzero(out_deg > 1)[0]
        if not len(bad):
            break
        inside &= ~np.isin(f, bad).any(axis=1)
    return remove_faces(v, f, inside)

"""Distortion of a flattening, computed identically for every solver (frozen definitions).

The thesis does not define its errors; these are the common reading (relative per-element means
after one global rescale, angles in radians). Keep them frozen so results compare:

- mirror u if the total signed 2D area is negative;
- one global scale s = sqrt(ΣA / Σ|a|) (A: 3D face areas, a: signed 2D areas);
- ``len_err``: mean over edges of |s·l − L| / L;
- ``ang_err``: mean over triangle corners of |θ2D − θ3D|, rad;
- ``area_err``: mean over faces of |s²·a − A| / A with the signed 2D area (a flipped face counts);
- the maxima (``*_max``), ``flips`` (faces with a ≤ 0), ``boundary_simple`` (every boundary loop
  is a simple polygon) and ``scale`` = s itself (how far the absolute size is off; 1 is exact).

Also reported (not part of the frozen three): ``angle_sum_err_max`` (rad) over interior
vertices, ``n_boundary_loops``.
"""

from __future__ import annotations

import numpy as np

from formulations.flatten import topology as topo


def boundary_is_simple(uv: np.ndarray, loop: np.ndarray) -> bool:
    """True when the 2D boundary loop is a simple (non self-intersecting) polygon."""
    from shapely.geometry import LinearRing

    pts = np.asarray(uv, dtype=float)[np.asarray(loop)]
    if len(pts) < 3:
        return False
    if len(np.unique(np.round(pts, 12), axis=0)) < len(pts):
        return False  # a repeated point touches itself
    return bool(LinearRing(pts).is_simple)


def distortion(vertices: np.ndarray, faces: np.ndarray, uv: np.ndarray) -> dict:
    """Length, angle and area distortion of ``uv`` against the 3D patch.

    vertices : (n, 3) float, mm
    faces : (m, 3) int
    uv : (n, 2) float, mm

    Returns a dict of plain floats/ints/bools: ``len_err``, ``len_err_max``, ``ang_err``,
    ``ang_err_max`` (rad), ``area_err``, ``area_err_max``, ``flips``, ``boundary_simple``,
    ``scale``, ``angle_sum_err_max`` (rad), ``n_boundary_loops``.
    """
    v = np.asarray(vertices, dtype=float)
    f = np.asarray(faces, dtype=np.int64)
    uv = np.array(uv, dtype=float, copy=True)
    a = topo.signed_areas_2d(uv, f)
    if a.sum() < 0:
        uv[:, 0] = -uv[:, 0]
        a = -a
    area3 = topo.triangle_areas_3d(v, f)
    sum_abs = float(np.abs(a).sum())
    s = float(np.sqrt(area3.sum() / sum_abs)) if sum_abs > 0 else float("inf")

    edges, _ = topo.unique_edges(f)
    big = np.linalg.norm(v[edges[:, 1]] - v[edges[:, 0]], axis=1)
    small = np.linalg.norm(uv[edges[:, 1]] - uv[edges[:, 0]], axis=1)
    len_rel = np.abs(s * small - big) / big

    ang_abs = np.abs(topo.corner_angles(uv, f) - topo.corner_angles(v, f))
    area_rel = np.abs(s * s * a - area3) / area3

    loops = topo.boundary_loops(f)
    is_b = np.zeros(len(v), dtype=bool)
    for loop in loops:
        is_b[loop] = True
    interior = np.nonzero(~is_b)[0]
    sums = topo.angle_sums(uv, f, len(v))[interior]
    return {
        "len_err": float(len_rel.mean()),
        "len_err_max": float(len_rel.max()),
        "ang_err": float(ang_abs.mean()),
        "ang_err_max": float(ang_abs.max()),
        "area_err": float(area_rel.mean()),
        "area_err_max": float(area_rel.max()),
        "flips": int(np.sum(a <= 0)),
        "boundary_simple": bool(all(boundary_is_simple(uv, loop) for loop in loops)),
        "scale": s,
        "angle_sum_err_max": float(np.abs(sums - 2 * np.pi).max()) if len(interior) else 0.0,
        "n_boundary_loops": len(loops),
    }


def face_area_error(vertices: np.ndarray, faces: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """Per-face signed relative area error (s²·a − A) / A after the global rescale, (m,) float."""
    v = np.asarray(vertices, dtype=float)
    f = np.asarray(faces, dtype=np.int64)
    a = topo.signed_areas_2d(np.asarray(uv, dtype=float), f)
    if a.sum() < 0:
        a = -a
    area3 = topo.triangle_areas_3d(v, f)
    s2 = area3.sum() / max(float(np.abs(a).sum()), 1e-300)
    return (s2 * a - area3) / area3

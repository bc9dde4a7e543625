"""Support estimates of the orient stage that look at where the support lands.

Two estimates, both for one up direction ``u`` (unit, mesh frame) of a mesh:

:func:`landed_support`
    the mesh estimate, a compiled kernel (about 0.5 ms a direction at 30k faces). The surface
    is sampled once (:func:`surface_samples`: face centroids, large faces split). For a
    direction, every sample on a face that faces down steeply enough is a *source*; its support
    column goes straight down to the highest up-facing sample below it in the same cell of a
    grid perpendicular to ``u`` (the part itself), or to the bed when there is none. It returns
    the column volume (projected area x length) and the projected area of the sources that
    need a column at all (the area PrusaSlicer covers with dense interface layers).
:func:`sliced_support`
    the slicer estimate, more faithful and about ten times slower: the part is voxelised in
    the rotated pose (rays along ``u`` through a pixel grid, parity of the crossings), each
    layer ``L_k`` is a pixel mask, the overhang of layer ``k`` is ``L_k`` minus ``L_{k-1}``
    grown by one pixel, the layer height being chosen so that one pixel is ``dz / tan(critical
    angle)``: what a slicer's support detection computes (layer minus the layer below offset by
    ``dz / tan(threshold)``), then the support region is propagated down layer by layer,
    ``S_k = (S_{k+1} | O_{k+1}) & ~L_k``, so that it stops on the part or the bed. It returns
    the support volume (sum of |S_k| dz) and the overhang area (sum of |O_k|). It needs a
    closed mesh (parity); on an open one it is an estimate of an estimate.
"""

from __future__ import annotations

import numpy as np

from formulations._jit import njit

#: the sources' columns are looked up in cells this many sample spacings wide
CELL_SPACINGS = 2.0
#: at most this many sub-triangles per side when a large face is split
MAX_SPLIT = 24


def surface_samples(tri: np.ndarray, normals: np.ndarray, areas: np.ndarray, spacing: float):
    """Points covering the surface about ``spacing`` apart: (m, 3) points, (m, 3) normals, (m,)
    areas (summing to the face areas). A face of area ``a`` is split into ``k*k`` equal
    sub-triangles, ``k = ceil(sqrt(a) / spacing)`` (at most :data:`MAX_SPLIT`), one point each."""
    k_face = np.clip(np.ceil(np.sqrt(areas) / spacing), 1, MAX_SPLIT).astype(np.int64)
    pts, nrm, wts = [], [], []
    for k in np.unique(k_face):
        idx = np.flatnonzero(k_face == k)
        bary = _sub_centroids(int(k))                                  # (k*k, 3)
        p = np.einsum("sj,fjd->fsd", bary, tri[idx])                   # (f, k*k, 3)
        pts.append(p.reshape(-1, 3))
        nrm.append(np.repeat(normals[idx], len(bary), axis=0))
        wts.append(np.repeat(areas[idx] / len(bary), len(bary)))
    return np.vstack(pts), np.vstack(nrm), np.concatenate(wts)


def merge_samples(points, normals, weights, spacing: float, normal_bin: float = 0.25):
    """Samples merged per cube of side ``spacing`` (a grid anchored at the samples' lowest
    corner: moving the part does not change the merge) and per normal bin (components rounded to
    ``normal_bin``, about 14 degrees): area-weighted mean point and normal, summed area. A fine
    mesh keeps its shape at the spacing, sharp edges keep both faces' normals apart."""
    key = np.c_[np.floor((points - points.min(axis=0)) / spacing),
                np.round(normals / normal_bin)].astype(np.int64)
    inv = unique_rows_inverse(key)
    k = int(inv.max()) + 1
    w = np.bincount(inv, weights=weights, minlength=k)
    p = np.stack([np.bincount(inv, weights=weights * points[:, d], minlength=k) for d in range(3)], 1)
    n = np.stack([np.bincount(inv, weights=weights * normals[:, d], minlength=k) for d in range(3)], 1)
    nn = np.linalg.norm(n, axis=1, keepdims=True)
    return p / w[:, None], n / np.where(nn > 0, nn, 1.0), w


def unique_rows_inverse(key: np.ndarray) -> np.ndarray:
    """``np.unique(key, axis=0, return_inverse=True)[1]`` for an (n, d) int64 array, through one
    int64 code per row (mixed radix over the column ranges) when that fits, which is several
    times faster than the row-wise unique."""
    key = np.asarray(key, np.int64)
    if len(key) == 0:
        return np.zeros(0, np.int64)
    lo = key.min(axis=0)
    span = key.max(axis=0) - lo + 1
    if np.sum(np.log2(span.astype(float))) < 62:
        code = np.zeros(len(key), np.int64)
        for d in range(key.shape[1]):
            code = code * span[d] + (key[:, d] - lo[d])
        return np.unique(code, return_inverse=True)[1].ravel()
    return np.unique(key, axis=0, return_inverse=True)[1].ravel()


def _sub_centroids(k: int) -> np.ndarray:
    """Barycentric centroids of the k*k sub-triangles of a triangle split k times per side."""
    out = []
    for i in range(k):
        for j in range(k - i):
            out.append((i + 1 / 3, j + 1 / 3))
            if i + j < k - 1:
                out.append((i + 2 / 3, j + 2 / 3))
    b = np.array(out) / k
    return np.c_[1 - b.sum(axis=1), b]


def frame(u: np.ndarray) -> np.ndarray:
    """(3, 3) columns e1, e2, u: an orthonormal frame whose third axis is ``u``."""
    x, y, z = (float(c) for c in u)
    e1 = (0.0, z, -y) if abs(x) < 0.9 else (-z, 0.0, x)        # u x (1,0,0) or u x (0,1,0)
    n = (e1[0] ** 2 + e1[1] ** 2 + e1[2] ** 2) ** 0.5
    e1 = (e1[0] / n, e1[1] / n, e1[2] / n)
    e2 = (y * e1[2] - z * e1[1], z * e1[0] - x * e1[2], x * e1[1] - y * e1[0])
    return np.array([[e1[0], e2[0], x], [e1[1], e2[1], y], [e1[2], e2[2], z]])


def landed_support(points, normals, weights, u, zmin: float, cell: float, c_crit: float,
                   c_marg: float, gap_mm: float, cn=None) -> tuple[float, float, float, float]:
    """(column volume mm^3, projected overhang area mm^2, projected area of the columns that
    reach the bed from faces beyond the critical angle mm^2, projected area of the columns that
    land on the part mm^2) for up direction ``u``.

    Sources: samples with ``-n.u >= c_marg``, weighted by a ramp reaching 1 at ``c_crit`` (a step
    when they are equal). A column shorter than ``gap_mm`` (on the bed or touching the part
    below) needs nothing. The landing sample must be at least one cell below the source, so that
    a source does not land on its own neighbours. ``cn`` (``normals @ u``) is accepted for
    backward compatibility and not needed: the kernel computes it on the fly.
    """
    u = np.asarray(u, dtype=float)
    src, zs, z_land, hit = _landing(np.ascontiguousarray(points, dtype=float),
                                    np.ascontiguousarray(normals, dtype=float),
                                    frame(u), float(zmin), float(cell), float(c_marg))
    if len(src) == 0:
        return 0.0, 0.0, 0.0, 0.0
    dc = -(normals[src] @ u)
    if c_crit > c_marg:
        ramp = np.clip((dc - c_marg) / (c_crit - c_marg), 0.0, 1.0)
    else:
        ramp = (dc >= c_crit).astype(float)
    h = zs - z_land
    col = weights[src] * dc * (h > gap_mm)
    proj = col * ramp
    # the footing counts only columns a slicer builds for sure (beyond the critical angle)
    return (float(proj @ h), float(proj.sum()), float(col[~hit & (dc >= c_crit)].sum()),
            float(proj[hit].sum()))


@njit
def _landing(points, normals, f, zmin, cell, c_marg):
    """The landing search of :func:`landed_support` for the frame ``f`` (columns e1, e2, u):
    the sources (samples with ``n.u <= -c_marg``: index, height above the bed), and for each the
    height of the highest up-facing sample (``n.u > 0``) at least one ``cell`` below it in its
    cell of a grid of side ``cell`` perpendicular to u, and whether there is one. Up-facing
    samples are bucketed by cell once (a counting sort), then each source scans its bucket."""
    m = points.shape[0]
    ux, uy, uz = f[0, 2], f[1, 2], f[2, 2]
    kind = np.zeros(m, np.int8)                 # 1 source, 2 landing candidate
    qx = np.empty(m)
    qy = np.empty(m)
    qz = np.empty(m)
    ns = 0
    zsmax = -1e300
    for i in range(m):
        c = normals[i, 0] * ux + normals[i, 1] * uy + normals[i, 2] * uz
        if c <= -c_marg or c > 0.0:
            px, py, pz = points[i, 0], points[i, 1], points[i, 2]
            qx[i] = px * f[0, 0] + py * f[1, 0] + pz * f[2, 0]
            qy[i] = px * f[0, 1] + py * f[1, 1] + pz * f[2, 1]
            qz[i] = px * ux + py * uy + pz * uz - zmin
            if c <= -c_marg:
                kind[i] = 1
                ns += 1
                zsmax = max(zsmax, qz[i])
            else:
                kind[i] = 2
    src = np.empty(ns, np.int64)
    zs = np.empty(ns)
    z_land = np.zeros(ns)
    hit = np.zeros(ns, np.bool_)
    if ns == 0:
        return src, zs, z_land, hit
    x0, y0, x1, y1 = 1e300, 1e300, -1e300, -1e300
    for i in range(m):
        if kind[i] == 2 and qz[i] >= zsmax - cell:
            kind[i] = 0                         # above every source's reach
        if kind[i] != 0:
            x0 = min(x0, qx[i])
            y0 = min(y0, qy[i])
            x1 = max(x1, qx[i])
            y1 = max(y1, qy[i])
    ny = int((y1 - y0) / cell) + 1
    nc = (int((x1 - x0) / cell) + 1) * ny
    start = np.zeros(nc + 1, np.int64)
    cid = np.empty(m, np.int64)
    for i in range(m):
        if kind[i] != 0:
            cid[i] = int((qx[i] - x0) / cell) * ny + int((qy[i] - y0) / cell)
            if kind[i] == 2:
                start[cid[i] + 1] += 1
    for k in range(nc):
        start[k + 1] += start[k]
    fill = start[:-1].copy()
    lz = np.empty(start[nc])
    j = 0
    for i in range(m):
        if kind[i] == 2:
            lz[fill[cid[i]]] = qz[i]
            fill[cid[i]] += 1
    for i in range(m):
        if kind[i] == 1:
            src[j] = i
            z = qz[i]
            zs[j] = z
            best = -1e300
            lim = z - cell
            k = cid[i]
            for t in range(start[k], start[k + 1]):
                if best < lz[t] <= lim:
                    best = lz[t]
            if best > -1e300:
                hit[j] = True
                z_land[j] = best
            j += 1
    return src, zs, z_land, hit


@njit
def contact_area(normals, centroids, areas, u, zmin, c_bed, gap_mm):
    """Projected area of the faces within ``contact_angle`` of facing straight down
    (``-n.u >= c_bed``) and with their centroid within ``gap_mm`` of the bed."""
    ux, uy, uz = u[0], u[1], u[2]
    total = 0.0
    for i in range(normals.shape[0]):
        d = -(normals[i, 0] * ux + normals[i, 1] * uy + normals[i, 2] * uz)
        if d >= c_bed:
            z = centroids[i, 0] * ux + centroids[i, 1] * uy + centroids[i, 2] * uz - zmin
            if z <= gap_mm:
                total += areas[i] * d
    return total


def voxelize(tri_rot: np.ndarray, pixel: float, dz: float) -> np.ndarray:
    """(nz, nx, ny) bool occupancy of a closed triangle mesh given in its printing pose
    (``tri_rot`` (f, 3, 3), bed at z = 0): layer k is the section at z = (k + 1/2) dz, pixel
    (i, j) its point at the pixel's centre. Parity of the crossings of each vertical ray."""
    lo = tri_rot.reshape(-1, 3).min(axis=0)
    hi = tri_rot.reshape(-1, 3).max(axis=0)
    # a pixel grid offset by an irrational fraction: ray through a vertex or an edge is unlikely
    ox, oy = lo[0] - 0.5 * pixel * 0.7071, lo[1] - 0.5 * pixel * 0.6180
    nx = int(np.ceil((hi[0] - ox) / pixel)) + 1
    ny = int(np.ceil((hi[1] - oy) / pixel)) + 1
    nz = max(1, int(np.ceil(hi[2] / dz)))
    a, b, c = tri_rot[:, 0], tri_rot[:, 1], tri_rot[:, 2]
    det = (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (c[:, 0] - a[:, 0]) * (b[:, 1] - a[:, 1])
    ok = np.abs(det) > 1e-12
    a, b, c, det = a[ok], b[ok], c[ok], det[ok]
    xs = np.stack([a[:, 0], b[:, 0], c[:, 0]], 1)
    ys = np.stack([a[:, 1], b[:, 1], c[:, 1]], 1)
    i0 = np.ceil((xs.min(1) - ox) / pixel - 0.5).astype(np.int64)
    i1 = np.floor((xs.max(1) - ox) / pixel - 0.5).astype(np.int64)
    j0 = np.ceil((ys.min(1) - oy) / pixel - 0.5).astype(np.int64)
    j1 = np.floor((ys.max(1) - oy) / pixel - 0.5).astype(np.int64)
    wi = np.maximum(i1 - i0 + 1, 0)
    wj = np.maximum(j1 - j0 + 1, 0)
    cnt = wi * wj
    t = np.repeat(np.arange(len(a)), cnt)
    start = np.repeat(np.cumsum(cnt) - cnt, cnt)
    local = np.arange(len(t)) - start
    ii = i0[t] + local // np.maximum(wj[t], 1)
    jj = j0[t] + local % np.maximum(wj[t], 1)
    px = ox + (ii + 0.5) * pixel
    py = oy + (jj + 0.5) * pixel
    at, bt, ct, dt = a[t], b[t], c[t], det[t]
    l1 = ((px - at[:, 0]) * (ct[:, 1] - at[:, 1]) - (ct[:, 0] - at[:, 0]) * (py - at[:, 1])) / dt
    l2 = ((bt[:, 0] - at[:, 0]) * (py - at[:, 1]) - (px - at[:, 0]) * (bt[:, 1] - at[:, 1])) / dt
    inside = (l1 >= 0) & (l2 >= 0) & (l1 + l2 <= 1)
    z = at[:, 2] + l1 * (bt[:, 2] - at[:, 2]) + l2 * (ct[:, 2] - at[:, 2])
    ii, jj, z = ii[inside], jj[inside], z[inside]
    k = np.clip(np.ceil(z / dz - 0.5).astype(np.int64), 0, nz)
    flips = np.bincount((k * nx + ii) * ny + jj, minlength=(nz + 1) * nx * ny) & 1
    occ = np.bitwise_xor.accumulate(flips.reshape(nz + 1, nx, ny).astype(np.uint8), axis=0)
    return occ[:nz].astype(bool)


def _grow(a: np.ndarray) -> np.ndarray:
    """Each layer of ``a`` grown by one pixel (4-neighbourhood)."""
    g = a.copy()
    g[:, 1:] |= a[:, :-1]
    g[:, :-1] |= a[:, 1:]
    g[:, :, 1:] |= a[:, :, :-1]
    g[:, :, :-1] |= a[:, :, 1:]
    return g


def sliced_support(tri_rot: np.ndarray, pixel: float, critical_angle_deg: float,
                   grow_mm: float = 1.0) -> tuple[float, float, float]:
    """(support volume mm^3, overhang area mm^2, area where support lands on the part mm^2) of a
    closed mesh in its printing pose, from its voxel layers (see the module docstring). Layer
    height ``pixel * tan(critical)``. The overhang regions are grown by ``grow_mm`` (rounded to
    whole pixels) before the support is propagated down, as a slicer widens its contact areas: with
    it the estimate follows PrusaSlicer's support over the sphere of directions much better
    (rank correlation of the volume over 40 / 30 directions of a scanned bunny / armadillo
    scaled to 40 mm: 0.79 / 0.88 with 1 mm, 0.71 / 0.79 without)."""
    dz = pixel * np.tan(np.deg2rad(critical_angle_deg))
    occ = voxelize(tri_rot, pixel, dz)
    if len(occ) < 2:
        return 0.0, 0.0, 0.0
    over = np.zeros_like(occ)
    over[1:] = occ[1:] & ~_grow(occ)[:-1]          # the first layer lies on the bed
    for _ in range(round(grow_mm / pixel)):
        over |= _grow(over) & ~occ                 # widened into the air beside the part
    sup = np.zeros(occ.shape[1:], bool)
    volume = landed = 0
    for k in range(len(occ) - 2, -1, -1):
        down = sup | over[k + 1]
        sup = down & ~occ[k]
        landed += int(np.count_nonzero(down & occ[k]))
        volume += int(np.count_nonzero(sup))
    px2 = pixel * pixel
    return float(volume * px2 * dz), float(over.sum() * px2), float(landed * px2)

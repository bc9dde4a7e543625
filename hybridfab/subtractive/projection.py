"""2D logo paths -> points on the surface (thesis §4.2.5), two ways.

Flattening projection: the logo is placed in the flattened plane of the patch (its centre at
the placement point's image, rotated by the in-plane angle from the surface's +X direction),
each segment is split where it crosses a triangle edge of the flattened mesh (so that every
segment lies in one triangle), each point's triangle is found with a KD-tree over triangle
centroids plus a vectorised barycentric test, and the point is mapped back with its barycentric
coordinates to the 3D triangle; its tool axis is the barycentric blend of the triangle's corner
normals (vertex normals split at sharp edges: :func:`hybridfab.subtractive.patch.corner_normals`).

Orthogonal projection (the baseline): the same steps with the mesh's own XY coordinates as
the plane, i.e. the logo dropped straight down onto the surface.

Metrics (thesis eq. 5-4): for consecutive carve points, l2d = |p_i+1 - p_i| in the logo plane
and l3d = |P_i+1 - P_i| in 3D; mean and max |l2d - l3d| (mm, at the stated point spacing) and
relative (per mm of path).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from hybridfab.errors import UserError


@dataclass(frozen=True)
class Placement:
    """A similarity from the logo plane (u, v) to a mapping plane: q = origin + u e1 + v e2."""

    origin: np.ndarray   # (2,)
    e1: np.ndarray       # (2,) unit
    e2: np.ndarray       # (2,) unit, e1 turned +90 deg

    def to_plane(self, uv_logo: np.ndarray) -> np.ndarray:
        uv_logo = np.asarray(uv_logo, float)
        return self.origin + uv_logo[:, :1] * self.e1 + uv_logo[:, 1:2] * self.e2

    def to_logo(self, q: np.ndarray) -> np.ndarray:
        d = np.asarray(q, float) - self.origin
        return np.c_[d @ self.e1, d @ self.e2]


def _rot(d: np.ndarray, angle_rad: float) -> tuple[np.ndarray, np.ndarray]:
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    e1 = np.array([c * d[0] - s * d[1], s * d[0] + c * d[1]])
    e1 /= np.linalg.norm(e1)
    return e1, np.array([-e1[1], e1[0]])


def reference_tangent(normal: np.ndarray) -> np.ndarray:
    """World +X projected into the tangent plane (world +Y when the normal is close to X)."""
    n = np.asarray(normal, float)
    for ref in (np.array([1.0, 0, 0]), np.array([0, 1.0, 0])):
        t = ref - (ref @ n) * n
        if np.linalg.norm(t) > 0.2:
            return t / np.linalg.norm(t)
    raise AssertionError("no tangent reference")  # unreachable: X and Y cannot both be parallel to n


def flattened_placement(patch, angle_deg: float) -> Placement:
    """The logo's frame in the patch's flattened plane: its origin is the image of the
    placement point; e1 the image of the tangent reference direction turned by ``angle_deg``."""
    if patch.uv is None:
        raise ValueError("the patch has not been flattened")
    f = patch.faces[patch.face]
    A, B, C = patch.vertices[f]
    a, b, c = patch.uv[f]
    from hybridfab.subtractive.patch import barycentric_3d

    bary = barycentric_3d(patch.vertices[f], patch.point)
    origin = bary @ patch.uv[f]
    # the affine map of this triangle, 3D tangent plane -> uv
    J = np.c_[b - a, c - a] @ np.linalg.pinv(np.c_[B - A, C - A])
    d = J @ reference_tangent(patch.normal)
    e1, e2 = _rot(d / np.linalg.norm(d), math.radians(angle_deg))
    return Placement(origin, e1, e2)


def orthogonal_placement(patch, angle_deg: float) -> Placement:
    """The logo's frame in the XY plane: centre above the placement point, e1 = X turned."""
    e1, e2 = _rot(np.array([1.0, 0.0]), math.radians(angle_deg))
    return Placement(np.asarray(patch.point[:2], float), e1, e2)


# -- resampling and splitting ----------------------------------------------------------------------
def resample(poly: np.ndarray, spacing_mm: float) -> np.ndarray:
    """Insert points so that no segment is longer than ``spacing_mm``; corners are kept."""
    poly = np.asarray(poly, float)
    seg = np.diff(poly, axis=0)
    length = np.linalg.norm(seg, axis=1)
    keep = length > 1e-12
    poly = np.vstack([poly[:1], poly[1:][keep]])
    seg, length = seg[keep], length[keep]
    if len(seg) == 0:
        return poly
    k = np.maximum(1, np.ceil(length / spacing_mm - 1e-9).astype(np.int64))
    owner = np.repeat(np.arange(len(seg)), k)
    t = (np.arange(k.sum()) - np.repeat(np.cumsum(k) - k, k)) / np.repeat(k, k)
    pts = poly[:-1][owner] + seg[owner] * t[:, None]
    return np.vstack([pts, poly[-1:]])


@dataclass(frozen=True)
class PlaneMesh:
    """A triangulation in a mapping plane with a KD-tree over its triangle centroids."""

    xy: np.ndarray           # (n, 2)
    faces: np.ndarray        # (m, 3)
    inv: np.ndarray          # (m, 2, 2) inverse of [b - a, c - a]
    valid: np.ndarray        # (m,) bool: non-degenerate in this plane
    tree: object

    @classmethod
    def build(cls, xy: np.ndarray, faces: np.ndarray) -> PlaneMesh:
        from scipy.spatial import cKDTree

        xy = np.asarray(xy, float)
        faces = np.asarray(faces, np.int64)
        a, b, c = xy[faces[:, 0]], xy[faces[:, 1]], xy[faces[:, 2]]
        m = np.stack([b - a, c - a], axis=-1)            # columns b-a, c-a
        det = m[:, 0, 0] * m[:, 1, 1] - m[:, 0, 1] * m[:, 1, 0]
        scale = np.maximum(np.linalg.norm(b - a, axis=1) * np.linalg.norm(c - a, axis=1), 1e-300)
        valid = np.abs(det) > 1e-12 * scale
        safe = np.where(valid, det, 1.0)
        inv = np.stack([np.stack([m[:, 1, 1], -m[:, 0, 1]], -1),
                        np.stack([-m[:, 1, 0], m[:, 0, 0]], -1)], -2) / safe[:, None, None]
        return cls(xy, faces, inv, valid, cKDTree((a + b + c) / 3))

    def barycentric(self, q: np.ndarray, tri: np.ndarray) -> np.ndarray:
        """Barycentric coordinates (..., 3) of points q (..., 2) in triangles tri (...)."""
        a = self.xy[self.faces[tri, 0]]
        st = np.einsum("...ij,...j->...i", self.inv[tri], q - a)
        return np.concatenate([1 - st.sum(-1, keepdims=True), st], axis=-1)

    def locate(self, q: np.ndarray, tol: float = 1e-9) -> tuple[np.ndarray, np.ndarray]:
        """Triangle (N,) and barycentric coordinates (N, 3) of points q (N, 2); triangle -1 for
        points outside the mesh."""
        q = np.asarray(q, float)
        n = len(q)
        tri = -np.ones(n, np.int64)
        bary = np.zeros((n, 3))
        todo = np.arange(n)
        m = len(self.faces)
        for k in (1, 8, 32, 128):
            if not todo.size:
                break
            kk = min(k, m)
            _, cand = self.tree.query(q[todo], k=kk)
            cand = np.asarray(cand).reshape(len(todo), kk)
            bc = self.barycentric(q[todo, None, :], cand)
            score = np.where(self.valid[cand], bc.min(-1), -np.inf)
            best = np.argmax(score, axis=1)
            ok = score[np.arange(len(todo)), best] >= -tol
            rows = todo[ok]
            tri[rows] = cand[ok, best[ok]]
            bary[rows] = bc[ok, best[ok]]
            todo = todo[~ok]
        return tri, bary

    def split_and_locate(self, q: np.ndarray, breaks: np.ndarray, max_rounds: int = 100):
        """Insert the crossings of each segment q[i] -> q[i+1] with the triangle edges, and
        locate every point.

        Segments whose ends lie in different triangles get their crossings with the edges of
        both end triangles (the exit of one, the entry of the other); the new points are
        located and the step repeats until every segment lies in one closed triangle (both
        of its ends inside or on the boundary of the same triangle, so that its chord on the
        surface stays in that triangle's plane). A segment that still spans two triangles
        but crosses no edge of either within the tolerances (it passes through, or within
        rounding of, a vertex they share) is split at its midpoint, so every round makes
        progress. Vectorised per round; a segment crossing k triangles needs about k / 2
        rounds.

        q : (N, 2); breaks : (N,) bool -- True where a new polyline starts at i (no segment
        from i-1). Returns (points (M, 2), pos (M,) float position i + t along the input,
        triangle (M,), barycentric (M, 3)); triangle -1 for points outside the mesh.
        """
        pts = np.asarray(q, float)
        pos = np.arange(len(pts), dtype=float)
        brk = np.asarray(breaks, bool)
        tri, bary = self.locate(pts)
        F = self.faces
        for _ in range(max_rounds):
            ta, tb = tri[:-1], tri[1:]
            sid = np.flatnonzero(~brk[1:] & (ta != tb) & (ta >= 0) & (tb >= 0))
            if sid.size:  # settled: one end lies in the other's closed triangle
                in_a = self.barycentric(pts[sid + 1], ta[sid]).min(-1) >= -1e-9
                in_b = self.barycentric(pts[sid], tb[sid]).min(-1) >= -1e-9
                sid = sid[~((in_a & self.valid[ta[sid]]) | (in_b & self.valid[tb[sid]]))]
            if not sid.size:
                break
            ends = np.concatenate([F[ta[sid]], F[tb[sid]]], axis=1)           # (S, 6)
            nxt = np.concatenate([F[ta[sid]][:, [1, 2, 0]], F[tb[sid]][:, [1, 2, 0]]], axis=1)
            p0, p1 = self.xy[ends], self.xy[nxt]                               # (S, 6, 2)
            a = pts[sid][:, None, :]
            d = (pts[sid + 1] - pts[sid])[:, None, :]
            e = p1 - p0
            den = d[..., 0] * e[..., 1] - d[..., 1] * e[..., 0]
            w = p0 - a
            par = np.abs(den) > 1e-15
            dd = np.where(par, den, 1.0)
            t = (w[..., 0] * e[..., 1] - w[..., 1] * e[..., 0]) / dd
            u = (w[..., 0] * d[..., 1] - w[..., 1] * d[..., 0]) / dd
            hit = par & (t > 1e-9) & (t < 1 - 1e-9) & (u >= -1e-12) & (u <= 1 + 1e-12)
            rows, cols = np.nonzero(hit)
            lost = np.flatnonzero(~hit.any(axis=1))        # no crossing found: halve it
            i = np.concatenate([sid[rows], sid[lost]])
            tt = np.concatenate([t[rows, cols], np.full(len(lost), 0.5)])
            new_pos = pos[i] + tt * (pos[i + 1] - pos[i])
            new_pts = pts[i] + tt[:, None] * (pts[i + 1] - pts[i])
            new_pos, first = np.unique(np.round(new_pos, 12), return_index=True)
            new_pts = new_pts[first]
            fresh = ~np.isin(new_pos, np.round(pos, 12))
            if not fresh.any():
                break
            new_pos, new_pts = new_pos[fresh], new_pts[fresh]
            nt, nb = self.locate(new_pts)
            order = np.argsort(np.concatenate([pos, new_pos]), kind="stable")
            pos = np.concatenate([pos, new_pos])[order]
            pts = np.concatenate([pts, new_pts])[order]
            brk = np.concatenate([brk, np.zeros(len(new_pos), bool)])[order]
            tri = np.concatenate([tri, nt])[order]
            bary = np.concatenate([bary, nb])[order]
        return pts, pos, tri, bary


@dataclass(frozen=True)
class MappedPath:
    """Points of the carving path on the surface, per method.

    logo : (N, 2) mm, the point in the logo's plane; points : (N, 3) mm on the surface (part
    frame); normals : (N, 3) unit tool axes; faces : (N,) patch triangle; path : (N,) index of
    the polyline each point belongs to (consecutive points with the same index are carved)
    """

    method: str
    logo: np.ndarray
    points: np.ndarray
    normals: np.ndarray
    faces: np.ndarray
    path: np.ndarray


def map_paths(polylines: list, patch, plane_xy: np.ndarray, placement: Placement, spacing_mm: float,
              method: str, mesh: PlaneMesh | None = None) -> MappedPath:
    """Resample, place, split at triangle edges, locate and map ``polylines`` (logo plane, mm)
    through the triangulation ``plane_xy`` of ``patch`` (flattened uv or the XY coordinates)."""
    if not (spacing_mm > 0 and np.isfinite(spacing_mm)):
        raise UserError(f"the point spacing must be a positive number of mm, got {spacing_mm}")
    mesh = mesh or PlaneMesh.build(plane_xy, patch.faces)
    pieces = [resample(p, spacing_mm) for p in polylines]
    owner = np.repeat(np.arange(len(pieces)), [len(p) for p in pieces])
    logo = np.vstack(pieces)
    q = placement.to_plane(logo)
    breaks = np.r_[True, owner[1:] != owner[:-1]]
    q2, pos, tri, bary = mesh.split_and_locate(q, breaks)
    idx = np.minimum(np.floor(pos).astype(np.int64), len(q) - 1)
    path = owner[idx]
    logo2 = placement.to_logo(q2)
    out = tri < 0
    if out.any():
        k = int(np.flatnonzero(out)[0])
        raise UserError(f"the logo does not fit on the reachable patch ({method} projection): "
                        f"{int(out.sum())} of {len(q2)} points fall outside it, the first at logo "
                        f"(u, v) = ({logo2[k, 0]:.2f}, {logo2[k, 1]:.2f}) mm; make it smaller, "
                        f"move it (--at) or use a machine with more tilt")
    f = patch.faces[tri]
    pts = np.einsum("ni,nij->nj", bary, patch.vertices[f])
    nrm = patch.axis_at(tri, bary)
    return MappedPath(method, logo2, pts, nrm, tri, path)


def length_errors(mapped: MappedPath, spacing_mm: float) -> dict:
    """Thesis eq. 5-4 over consecutive carve points: |l2d - l3d| absolute and relative."""
    same = mapped.path[1:] == mapped.path[:-1]
    l2 = np.linalg.norm(np.diff(mapped.logo, axis=0), axis=1)[same]
    l3 = np.linalg.norm(np.diff(mapped.points, axis=0), axis=1)[same]
    err = np.abs(l2 - l3)
    pos = l2 > 1e-12
    return {
        "method": mapped.method,
        "spacing_mm": float(spacing_mm),
        "n_points": int(len(mapped.points)),
        "n_segments": int(same.sum()),
        "mean_segment_mm": float(l2.mean()) if l2.size else 0.0,
        "length_2d_mm": float(l2.sum()),
        "length_3d_mm": float(l3.sum()),
        "mean_abs_error_mm": float(err.mean()) if err.size else 0.0,
        "max_abs_error_mm": float(err.max()) if err.size else 0.0,
        "mean_rel_error": float(np.mean(err[pos] / l2[pos])) if pos.any() else 0.0,
        "max_rel_error": float(np.max(err[pos] / l2[pos])) if pos.any() else 0.0,
        "total_rel_error": float(err.sum() / l2.sum()) if l2.sum() > 0 else 0.0,
    }


def project(polylines: list, patch, method: str, *, angle_deg: float = 0.0, spacing_mm: float = 0.5
            ) -> MappedPath:
    """Map the logo with ``method`` "flatten" (patch.uv) or "orthogonal" (XY drop)."""
    if method == "flatten":
        return map_paths(polylines, patch, patch.uv, flattened_placement(patch, angle_deg), spacing_mm,
                         method)
    if method == "orthogonal":
        return map_paths(polylines, patch, patch.vertices[:, :2], orthogonal_placement(patch, angle_deg),
                         spacing_mm, method)
    raise UserError(f"unknown projection {method!r}; choose flatten or orthogonal")

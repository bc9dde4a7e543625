"""The reachable surface patch under the logo, and its flattening (thesis §4.2.4).

Reachable faces are those whose outward normal lies within the head's tilt range of +Z (the
thesis keeps n_z > 0, i.e. a tilt range of 90 deg). The patch is the edge-connected component
of reachable faces that contains the placement point, optionally trimmed to a radius around it
(a smaller patch flattens with less distortion on doubly-curved parts). It is flattened by the
flatten stage (:func:`solvers.solve_with_chain`) and carries the tool axis at each face's
corners: the angle-weighted normals of the reachable faces round that corner's vertex that lie
within :data:`CREASE_DEG` of the face's own normal (interpolating them is ~50x closer to the true
normal than the face normal on a 1 mm mesh). Normals are split at sharp edges: a flat face next
to a chamfer or a wall keeps its own normal at every corner, so the axis on a flat top is the
plane's normal however the top is triangulated (one fan, rings, two triangles), while on a smooth
surface the corners of neighbouring faces share one normal and the axis varies continuously.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from hybridfab.errors import UserError


@dataclass(frozen=True)
class Patch:
    """A surface patch and its flattening.

    vertices : (n, 3) float, mm (part frame); faces : (m, 3) int; normals : (n, 3) unit vertex
    normals; uv : (n, 2) float, mm, flattened (None until flattened); mesh_faces : (m,) int --
    index of each face in the source mesh; point : (3,) placement point on the surface;
    face : int -- patch face containing it; normal : (3,) surface normal there;
    corner_normals : (m, 3, 3) unit normal at each face's corners, split at sharp edges
    (:func:`corner_normals`; None: the vertex normals). :meth:`axis_at` interpolates them.
    """

    vertices: np.ndarray
    faces: np.ndarray
    normals: np.ndarray
    mesh_faces: np.ndarray
    point: np.ndarray
    face: int
    normal: np.ndarray
    uv: np.ndarray | None = None
    flatten: dict = field(default_factory=dict)   # the flattening Result (to_dict) + attempts
    notes: list = field(default_factory=list)
    corner_normals: np.ndarray | None = None

    def with_uv(self, uv: np.ndarray, flatten: dict) -> Patch:
        import dataclasses

        return dataclasses.replace(self, uv=np.asarray(uv, float), flatten=flatten, notes=list(self.notes))

    def corner_poses(self) -> tuple[np.ndarray, np.ndarray]:
        """Every distinct (vertex, corner normal) pair of the patch: (points (k, 3), axes (k, 3))."""
        cn = self.normals[self.faces] if self.corner_normals is None else self.corner_normals
        both = np.c_[self.vertices[self.faces].reshape(-1, 3), cn.reshape(-1, 3)]
        both = np.unique(both, axis=0)
        return both[:, :3], both[:, 3:]

    def axis_at(self, tri: np.ndarray, bary: np.ndarray) -> np.ndarray:
        """Unit surface normals (N, 3) at points given by patch face ``tri`` (N,) and barycentric
        coordinates ``bary`` (N, 3): the blend of that face's corner normals."""
        cn = self.normals[self.faces] if self.corner_normals is None else self.corner_normals
        n = np.einsum("ni,nij->nj", np.asarray(bary, float), cn[np.asarray(tri)])
        return n / np.linalg.norm(n, axis=1, keepdims=True)


#: margin of the default patch around the logo's circumscribed circle (mm)
PATCH_MARGIN_MM = 4.0


def default_radius_mm(size_mm) -> float:
    """Default patch radius for a logo of ``size_mm`` (w, h): its half diagonal plus a margin.
    A patch trimmed close to the logo flattens with less distortion on doubly-curved parts
    (sphere cap R 40, letter 40 mm: max length error 0.019 mm at this radius, 0.024 mm with
    the whole cap); the job widens it when the logo does not fit."""
    w, h = size_mm
    return 0.5 * math.hypot(w, h) + PATCH_MARGIN_MM


def face_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Unit normals (m, 3) of CCW faces."""
    v = vertices[faces]
    n = np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0])
    return n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)


def vertex_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Angle-weighted vertex normals (n, 3) from ``faces`` only (vertices used by no face get 0)."""
    v = vertices[faces]
    fn = face_normals(vertices, faces)
    out = np.zeros_like(vertices, dtype=float)
    for k in range(3):
        e1 = v[:, (k + 1) % 3] - v[:, k]
        e2 = v[:, (k + 2) % 3] - v[:, k]
        cos = np.sum(e1 * e2, 1) / np.maximum(np.linalg.norm(e1, axis=1) * np.linalg.norm(e2, axis=1), 1e-300)
        ang = np.arccos(np.clip(cos, -1, 1))
        np.add.at(out, faces[:, k], fn * ang[:, None])
    norm = np.linalg.norm(out, axis=1, keepdims=True)
    return np.divide(out, norm, out=np.zeros_like(out), where=norm > 0)


#: normals of faces meeting at a vertex at more than this angle are not blended (a sharp edge:
#: a 45 deg chamfer, a wall); smooth meshes meet at far less (a 64-sided cylinder: 5.6 deg)
CREASE_DEG = 30.0
#: corner pairs handled at once by :func:`corner_normals` (memory: ~100 bytes a pair)
PAIRS_PER_CHUNK = 4_000_000


def corner_angles(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Interior angle (m, 3), rad, of each face at each of its corners."""
    v = vertices[faces]
    out = np.empty(faces.shape, float)
    for k in range(3):
        e1 = v[:, (k + 1) % 3] - v[:, k]
        e2 = v[:, (k + 2) % 3] - v[:, k]
        cos = np.sum(e1 * e2, 1) / np.maximum(np.linalg.norm(e1, axis=1) * np.linalg.norm(e2, axis=1), 1e-300)
        out[:, k] = np.arccos(np.clip(cos, -1, 1))
    return out


def corner_normals(vertices: np.ndarray, faces: np.ndarray, crease_deg: float = CREASE_DEG) -> np.ndarray:
    """Unit normal (m, 3, 3) at each face's corners: the angle-weighted mean of the normals of
    the faces round that vertex whose normal is within ``crease_deg`` of this face's normal
    (the face itself always counts, so a corner never gets a zero normal)."""
    v = np.asarray(vertices, float)
    f = np.asarray(faces, np.int64)
    m = len(f)
    fn = face_normals(v, f)
    vert = f.ravel()
    face = np.repeat(np.arange(m), 3)
    w = corner_angles(v, f).ravel()
    order = np.argsort(vert, kind="stable")
    vs, fs, ws = vert[order], face[order], w[order]
    first = np.r_[True, vs[1:] != vs[:-1]]
    start = np.flatnonzero(first)
    size = np.diff(np.r_[start, len(vs)])
    grp = np.cumsum(first) - 1
    s, d = start[grp], size[grp]                    # each sorted corner's vertex group
    cos_crease = math.cos(math.radians(crease_deg))
    acc = np.zeros((len(vs), 3))
    # every pair of corners at one vertex, in chunks of PAIRS_PER_CHUNK (a fan's hub has many)
    ends = np.cumsum(d)
    lo = 0
    while lo < len(vs):
        hi = max(lo + 1, int(np.searchsorted(ends, ends[lo] - d[lo] + PAIRS_PER_CHUNK, side="right")))
        dd = d[lo:hi]
        ii = np.repeat(np.arange(lo, hi), dd)
        off = np.arange(len(ii)) - np.repeat(np.cumsum(dd) - dd, dd)
        jj = s[ii] + off
        keep = np.sum(fn[fs[ii]] * fn[fs[jj]], axis=1) >= cos_crease
        np.add.at(acc, ii[keep], fn[fs[jj[keep]]] * ws[jj[keep], None])
        lo = hi
    out = np.empty_like(acc)
    out[order] = acc
    out = out.reshape(m, 3, 3)
    norm = np.linalg.norm(out, axis=2, keepdims=True)
    flat = np.broadcast_to(fn[:, None, :], out.shape)
    return np.where(norm > 1e-12, out / np.maximum(norm, 1e-300), flat)


def reachable_mask(vertices: np.ndarray, faces: np.ndarray, tilt_max_deg: float) -> np.ndarray:
    """(m,) bool: faces whose normal is strictly within ``tilt_max_deg`` of +Z."""
    return face_normals(vertices, faces)[:, 2] > math.cos(math.radians(min(tilt_max_deg, 90.0))) + 1e-12


def _components(faces: np.ndarray, keep: np.ndarray) -> np.ndarray:
    """Edge-connected component label per face (-1 where not kept)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    idx = np.flatnonzero(keep)
    f = faces[idx]
    m = len(idx)
    e = np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1)
    owner = np.tile(np.arange(m), 3)
    order = np.lexsort((e[:, 1], e[:, 0]))
    e, owner = e[order], owner[order]
    same = np.all(e[1:] == e[:-1], axis=1)
    a, b = owner[:-1][same], owner[1:][same]
    g = coo_matrix((np.ones(len(a)), (a, b)), shape=(m, m))
    _, lab = connected_components(g, directed=False)
    out = -np.ones(len(faces), np.int64)
    out[idx] = lab
    return out


def _drop_bowties(faces: np.ndarray, keep: np.ndarray, seed_face: int) -> np.ndarray:
    """Remove faces so that no vertex joins two fans only at a point (flattening needs a
    manifold disk); keeps the fan with more faces, never the seed face's."""
    keep = keep.copy()
    for _ in range(10):
        f = faces[keep]
        ids = np.flatnonzero(keep)
        half = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
        key = half[:, 0] * (faces.max() + 1) + half[:, 1]
        rkey = half[:, 1] * (faces.max() + 1) + half[:, 0]
        boundary = half[~np.isin(key, rkey)]
        deg = np.bincount(boundary[:, 0], minlength=faces.max() + 1)
        bad = np.flatnonzero(deg > 1)
        if not bad.size:
            return keep
        for v in bad:
            around = ids[np.any(f == v, axis=1)]
            sub = np.zeros(len(faces), bool)
            sub[around] = True
            lab = _components(faces, sub)[around]
            counts = np.bincount(lab)
            best = lab[around == seed_face][0] if seed_face in around else int(np.argmax(counts))
            keep[around[lab != best]] = False
        lab_all = _components(faces, keep)
        keep &= lab_all == lab_all[seed_face]
    return keep


def closest_surface_point(vertices, faces, at) -> tuple[np.ndarray, int, float]:
    """Closest point on a triangle soup to ``at`` (3,): (point, face index, distance)."""
    import trimesh

    m = trimesh.Trimesh(vertices, faces, process=False)
    pts, dist, tri = trimesh.proximity.closest_point(m, np.asarray(at, float)[None])
    return pts[0], int(tri[0]), float(dist[0])


def default_placement(vertices: np.ndarray, faces: np.ndarray, reach: np.ndarray) -> np.ndarray:
    """The top of the part above its bounding-box centre (the highest reachable surface point
    on the vertical line through it), or the highest reachable vertex if the line misses."""
    import trimesh

    lo, hi = vertices.min(axis=0), vertices.max(axis=0)
    m = trimesh.Trimesh(vertices, faces[reach], process=False)
    origin = np.array([[(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, hi[2] + 10.0]])
    loc, _, _ = m.ray.intersects_location(origin, np.array([[0.0, 0.0, -1.0]]))
    if len(loc):
        return loc[np.argmax(loc[:, 2])]
    used = np.unique(faces[reach])
    return vertices[used[np.argmax(vertices[used, 2])]]


def extract_patch(vertices, faces, at, tilt_max_deg: float, radius_mm: float | None = None,
                  snap_mm: float = 2.0, crease_deg: float = CREASE_DEG) -> Patch:
    """The reachable patch under ``at`` (None: :func:`default_placement`).

    radius_mm : keep faces that come within this distance of the placement point (None or
    0: the whole reachable component). snap_mm : ``at`` may lie this far off the surface.
    crease_deg : faces meeting at more than this are not blended into the tool axis
    (:func:`corner_normals`; 180: every reachable face round a vertex is, as plain vertex
    normals -- for a surface whose every edge is sharp, such as layers as stacked slabs).
    """
    v = np.asarray(vertices, float)
    f = np.asarray(faces, np.int64)
    reach = reachable_mask(v, f, tilt_max_deg)
    if not reach.any():
        raise UserError(f"no face of the part is reachable with the head's tilt range "
                        f"({tilt_max_deg:g} deg from vertical)")
    if at is None:
        at = default_placement(v, f, reach)
    point, face, dist = closest_surface_point(v, f, at)
    notes = []
    if dist > snap_mm:
        raise UserError(f"the placement point {np.round(at, 3).tolist()} is {dist:.2f} mm from the "
                        f"part's surface (more than {snap_mm:g} mm); give a point on the surface")
    if dist > 1e-6:
        notes.append(f"placement point snapped {dist:.4f} mm onto the surface")
    if not reach[face]:
        tilt = math.degrees(math.acos(np.clip(face_normals(v, f[face:face + 1])[0, 2], -1, 1)))
        raise UserError(f"the placement point lies on a face tilted {tilt:.1f} deg from vertical; "
                        f"the head reaches {tilt_max_deg:g} deg at most; place the logo elsewhere")
    keep = reach.copy()
    if radius_mm:
        import trimesh

        cand = np.flatnonzero(reach)
        closest = trimesh.triangles.closest_point(v[f[cand]], np.broadcast_to(point, (len(cand), 3)))
        near = np.zeros(len(f), bool)
        near[cand] = np.linalg.norm(closest - point, axis=1) <= radius_mm
        keep &= near
        keep[face] = True
    lab = _components(f, keep)
    keep = lab == lab[face]
    keep = _drop_bowties(f, keep, face)
    ids = np.flatnonzero(keep)
    used, inv = np.unique(f[ids], return_inverse=True)
    pf = inv.reshape(-1, 3)
    normals_all = vertex_normals(v, f[reach])
    row = np.cumsum(reach) - 1                       # face index -> row of f[reach]
    corners = corner_normals(v, f[reach], crease_deg)[row[ids]]
    pv = v[used]
    pn = normals_all[used]
    local = int(np.flatnonzero(ids == face)[0])
    bary = barycentric_3d(pv[pf[local]], point)
    n0 = bary @ corners[local]
    n0 = n0 / np.linalg.norm(n0)
    return Patch(pv, pf, pn, ids, point, local, n0, notes=notes, corner_normals=corners)


def barycentric_3d(tri: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Barycentric coordinates (3,) of ``p`` projected into triangle ``tri`` (3, 3)."""
    a, b, c = tri
    e1, e2, d = b - a, c - a, p - a
    m = np.array([[e1 @ e1, e1 @ e2], [e1 @ e2, e2 @ e2]])
    s, t = np.linalg.solve(m, [d @ e1, d @ e2])
    return np.array([1 - s - t, s, t])


def flatten_patch(patch: Patch, chain=None, *, time_limit_s: float = 30.0, seed: int = 0, driver=None) -> Patch:
    """Flatten ``patch`` with the flatten stage: the ``driver``'s flatten plan, or ``chain`` (a
    solver name or a list tried in order; default the driver's default chain); the result and
    every attempt are kept in ``patch.flatten``."""
    from formulations.errors import InvalidProblem
    from formulations.flatten import FlattenProblem
    from hybridfab.driver import DEFAULT_CHAINS, Driver, StagePlan

    try:
        problem = FlattenProblem(patch.vertices, patch.faces, name="carve patch")
    except InvalidProblem as exc:
        raise UserError(f"the reachable patch under the logo cannot be flattened: {exc}") from None
    if driver is None:
        names = DEFAULT_CHAINS["flatten"] if chain is None else ((chain,) if isinstance(chain, str) else tuple(chain))
        driver = Driver({"flatten": StagePlan("flatten", names, time_limit_s, seed=seed)})
    n = len(driver.log.calls)
    res = driver.solve("flatten", problem, label="carve patch")
    attempts = driver.log.calls[n].attempts
    if not res.status.has_solution:
        raise UserError(f"flattening the patch failed ({res.solver}: {res.status}); "
                        f"try another --flatten-solver")
    info = {"result": res.to_dict(), "attempts": [a.to_dict() for a in attempts],
            "n_vertices": problem.n, "n_faces": problem.n_faces}
    return patch.with_uv(np.asarray(res.solution, float), info)

"""The surface the printer really made, and the groove depth measured against its beads.

A printed part is its extrusion beads: one bead per extrusion segment, ``w`` wide (the segment's
extrusion width), filling its layer's slab ``[z_top - h, z_top]``. Its outside is stepped by the
layers (up to ``h / 2`` above or below the designed surface on a slope) and its walls stand where
the external perimeter's bead is: the perimeter's centre line offset outwards by ``w / 2``.

- :func:`layer_regions`: per layer, the region its beads cover as seen from outside: the area
  enclosed by the external perimeter loops (even-odd, so holes stay holes) plus those loops'
  beads (each loop offset by its half width), plus the beads of gap fill and of islands printed
  without an external perimeter (walls too thin for one). Skirt, brim, support and wipe tower
  are not the part: they are removed after printing.
- :func:`as_printed_mesh`: the watertight surface of the stacked layer prisms (side walls, and
  between two layers the part of each region the other does not cover; layers with equal
  regions are merged first).
- :func:`bead_depth`: the reference depth at a carve point, independent of any mesh: the
  distance along the tool axis from the tip up to where the ray leaves the beads. Each bead is a
  convex solid (a 2D capsule around the segment times the slab), so the ray meets it in one
  interval, computed exactly; the material around the tip is the union of the intervals
  connected to it.
- :func:`snap_to_surface`: where a line along a given axis crosses a closed surface from inside
  to outside, nearest to a given point (manifold3d's ray cast): the carve pipeline takes the
  position there and the tool axis from the designed (STL) surface.
- :func:`depth_stats`: mean, 5th/95th percentile and the fraction within ±0.05 mm.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from hybridfab.errors import UserError
from hybridfab.toolpath import PartToolpath
from hybridfab.toolpath.features import Feature

#: extrusions that are not the part: removed after printing, never carved
NOT_PART = frozenset({Feature.SKIRT, Feature.BRIM, Feature.SUPPORT, Feature.SUPPORT_INTERFACE,
                      Feature.WIPE_TOWER, Feature.TRAVEL})
#: the outermost wall of a layer
WALLS = frozenset({Feature.EXTERNAL_PERIMETER, Feature.OVERHANG_PERIMETER})
#: within this (mm) of where it started, a chain of wall paths is a closed loop
_LOOP_CLOSE_FACTOR = 2.0
#: the default tolerance of :func:`depth_stats`, mm
DEPTH_TOL_MM = 0.05


@dataclass(frozen=True)
class LayerRegion:
    """One layer of the printed part: ``region`` (shapely) filled from ``z_top - h`` to ``z_top``."""

    z_top: float
    height: float
    region: object


def _beads(part: PartToolpath, layer) -> list:
    return [p for p in layer.paths() if p.feature not in NOT_PART and not p.is_travel and p.n_segments > 0]


def _wall_loops(island) -> list[tuple[np.ndarray, float]]:
    """(ring (k, 2), half width) of the island's wall loops: consecutive wall paths chained until
    they come back to where they started (PrusaSlicer splits a loop at its overhang stretches and
    stops it short of its seam)."""
    loops, chain, width = [], [], 0.0

    def close():
        nonlocal chain, width
        if chain:
            ring = np.vstack(chain)
            if len(ring) >= 3:
                loops.append((ring, width / 2))
        chain, width = [], 0.0

    for p in island.paths:
        if p.is_travel:
            if p.segment_lengths_mm.sum() > 1e-6 and chain:
                close()
            continue
        if p.feature not in WALLS:
            close()
            continue
        w = float(np.max(p.width_mm)) if p.n_segments else 0.0
        chain.append(p.xyz[:, :2])
        width = max(width, w)
        start = chain[0][0]
        if len(np.vstack(chain)) > 3 and np.hypot(*(p.xyz[-1, :2] - start)) <= _LOOP_CLOSE_FACTOR * max(width, 1e-3):
            close()
    close()
    return loops


def layer_regions(part: PartToolpath, *, quad_segs: int = 8) -> list[LayerRegion]:
    """The region each layer's beads cover, seen from outside (module doc), bottom to top;
    layers without part beads are left out."""
    import shapely

    out = []
    for layer in part.layers:
        beads = _beads(part, layer)
        if not beads:
            continue
        rings, pieces = [], []
        for island in layer.islands:
            loops = _wall_loops(island)
            own = [p for p in island.paths if p.feature not in NOT_PART and not p.is_travel and p.n_segments]
            if not own:
                continue
            for ring, r in loops:
                rings.append(shapely.Polygon(ring))
                pieces.append(shapely.LineString(ring).buffer(r, quad_segs=quad_segs))
            extra = own if not loops else [p for p in own if p.feature is Feature.GAP_FILL]
            for p in extra:
                r = float(np.max(p.width_mm)) / 2
                pieces.append(shapely.LineString(p.xyz[:, :2]).buffer(r, quad_segs=quad_segs)
                              if len(p.xyz) > 1 else shapely.Point(p.xyz[0, :2]).buffer(r, quad_segs=quad_segs))
        if rings:
            inside = shapely.make_valid(rings[0]) if not rings[0].is_valid else rings[0]
            for g in rings[1:]:
                inside = shapely.symmetric_difference(inside, g if g.is_valid else shapely.make_valid(g))
            pieces.append(inside)
        region = shapely.union_all(pieces)
        region = shapely.make_valid(region) if not region.is_valid else region
        polys = [g for g in getattr(region, "geoms", [region]) if isinstance(g, shapely.Polygon) and g.area > 1e-8]
        if polys:
            out.append(LayerRegion(float(layer.z_mm), float(layer.height_mm), shapely.MultiPolygon(polys)))
    return out


def _contours(region) -> list[np.ndarray]:
    """Exterior rings counter-clockwise, holes clockwise (manifold3d's positive fill rule)."""
    import shapely

    oriented = shapely.orient_polygons(region, exterior_cw=False)
    rings = []
    for poly in getattr(oriented, "geoms", [oriented]):
        rings.append(np.asarray(poly.exterior.coords)[:-1])
        rings.extend(np.asarray(h.coords)[:-1] for h in poly.interiors)
    return [r for r in rings if len(r) >= 3]


#: outlines are simplified this much (mm) before the mesh is built: it halves the vertices (the
#: slicer's loops are dense) and the time
SIMPLIFY_MM = 0.002


def as_printed_mesh(part: PartToolpath, *, simplify_mm: float = SIMPLIFY_MM):
    """The printed part's surface (trimesh, watertight) from its own sliced toolpath, in the
    toolpath's frame: each layer's :func:`layer_regions` region (simplified by ``simplify_mm``)
    as a prism of its slab, the prisms' union built directly (:func:`_stacked_mesh`; manifold3d's
    boolean union where that fails). 0.74 s of CPU for a 74 mm dome of 125 layers (machine loaded)."""
    import shapely

    layers = layer_regions(part, quad_segs=4)
    if simplify_mm > 0:
        layers = [LayerRegion(lay.z_top, lay.height, lay.region.simplify(simplify_mm)) for lay in layers]
    if not layers:
        raise UserError(f"part {part.name!r}: its toolpath extrudes nothing that is the part; there "
                        f"is no printed surface to carve")
    # merge consecutive layers with the same region (prismatic stretches) into one prism
    stacks: list[list] = []
    for lay in layers:
        last = stacks[-1] if stacks else None
        if (last is not None and abs(last[1] - (lay.z_top - lay.height)) < 1e-6
                and shapely.equals_exact(last[2], lay.region, tolerance=1e-9)):
            last[1] = lay.z_top
        else:
            stacks.append([lay.z_top - lay.height, lay.z_top, lay.region])
    mesh = _stacked_mesh(stacks)
    how = "stacked"
    if mesh is None:        # the layers' outlines touch along a line: let manifold3d unite them
        mesh, how = _united_mesh(stacks), "united"
    mesh.metadata["as_printed"] = {"part": part.name, "layers": len(layers), "prisms": len(stacks), "built": how}
    return mesh


def _united_mesh(stacks):
    """The union of the prisms by manifold3d (robust, about 3x slower than :func:`_stacked_mesh`)."""
    import manifold3d
    import trimesh

    solids = []
    for z0, z1, region in stacks:
        cs = manifold3d.CrossSection(_contours(region))
        if not cs.is_empty():
            solids.append(manifold3d.Manifold.extrude(cs, z1 - z0).translate((0.0, 0.0, z0)))
    solid = manifold3d.Manifold.batch_boolean(solids, manifold3d.OpType.Add)
    m = solid.to_mesh64() if hasattr(solid, "to_mesh64") else solid.to_mesh()
    return trimesh.Trimesh(np.asarray(m.vert_properties, float)[:, :3], np.asarray(m.tri_verts, np.int64),
                           process=True)


def _rings(region) -> list[np.ndarray]:
    """Closed rings (k + 1, 2) of a region, exteriors counter-clockwise, holes clockwise."""
    import shapely

    out = []
    oriented = shapely.orient_polygons(region, exterior_cw=False)
    for poly in getattr(oriented, "geoms", [oriented]):
        out.append(np.asarray(poly.exterior.coords))
        out.extend(np.asarray(h.coords) for h in poly.interiors)
    return out


def _splits(rings: list[np.ndarray], points: np.ndarray) -> dict:
    """{(ring, edge): sorted params in (0, 1)} of the ``points`` lying on the rings' edges."""
    import shapely

    if not len(points):
        return {}
    segs = [(i, j) for i, r in enumerate(rings) for j in range(len(r) - 1)]
    lines = shapely.linestrings(np.stack([np.stack([rings[i][j], rings[i][j + 1]]) for i, j in segs]))
    tree = shapely.STRtree(lines)
    pi, si = tree.query(shapely.points(points), predicate="dwithin", distance=1e-9)
    out: dict = {}
    for p, k in zip(pi, si):
        i, j = segs[k]
        a, b = rings[i][j], rings[i][j + 1]
        e = b - a
        t = float(np.dot(points[p] - a, e) / np.dot(e, e))
        if np.hypot(*(points[p] - a)) > 1e-9 and np.hypot(*(points[p] - b)) > 1e-9 and 0 < t < 1:
            out.setdefault((i, j), {})[t] = points[p]
    return {k: sorted(v.items()) for k, v in out.items()}


def _stacked_mesh(stacks):
    """The stacked prisms' surface built directly: per layer its side walls, per interface
    between layers the part of each region the other does not cover (up-facing for the layer
    below, down-facing above), the walls split where the two outlines cross so that every edge
    is shared by two triangles. None when the result is not a closed 2-manifold (outlines that
    touch along a line)."""
    import manifold3d
    import shapely
    import trimesh

    stacks = [list(x) for x in stacks]
    for below, above in zip(stacks, stacks[1:]):    # touching slabs share one height exactly
        if abs(above[0] - below[1]) <= 1e-6:
            above[0] = below[1]
    rings = [_rings(region) for _, _, region in stacks]
    # interfaces: (z, lower stack or None, upper stack or None)
    faces_at = []
    for i, (z0, z1, _) in enumerate(stacks):
        if i == 0 or abs(stacks[i - 1][1] - z0) > 1e-9:
            faces_at.append((z0, None, i))
        nxt = i + 1 < len(stacks) and abs(stacks[i + 1][0] - z1) <= 1e-9
        faces_at.append((z1, i, i + 1 if nxt else None))
    top_split = [dict() for _ in stacks]
    bottom_split = [dict() for _ in stacks]
    verts, tris = [], []
    count = 0

    def emit(xyz, tri):
        nonlocal count
        verts.append(xyz)
        tris.append(tri + count)
        count += len(xyz)

    for z, lo, up in faces_at:
        if lo is not None and up is not None:
            a, b = stacks[lo][2], stacks[up][2]
            if shapely.intersects(a.boundary, b.boundary):
                sym = shapely.symmetric_difference(a, b)
                pieces = [g for g in getattr(sym, "geoms", [sym]) if isinstance(g, shapely.Polygon) and not g.is_empty]
                pts = np.vstack([np.vstack([np.asarray(g.exterior.coords)] + [np.asarray(h.coords) for h in g.interiors])
                                 for g in pieces] + [np.zeros((0, 2))])
                top_split[lo] = _splits(rings[lo], np.vstack([pts] + [r for r in rings[up]]))
                bottom_split[up] = _splits(rings[up], np.vstack([pts] + [r for r in rings[lo]]))
                marks = [bool(a.contains(g.representative_point())) for g in pieces]
            else:
                pieces, marks = [], []
                for g, mark in ((shapely.difference(a, b), True), (shapely.difference(b, a), False)):
                    for q in getattr(g, "geoms", [g]):
                        if isinstance(q, shapely.Polygon) and not q.is_empty:
                            pieces.append(q)
                            marks.append(mark)
        else:
            k = lo if lo is not None else up
            pieces = list(getattr(stacks[k][2], "geoms", [stacks[k][2]]))
            marks = [lo is not None] * len(pieces)
        for g, upward in zip(pieces, marks):
            loops = [r[:-1] for r in _rings(g)]
            tri = np.asarray(manifold3d.triangulate(loops), np.int64).reshape(-1, 3)
            xy = np.vstack(loops)
            emit(np.c_[xy, np.full(len(xy), z)], tri if upward else tri[:, ::-1])
    for i, (z0, z1, _) in enumerate(stacks):
        for ri, ring in enumerate(rings[i]):
            a, b = ring[:-1], ring[1:]
            m = len(a)
            plain = np.array([(ri, j) not in top_split[i] and (ri, j) not in bottom_split[i] for j in range(m)])
            ja = np.flatnonzero(plain)
            if ja.size:
                quad = np.concatenate([np.c_[a[ja], np.full(ja.size, z0)], np.c_[b[ja], np.full(ja.size, z0)],
                                       np.c_[b[ja], np.full(ja.size, z1)], np.c_[a[ja], np.full(ja.size, z1)]])
                n = ja.size
                k = np.arange(n)
                emit(quad, np.concatenate([np.c_[k, n + k, 2 * n + k], np.c_[k, 2 * n + k, 3 * n + k]]))
            for j in np.flatnonzero(~plain):
                bot = [(0.0, a[j])] + bottom_split[i].get((ri, j), []) + [(1.0, b[j])]
                top = [(0.0, a[j])] + top_split[i].get((ri, j), []) + [(1.0, b[j])]
                xyz = np.array([[*p, z0] for _, p in bot] + [[*p, z1] for _, p in top])
                nb = len(bot)
                u, v, tri = 0, 0, []
                while u < nb - 1 or v < len(top) - 1:   # zip the two rows together
                    if v == len(top) - 1 or (u < nb - 1 and bot[u + 1][0] <= top[v + 1][0]):
                        tri.append((u, u + 1, nb + v))
                        u += 1
                    else:
                        tri.append((u, nb + v + 1, nb + v))
                        v += 1
                emit(xyz, np.array(tri))
    V = np.vstack(verts)
    F = np.vstack(tris)
    uniq, inv = np.unique(V, axis=0, return_inverse=True)
    F = inv.reshape(-1)[F]
    F = F[(F[:, 0] != F[:, 1]) & (F[:, 1] != F[:, 2]) & (F[:, 0] != F[:, 2])]
    mesh = trimesh.Trimesh(uniq, F, process=False)
    if not (mesh.is_watertight and mesh.is_winding_consistent and mesh.volume > 0):
        return None
    return mesh


# -- the reference depth --------------------------------------------------------------------------
@dataclass(frozen=True)
class Beads:
    """The part's beads as short pieces, layer by layer: a (n, 2), b (n, 2) XY ends, r (n,) half
    widths; pieces at most ``piece_mm`` long (a capsule cut in pieces covers the same area).
    Layer k holds pieces ``start[k]:start[k + 1]`` in its slab ``z0[k]..z1[k]``, with a 2D
    KD-tree over their midpoints; ``half`` bounds a piece's half length plus its half width."""

    a: np.ndarray
    b: np.ndarray
    r: np.ndarray
    z0: np.ndarray
    z1: np.ndarray
    start: np.ndarray
    trees: list
    half: float

    @classmethod
    def of(cls, part: PartToolpath, piece_mm: float = 1.0) -> Beads:
        from scipy.spatial import cKDTree

        A, B, R, Z0, Z1, start, trees = [], [], [], [], [], [0], []
        for layer in part.layers:
            la, lb, lr = [], [], []
            for p in _beads(part, layer):
                xy = p.xyz[:, :2]
                seg = np.diff(xy, axis=0)
                length = np.hypot(seg[:, 0], seg[:, 1])
                k = np.maximum(1, np.ceil(length / piece_mm).astype(np.int64))
                k = np.where(p.e_mm > 0, k, 0)      # a move that does not extrude lays no bead (wipes)
                if not k.sum():
                    continue
                owner = np.repeat(np.arange(len(seg)), k)
                j = np.arange(k.sum()) - np.repeat(np.cumsum(k) - k, k)
                la.append(xy[:-1][owner] + seg[owner] * (j / k[owner])[:, None])
                lb.append(xy[:-1][owner] + seg[owner] * ((j + 1) / k[owner])[:, None])
                lr.append(p.width_mm[owner] / 2)
            if not la:
                continue
            la, lb = np.vstack(la), np.vstack(lb)
            A.append(la)
            B.append(lb)
            R.append(np.concatenate(lr))
            Z0.append(layer.z_mm - layer.height_mm)
            Z1.append(layer.z_mm)
            start.append(start[-1] + len(la))
            trees.append(cKDTree((la + lb) / 2))
        if not A:
            raise UserError(f"part {part.name!r}: its toolpath extrudes nothing that is the part")
        a, b, r = np.vstack(A), np.vstack(B), np.concatenate(R)
        half = float(np.max(np.hypot(*(b - a).T) / 2 + r))
        return cls(a, b, r, np.array(Z0, float), np.array(Z1, float), np.array(start), trees, half)

    def candidates(self, P, D, win: float) -> tuple[np.ndarray, np.ndarray]:
        """(ray, piece) pairs: per layer, the pieces near the part of each ray (``P + t D``,
        |t| <= win) inside the layer's slab."""
        rays, beads = [], []
        dz = D[:, 2]
        nz = np.abs(dz) > 1e-12
        for k, (z0, z1) in enumerate(zip(self.z0, self.z1)):
            with np.errstate(divide="ignore", invalid="ignore"):
                ta = np.where(nz, (z0 - P[:, 2]) / np.where(nz, dz, 1.0), -np.inf)
                tb = np.where(nz, (z1 - P[:, 2]) / np.where(nz, dz, 1.0), np.inf)
            lo = np.maximum(np.minimum(ta, tb), -win)
            hi = np.minimum(np.maximum(ta, tb), win)
            flat_in = ~nz & (P[:, 2] >= z0) & (P[:, 2] <= z1)
            lo = np.where(nz, lo, np.where(flat_in, -win, 1.0))
            hi = np.where(nz, hi, np.where(flat_in, win, -1.0))
            rows = np.flatnonzero(lo <= hi)
            if not rows.size:
                continue
            tm = (lo[rows] + hi[rows]) / 2
            mid = P[rows, :2] + tm[:, None] * D[rows, :2]
            reach = np.hypot(D[rows, 0], D[rows, 1]) * (hi[rows] - lo[rows]) / 2 + self.half
            found = self.trees[k].query_ball_point(mid, reach)
            counts = np.fromiter(map(len, found), np.int64, len(rows))
            if not counts.sum():
                continue
            rays.append(np.repeat(rows, counts))
            beads.append(np.concatenate([np.asarray(f, np.int64) for f in found if f]) + self.start[k])
        if not rays:
            return np.zeros(0, np.int64), np.zeros(0, np.int64)
        return np.concatenate(rays), np.concatenate(beads)


def _capsule_interval(p0, d, a, b, r):
    """t-interval of the 2D line p0 + t d inside the capsule (segment a-b grown by r), per row;
    (lo, hi) with lo > hi when it misses. d may be zero (then all t or none)."""
    e = b - a
    ee = np.einsum("ij,ij->i", e, e)
    dd = np.einsum("ij,ij->i", d, d)
    big = 1e30
    lo = np.full(len(p0), big)
    hi = np.full(len(p0), -big)
    flat = dd < 1e-24
    # a vertical ray: inside for every t when its XY lies in the capsule
    if flat.any():
        q = p0[flat] - a[flat]
        s = np.clip(np.einsum("ij,ij->i", q, e[flat]) / np.maximum(ee[flat], 1e-300), 0, 1)
        inside = np.hypot(*(q - s[:, None] * e[flat]).T) <= r[flat]
        lo[flat] = np.where(inside, -big, big)
        hi[flat] = np.where(inside, big, -big)
    m = ~flat
    if not m.any():
        return lo, hi
    P, D, A, E, Rr, EE, DD = p0[m], d[m], a[m], e[m], r[m], ee[m], dd[m]
    L, H = np.full(len(P), big), np.full(len(P), -big)
    for c in (A, A + E):   # the two end discs
        w = P - c
        bq = np.einsum("ij,ij->i", w, D)
        cq = np.einsum("ij,ij->i", w, w) - Rr ** 2
        disc = bq ** 2 - DD * cq
        ok = disc >= 0
        sq = np.sqrt(np.where(ok, disc, 0.0))
        L = np.where(ok, np.minimum(L, (-bq - sq) / DD), L)
        H = np.where(ok, np.maximum(H, (-bq + sq) / DD), H)
    # the rectangle: 0 <= (x - a).e <= |e|^2 and |cross(e, x - a)| <= r |e|
    seg = EE > 1e-24
    w = P - A
    f0, f1 = np.einsum("ij,ij->i", w, E), np.einsum("ij,ij->i", D, E)          # (x-a).e = f0 + t f1
    g0 = E[:, 0] * w[:, 1] - E[:, 1] * w[:, 0]
    g1 = E[:, 0] * D[:, 1] - E[:, 1] * D[:, 0]                                  # cross = g0 + t g1
    rl = Rr * np.sqrt(EE)
    rlo, rhi = np.full(len(P), -big), np.full(len(P), big)
    for c0, c1, lo_b, hi_b in ((f0, f1, 0.0, EE), (g0, g1, -rl, rl)):
        nz = np.abs(c1) > 1e-300
        t_a = np.where(nz, (lo_b - c0) / np.where(nz, c1, 1.0), 0.0)
        t_b = np.where(nz, (hi_b - c0) / np.where(nz, c1, 1.0), 0.0)
        const_in = (c0 >= lo_b) & (c0 <= hi_b)
        rlo = np.where(nz, np.maximum(rlo, np.minimum(t_a, t_b)), np.where(const_in, rlo, big))
        rhi = np.where(nz, np.minimum(rhi, np.maximum(t_a, t_b)), np.where(const_in, rhi, -big))
    rect = seg & (rlo <= rhi)
    L = np.where(rect, np.minimum(L, rlo), L)
    H = np.where(rect, np.maximum(H, rhi), H)
    lo[m], hi[m] = L, H
    return lo, hi


def _slab_interval(z, az, z0, z1):
    big = 1e30
    nz = np.abs(az) > 1e-300
    ta = np.where(nz, (z0 - z) / np.where(nz, az, 1.0), 0.0)
    tb = np.where(nz, (z1 - z) / np.where(nz, az, 1.0), 0.0)
    inside = (z >= z0) & (z <= z1)
    lo = np.where(nz, np.minimum(ta, tb), np.where(inside, -big, big))
    hi = np.where(nz, np.maximum(ta, tb), np.where(inside, big, -big))
    return lo, hi


def bead_depth(tips, axes, part: PartToolpath | Beads, *, window_mm: float = 1.0,
               max_mm: float = 50.0, pairs: int = 400_000) -> np.ndarray:
    """The cut depth at each carve point, measured against the printed beads (module doc).

    tips : (n, 3) tool tips; axes : (n, 3) tool axes (tip -> spindle), the frame of ``part``'s
    toolpath. Returns (n,) mm: the distance from the tip up the axis to where the ray leaves
    the material; negative when the tip is in air (minus the distance from the tip down the
    axis to the first material); -inf when no material lies on the axis within ``max_mm``
    below the tip. The ray is examined ``window_mm`` either side of the tip, the window doubled
    for the rays whose answer lies beyond it; ``pairs`` bounds the (ray, bead) pairs held at once.
    """
    beads = part if isinstance(part, Beads) else Beads.of(part)
    P = np.atleast_2d(np.asarray(tips, float))
    D = np.atleast_2d(np.asarray(axes, float))
    D = D / np.linalg.norm(D, axis=1, keepdims=True)
    out = np.full(len(P), np.nan)
    todo = np.arange(len(P))
    win = float(window_mm)
    while todo.size:
        step = max(1, int(pairs / (60 * win)))
        parts = [_depth_in_window(P[todo[k:k + step]], D[todo[k:k + step]], beads, win)
                 for k in range(0, len(todo), step)]
        depth = np.concatenate([d for d, _ in parts])
        done = np.concatenate([s for _, s in parts])
        out[todo[done]] = depth[done]
        todo, depth = todo[~done], depth[~done]
        if win >= max_mm:
            out[todo] = np.where(np.isnan(depth), -np.inf, depth)
            break
        win = min(2 * win, max_mm)
    return out


def _depth_in_window(P, D, beads: Beads, win: float):
    """(depth, settled) for rays within ``win`` of their tips."""
    n = len(P)
    ray, bead = beads.candidates(P, D, win)
    layer = np.searchsorted(beads.start, bead, side="right") - 1
    lo, hi = _capsule_interval(P[ray, :2], D[ray, :2], beads.a[bead], beads.b[bead], beads.r[bead])
    zl, zh = _slab_interval(P[ray, 2], D[ray, 2], beads.z0[layer], beads.z1[layer])
    lo, hi = np.maximum(lo, zl), np.minimum(hi, zh)
    keep = (lo <= hi) & (hi >= -win) & (lo <= win)
    ray, lo, hi = ray[keep], np.maximum(lo[keep], -win), np.minimum(hi[keep], win)
    eps = 1e-9
    depth = np.full(n, np.nan)
    settled = np.zeros(n, bool)
    inside = np.zeros(n, bool)
    has0 = (lo <= eps) & (hi >= -eps)
    inside[ray[has0]] = True
    end = np.full(n, -np.inf)
    np.maximum.at(end, ray[has0], hi[has0])
    # walk up the ray through the intervals that overlap the material reached so far
    while True:
        grow = inside[ray] & (lo <= end[ray] + eps) & (hi > end[ray] + eps)
        if not grow.any():
            break
        np.maximum.at(end, ray[grow], hi[grow])
    depth[inside] = end[inside]
    settled[inside] = end[inside] < win - eps
    # in air: the nearest material down the axis
    below = ~inside[ray] & (hi < 0)
    top = np.full(n, -np.inf)
    np.maximum.at(top, ray[below], hi[below])
    air = ~inside & np.isfinite(top)
    depth[air] = top[air]
    settled[air] = True
    return depth, settled


def depth_stats(depths, requested_mm: float, tol_mm: float = DEPTH_TOL_MM) -> dict:
    """Mean, 5th/95th percentile (mm) and the fraction of points within ``tol_mm`` of
    ``requested_mm``; points cutting air (depth <= 0) are counted apart, and a point with no
    material on its axis counts as outside the tolerance (it is left out of mean and
    percentiles, ``no_material`` says how many)."""
    d = np.asarray(depths, float).ravel()
    finite = d[np.isfinite(d)]
    n = int(d.size)
    if n == 0:
        return {"count": 0, "requested_mm": float(requested_mm), "tolerance_mm": float(tol_mm),
                "mean_mm": None, "p5_mm": None, "p95_mm": None, "within": None, "in_air": 0,
                "no_material": 0}
    within = np.abs(d - requested_mm) <= tol_mm + 1e-12
    return {
        "count": n, "requested_mm": float(requested_mm), "tolerance_mm": float(tol_mm),
        "mean_mm": float(finite.mean()) if finite.size else None,
        "p5_mm": float(np.percentile(finite, 5)) if finite.size else None,
        "p95_mm": float(np.percentile(finite, 95)) if finite.size else None,
        "min_mm": float(finite.min()) if finite.size else None,
        "max_mm": float(finite.max()) if finite.size else None,
        "within": float(within.mean()),
        "in_air": int(np.sum(d <= 0)),
        "no_material": int(np.sum(~np.isfinite(d))),
    }


def describe(stats: dict, label: str) -> str:
    """One line: ``label: mean 0.300 mm, p5-p95 0.298-0.302 mm, 99.1 % within ±0.05 mm``."""
    if not stats or not stats.get("count"):
        return f"{label}: no carve points"
    if stats["mean_mm"] is None:
        return f"{label}: no material on any tool axis"
    air = f", {stats['in_air']} in air" if stats["in_air"] else ""
    return (f"{label}: mean {stats['mean_mm']:.3f} mm, p5-p95 {stats['p5_mm']:.3f}-{stats['p95_mm']:.3f} mm, "
            f"{100 * stats['within']:.1f} % within ±{stats['tolerance_mm']:g} mm of {stats['requested_mm']:g}{air}")


# -- positions on a surface along given axes -----------------------------------------------------
def snap_to_surface(points, axes, surface, *, reach_mm: float = 2.0) -> tuple[np.ndarray, np.ndarray]:
    """Where the line ``points + t axes`` (|t| <= reach_mm) leaves the closed ``surface``
    (trimesh) outwards -- inside for t a little below, outside a little above -- nearest to
    ``points``. Returns (positions (n, 3), t (n,)); t is NaN (and the point unchanged) where the
    line does not leave the surface within the reach."""
    import manifold3d

    P = np.atleast_2d(np.asarray(points, float))
    A = np.atleast_2d(np.asarray(axes, float))
    A = A / np.linalg.norm(A, axis=1, keepdims=True)
    mesh = manifold3d.Mesh64(vert_properties=np.asarray(surface.vertices, np.float64),
                             tri_verts=np.asarray(surface.faces, np.uint64)) \
        if hasattr(manifold3d, "Mesh64") else manifold3d.Mesh(
            vert_properties=np.asarray(surface.vertices, np.float32), tri_verts=np.asarray(surface.faces, np.uint32))
    solid = manifold3d.Manifold(mesh)
    if solid.status() != manifold3d.Error.NoError:
        raise UserError(f"the surface to carve is not a closed surface ({solid.status()})")
    t = np.full(len(P), np.nan)
    for i, (p, a) in enumerate(zip(P, A)):
        start = p + reach_mm * a
        best = math.inf
        for hit in solid.ray_cast(tuple(start), tuple(p - reach_mm * a)):
            # entering the solid while travelling down the axis: the surface faces up the axis
            if float(np.dot(np.asarray(hit.normal, float), a)) <= 0:
                continue
            ti = float(np.dot(np.asarray(hit.position, float) - p, a))
            if abs(ti) < abs(best):
                best = ti
        if math.isfinite(best):
            t[i] = best
    ok = np.isfinite(t)
    out = P.copy()
    out[ok] += t[ok, None] * A[ok]
    return out, t

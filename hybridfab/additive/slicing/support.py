"""Overhangs, bridges and support material for the built-in slicer.

Overhang of layer i: where its section sticks out of the section of layer i − 1 by more than
h·tan(threshold − 1°) (threshold measured from the vertical; inclusive by a degree, as
PrusaSlicer's), the whole step counted (the wall
between the two outlines), so that the contact areas of a slope just past the threshold join
from layer to layer into one surface. Each overhang piece is either a
*bridge* -- fill lines in some direction start and end over the layer below (anchored on both
sides) and the longest is at most ``bridge_max_span_mm`` -- printed straight across without
support, or a *contact* area that gets support. A hole of the layer inside a bridge (a hole
closing in over a wider one below) gets support round it: its perimeters would curve over air.

Support: the contact areas of layer i are carried down from layer i − 1 − n_gap (n_gap layers
of Z gap, n_gap = round(z_gap / h)) towards the bed; a column stops where it meets the part
("auto", standing on the part n_gap layers above it) or is removed altogether ("buildplate":
only what stands on the bed is kept). Each support layer keeps ``support_xy_gap_mm`` away from
the part's section, except where that leaves no room for a column (a pocket narrower than two
gaps) or under an overhang narrower than two gaps and a width (a ledge along a wall, which the
gap would leave on nothing): there the support comes within ``_NARROW_GAP_MM`` of the walls. The
lines of each layer are then cut to what the layer below printed (:func:`held_lines`). The top ``support_interface_layers`` layers of every support column (where
the support ends within that many layers above) are printed dense (the interface), the rest as sparse parallel lines ``support_spacing_mm`` apart in one
direction, stacked from layer to layer into thin walls that break away easily.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from hybridfab.additive.slicing.fill import fill_lines, link_lines, loops, polygons, seam_start
from hybridfab.config.slicing import SliceSettings
from hybridfab.toolpath.features import Feature

#: the overhang is measured against the threshold less this: PrusaSlicer makes its threshold
#: inclusive by a degree, so that a slope at the threshold itself (and the steps of its
#: tessellation, a little past it on some layers) is supported as a whole
_INCLUSIVE_DEG = 1.0
#: the gap between support and the part's walls where the XY gap leaves no room for a column
_NARROW_GAP_MM = 0.1


def _empty():
    import shapely

    return shapely.Polygon()


def _union(geoms):
    import shapely

    geoms = [g for g in geoms if g is not None and not g.is_empty]
    if not geoms:
        return shapely.Polygon()
    return geoms[0] if len(geoms) == 1 else shapely.unary_union(geoms)


@dataclass
class Overhangs:
    """Per layer: the area that needs support under it, and the bridges (area, line angle)."""

    contact: list = field(default_factory=list)
    bridges: list = field(default_factory=list)


def overhangs(regions, hs, s: SliceSettings, same) -> Overhangs:
    """Contact areas and bridges of every layer (see the module doc)."""
    import shapely

    n = len(regions)
    out = Overhangs([_empty() for _ in range(n)], [[] for _ in range(n)])
    w = s.extrusion_width_mm
    tan = math.tan(math.radians(s.support_threshold_deg))
    tan_over = math.tan(math.radians(max(0.0, s.support_threshold_deg - _INCLUSIVE_DEG)))
    for i in range(1, n):
        r, below = regions[i], regions[i - 1]
        if r.is_empty or same[i - 1]:
            continue
        if below.is_empty:
            over = r
        else:
            raw = r.difference(below)
            if raw.is_empty or raw.area < 0.01 * w * w:
                continue
            # a wall steeper than the threshold leaves a strip of raw within h·tan of below;
            # more than that marks a step at or past the threshold, which then counts whole
            d = hs[i] * tan_over
            over = raw.difference(below.buffer(d, quad_segs=2))
            if over.is_empty or over.area < 0.01 * w * w:
                continue
            over = raw.intersection(over.buffer(d, quad_segs=2))
        sup = []
        for p in polygons(over):
            # PrusaSlicer supports every overhang piece, however small (stretched to grid cells,
            # even a short strip gets a column); only the tessellation's slivers are left out
            if p.area < 0.05 * w * w:
                continue
            angle = _bridge_angle(p, below, s, hs[i] * tan) if not below.is_empty else None
            if angle is None:
                sup.append(p)
            else:
                out.bridges[i].append((p, angle))
                # a hole of the layer inside the bridge (a hole closing in over a wider one
                # below): the perimeters round it would curve over air, so the band they take
                # round it gets support
                sup.extend(_hole_bands(p, r, s))
        out.contact[i] = _union(sup)
        if not out.contact[i].is_empty:
            shapely.prepare(out.contact[i])
    return out


def _narrow(g, d: float):
    """The parts of ``g`` narrower than ``2 d`` (what an opening by ``d`` removes)."""
    if g.is_empty:
        return g
    core = g.buffer(-d, quad_segs=2)
    if core.is_empty:
        return g
    rest = g.difference(core.buffer(d, quad_segs=2))
    return _union([p for p in polygons(rest) if p.area > 1e-4])


def _hole_bands(piece, region, s: SliceSettings) -> list:
    """The bands round the holes of ``region`` (the layer) that lie inside the bridge ``piece``,
    as wide as the perimeters and one width more (where the fill's lines end), within the piece."""
    import shapely

    holes = []
    for ring in piece.interiors:
        hole = shapely.Polygon(ring)
        if hole.area > 1e-6 and not region.contains(hole.representative_point()):
            holes.append(hole)
    if not holes:
        return []
    d = (max(s.perimeters, 1) + 1) * s.extrusion_width_mm
    band = shapely.unary_union(holes).buffer(d, quad_segs=4).intersection(piece)
    return [g for g in polygons(band) if g.area >= 0.05 * s.extrusion_width_mm ** 2]


def _bridge_angle(piece, below, s: SliceSettings, d: float) -> float | None:
    """The direction in which fill lines across ``piece`` end over ``below`` at both ends and
    are no longer than ``bridge_max_span_mm``; None if there is none (not a bridge)."""
    import shapely

    if s.bridge_max_span_mm <= 0:
        return None
    w = s.extrusion_width_mm
    cands = []
    rect = np.asarray(piece.minimum_rotated_rectangle.exterior.coords)
    if len(rect) >= 4:
        e0, e1 = rect[1] - rect[0], rect[2] - rect[1]
        short = e0 if np.hypot(*e0) < np.hypot(*e1) else e1
        if np.hypot(*short) > s.bridge_max_span_mm:
            return None                 # wider than the span in every direction
        cands.append(math.atan2(short[1], short[0]))
    reach = piece.buffer(d + w, quad_segs=2)
    anchors = sorted((a for a in polygons(reach.intersection(below)) if a.area >= 0.5 * w * w),
                     key=lambda a: -a.area)
    if len(anchors) >= 2:
        c0, c1 = anchors[0].centroid, anchors[1].centroid
        cands.insert(0, math.atan2(c1.y - c0.y, c1.x - c0.x))
    cands += [0.0, math.pi / 2]
    best = None
    for a in cands:
        segs = fill_lines(reach, 2 * w, a)
        if not segs:
            continue
        seg = np.array(segs)
        span = np.hypot(*(seg[:, 1] - seg[:, 0]).T)
        ends = seg.reshape(-1, 2)
        inside = shapely.contains_xy(below, ends[:, 0], ends[:, 1]).reshape(-1, 2)
        crosses = shapely.intersects(shapely.linestrings(seg), piece)
        if not crosses.any():
            continue
        ok = inside.all(axis=1)[crosses]
        if ok.mean() >= 0.9 and span[crosses].max() <= s.bridge_max_span_mm:
            if best is None or span[crosses].max() < best[0]:
                best = (span[crosses].max(), a)
    return None if best is None else best[1]


def _solid(g, min_area: float):
    """The polygons of ``g`` of at least ``min_area``, their holes under it filled."""
    import shapely

    out = []
    for p in polygons(g):
        if p.area < min_area:
            continue
        n = shapely.get_num_interior_rings(p)
        if n:
            rings = shapely.get_interior_ring(p, np.arange(n))
            keep = rings[shapely.area(shapely.polygons(rings)) >= min_area]
            if len(keep) < n:
                p = shapely.polygons(p.exterior, holes=keep if len(keep) else None)
        out.append(p)
    return shapely.MultiPolygon(out)


def _cells(g, pitch: float, origin=(0.0, 0.0)):
    """The cells of the part's fixed square grid (``pitch`` apart, through ``origin``) that
    ``g`` touches, as one geometry (PrusaSlicer's grid-style support stretches every support
    island to whole cells of its pattern's grid)."""
    import shapely

    if g.is_empty:
        return _empty()
    x0, y0, x1, y1 = g.bounds
    ox, oy = origin
    i = np.arange(math.floor((x0 - ox) / pitch), math.floor((x1 - ox) / pitch) + 1)
    j = np.arange(math.floor((y0 - oy) / pitch), math.floor((y1 - oy) / pitch) + 1)
    ii, jj = (a.ravel() for a in np.meshgrid(i, j))
    boxes = shapely.box(ox + ii * pitch, oy + jj * pitch, ox + (ii + 1) * pitch, oy + (jj + 1) * pitch)
    # a cell the geometry only touches (a shared edge, a cell filled before) is not hit
    core = g.buffer(-1e-4, quad_segs=1)
    if core.is_empty:
        core = g
    shapely.prepare(core)
    hit = boxes[shapely.intersects(core, boxes)]
    if not len(hit):
        return _empty()
    return shapely.coverage_union_all(hit)


def _gridded(g, trim, pitch: float, origin=(0.0, 0.0)):
    """``g`` stretched to the grid cells it touches, minus ``trim`` (the part, with its gap), and
    only the pieces that hold some of ``g`` (a cell cut in two by a wall keeps the side with the
    overhang)."""
    import shapely

    if g.is_empty:
        return _empty()
    cells = _cells(g, pitch, origin)
    if trim is not None and not trim.is_empty and trim.intersects(cells):
        cells = cells.difference(trim)
    pieces = [p for p in polygons(cells)]
    if len(pieces) > 1:
        probe = g.buffer(-1e-4) if g.area > 1e-3 else g
        probe = g if probe.is_empty else probe
        shapely.prepare(probe)
        pieces = [p for p in pieces if probe.intersects(p)]
    return _union(pieces)


def support_areas(regions, contact, s: SliceSettings, origin=(0.0, 0.0)) -> list[tuple]:
    """Per layer (body, interface) support regions (shapely geometries, possibly empty), kept
    ``support_xy_gap_mm`` plus half an extrusion width away from the part: the regions where
    support lines may run (their centres).

    As PrusaSlicer's grid-style support: every contact area is stretched to the cells of a fixed
    grid of the body's line pitch (``support_spacing_mm``) that it touches, minus the layer below
    (and its gap), and carried down layer by layer, stretched to the grid again below each layer
    of the part it passes (the column widens back round a narrower part below), until it meets
    the part ("auto") or the bed. The printed region is the cells grown by half a width. The
    interface: the layers within ``support_interface_layers`` under a *dense* contact -- where
    the surface overhangs the layer below by more than 0.6 extrusion widths (a slope just past
    the threshold rests on its own perimeters and gets sparse support only).

    ``origin``: a node of the grid, the part's own (the centre of its bounding box, as
    PrusaSlicer, which slices an object about its centre), so that the support moves with the part
    wherever the layout puts it; :func:`support_lines` draws the body's lines on the same grid.
    """
    import shapely

    n = len(regions)
    out = [(_empty(), _empty()) for _ in range(n)]
    if s.support == "none" or all(c.is_empty for c in contact):
        return out
    w = s.extrusion_width_mm
    pitch = s.support_spacing_mm
    n_gap = int(math.floor(s.support_z_gap_mm / s.layer_height_mm + 0.5))
    tan = math.tan(math.radians(s.support_threshold_deg))
    tops = [[] for _ in range(n)]
    dense = [[] for _ in range(n)]
    for i, c in enumerate(contact):
        j = i - 1 - n_gap
        if c.is_empty or j < 0:      # j < 0: the overhang is within the gap above the bed
            continue
        below = regions[i - 1]
        if below.is_empty:
            tops[j].append(c)
            dense[j].append(c)
            continue
        # the contact stretched to the grid, minus the layer below grown by the overhang step
        # (or the XY gap, the smaller): PrusaSlicer's "slices margin"
        trim = below.buffer(min(s.layer_height_mm * tan, s.support_xy_gap_mm), quad_segs=2)
        g = _gridded(c.difference(trim), trim, pitch, origin)
        g = _union([g, c])                  # the overhang itself, snug to the part
        tops[j].append(g)
        d = c.difference(below.buffer(0.6 * w, quad_segs=8))
        d = _union([p for p in polygons(d) if p.area >= 0.1 * w * w])   # not the buffer's chords
        if not d.is_empty:
            dense[j].append(_gridded(d, trim, pitch, origin).intersection(g))
    # per support top layer, the overhangs it holds that are narrower than twice the XY gap and
    # a width (a ledge along a wall, a narrow web): under them the support may come as close to
    # the walls as a narrow gap (below), or the gap would leave them on nothing
    served = [_narrow(contact[j + 1 + n_gap], s.support_xy_gap_mm + w) if j + 1 + n_gap < n else _empty()
              for j in range(n)]
    tops = [_union(t) for t in tops]
    dense = [_union(t) for t in dense]
    sup = [_empty() for _ in range(n)]
    carried = _empty()
    min_area = 2 * w * w
    for j in reversed(range(n)):
        if not tops[j].is_empty:
            carried = _union([carried, tops[j]])
        if carried.is_empty:
            continue
        r = regions[j]
        if not r.is_empty and r.intersects(carried):
            carried = carried.difference(r)          # the column stops on the part
            carried = _gridded(carried, r, pitch, origin)    # and widens back round it, cell by cell
        carried = _solid(carried, 0.25 * w * w)      # slivers between the unions' outlines
        if shapely.get_num_coordinates(carried) > 4000:
            # the union of many outlines grows; simplifying cuts corners inwards, so seldom
            carried = shapely.simplify(carried, 0.01 * w)
        here = carried.buffer(w / 2, quad_segs=2, join_style="mitre")
        keep_out = [regions[k] for k in range(max(0, j - n_gap), j) if not regions[k].is_empty]
        if keep_out:
            foot = _union(keep_out)
            if foot.intersects(here):
                here = here.difference(foot)        # the Z gap where the support stands on the part
        near = [regions[k] for k in range(j, min(n, j + 1 + n_gap)) if not regions[k].is_empty]
        if near:
            # support lines are clipped to the region: their centres keep the gap plus half a width
            # from the part at this layer and in the Z gap above it (the chords of a 2-segment
            # quarter circle, pushed out to circumscribe it)
            near = _union(near)
            wide = near.buffer((s.support_xy_gap_mm + w / 2) / math.cos(math.pi / 8), quad_segs=2)
            if wide.intersects(here):
                full = _solid(here.difference(wide), min_area)
                # where no column fits under the XY gap (a pocket narrower than two gaps, a
                # hole closing in above), the support is printed close to the part, its beads
                # _NARROW_GAP_MM from the walls, rather than not at all
                tight = here.difference(near.buffer((_NARROW_GAP_MM + w / 2) / math.cos(math.pi / 8),
                                                    quad_segs=2))
                alone = [p for p in polygons(_solid(tight, min_area))
                         if full.is_empty or not p.intersects(full)]
                if not served[j].is_empty and served[j].intersects(tight):
                    # and under a narrow overhang (a ledge along a wall, which the gap would
                    # leave on nothing): the support reaches under it
                    alone.append(tight.intersection(served[j].buffer(w / 2, quad_segs=2)))
                here = _solid(_union([full] + alone), min_area)
        sup[j] = _solid(shapely.simplify(here, 0.1 * w), min_area)
    reach = w / 2 + s.layer_height_mm * tan     # how far a bead may stick out past the lines below
    if s.support == "buildplate":
        # only what stands on the bed: from the bed up, a layer keeps what the layer below holds
        for j in range(1, n):
            if not sup[j].is_empty:
                sup[j] = shapely.MultiPolygon([p for p in polygons(sup[j].intersection(sup[j - 1]))
                                               if p.area >= min_area])
    else:
        # nothing floats: where the XY gap (or the size filter) ends a column above a slope of the
        # part, the column goes on down, now only clear of the part's beads, until it stands on
        # the support below or on the part (under the Z gap, or one overhang step away)
        for j in reversed(range(1, n)):
            if sup[j].is_empty:
                continue
            held = [sup[j - 1].buffer(reach, quad_segs=2, join_style="mitre")] if not sup[j - 1].is_empty else []
            held += [regions[m].buffer(s.layer_height_mm * tan, quad_segs=2)
                     for m in range(max(0, j - 1 - n_gap), j) if not regions[m].is_empty]
            held = _union(held)
            free = sup[j].difference(held) if not held.is_empty else sup[j]
            free = [p for p in polygons(free) if p.area >= 0.25 * w * w]
            if not free:
                continue
            foot = _union(free)
            if not regions[j - 1].is_empty:
                foot = foot.difference(regions[j - 1].buffer(w / 2 + 0.05, quad_segs=2))
            if not foot.is_empty:
                sup[j - 1] = _solid(_union([sup[j - 1], foot]), 0.25 * w * w)
    if not sup[0].is_empty and s.support_base_expansion_mm > 0:
        # PrusaSlicer's base flange: the first layer of the columns grows on the bed, in steps
        # of at most a width so that it does not leak through the part's walls
        trim = regions[0].buffer(s.support_xy_gap_mm + w / 2, quad_segs=2) if not regions[0].is_empty else None
        steps = max(5, math.ceil(s.support_base_expansion_mm / w))
        base = sup[0]
        for _ in range(steps):
            # round (inscribed) joins: the flange stays within its width of the columns
            base = base.buffer(s.support_base_expansion_mm / steps, quad_segs=2)
            if trim is not None and trim.intersects(base):
                base = base.difference(trim)
        sup[0] = _solid(shapely.simplify(base, 0.1 * w), min_area)
    k = s.support_interface_layers
    for j in range(n):
        if sup[j].is_empty:
            continue
        iface = _empty()
        if k > 0:
            # the interface: under a dense contact within k layers above, and where the column
            # stands on the part within k layers under the Z gap (PrusaSlicer's bottom interface)
            held = _union(dense[j:j + k] + [regions[m] for m in range(max(0, j - n_gap - k), max(0, j - n_gap))])
            if not held.is_empty:
                iface = sup[j].intersection(held.buffer(w / 2, quad_segs=2, join_style="mitre"))
        iface = shapely.MultiPolygon([p for p in polygons(iface) if p.area >= w * w])
        body = sup[j].difference(iface) if not iface.is_empty else sup[j]
        body = shapely.MultiPolygon([p for p in polygons(body) if p.area >= w * w])
        out[j] = (body, iface)
    return out


def support_reach_points(vertices, faces, s: SliceSettings) -> np.ndarray:
    """XY points bounding where a part's support may reach ((k, 2), empty without support): the
    corners of the faces that overhang about the threshold or more (off the bed), pushed out in 8
    directions by a grid cell's diagonal, half a width and the base flange. The layout grows the
    part's footprint to hold them, so that the support stays on the bed and off the neighbours."""
    if s.support == "none":
        return np.zeros((0, 2))
    v = np.asarray(vertices, float)
    tri = v[np.asarray(faces)]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    length = np.linalg.norm(n, axis=1)
    ok = length > 1e-12
    nz = np.where(ok, n[:, 2] / np.where(ok, length, 1), 0.0)
    z0 = float(v[:, 2].min())
    # faces a little less steep than the threshold too: their slices' steps can pass it
    down = ok & (nz < -math.sin(math.radians(max(0.0, s.support_threshold_deg - 10.0)))) \
        & (tri[:, :, 2].min(axis=1) > z0 + s.first_layer_height_mm + 1e-6)
    if not down.any():
        return np.zeros((0, 2))
    pts = np.unique(np.round(tri[down][:, :, :2].reshape(-1, 2), 3), axis=0)
    # a cell's diagonal, the half width the cells grow by (mitred: at a corner, times sqrt 2)
    r = (s.support_spacing_mm + s.extrusion_width_mm / 2) * math.sqrt(2) + s.support_base_expansion_mm
    ang = np.arange(8) * math.pi / 4
    ring = r / math.cos(math.pi / 8) * np.c_[np.cos(ang + math.pi / 8), np.sin(ang + math.pi / 8)]
    return (pts[:, None, :] + ring[None]).reshape(-1, 2)


def support_lines(body, iface, s: SliceSettings, first: bool = False, start=None,
                  origin=(0.0, 0.0)) -> list[tuple]:
    """One layer of support as (polyline (k, 2), feature) in print order, from ``start`` (the
    nozzle's XY, or None): the interface solid (touching lines, as PrusaSlicer's default) and
    the body as PrusaSlicer's base with a sheath: a loop round each body region (its outline is
    where line centres may run), then, more than half a width inside it (no line doubles the
    sheath), lines ``support_spacing_mm`` apart along X (the same on every layer, so that they
    stack, on the grid lines of :func:`support_areas`' cells) across the interface's lines. The first layer's body is 90 %
    dense (PrusaSlicer's first-layer density), for the columns to hold on the bed.

    Where a body region borders the interface of its layer, the sheath leaves that edge out and
    no connector runs along it: the interface there lies over the body of the layer below (the
    interface under a surface reaches out farther layer by layer), whose lines cross the edge
    only every ``support_spacing_mm``, so a loop or a connector along it would rest on nothing
    between them. The body's lines end there, each over the line of the layer below.

    ``origin``: the node of :func:`support_areas`' grid (the body's lines run along its lines)."""
    import shapely

    out: list[tuple] = []
    pos = None if start is None else np.asarray(start[:2], float)

    def add(xy, feat):
        nonlocal pos
        if len(xy) >= 2:
            out.append((xy, feat))
            pos = xy[-1]

    sp, w = s.spacing_mm, s.extrusion_width_mm
    inset = 0.5 * w + 0.1 * sp           # from the sheath to where the body's lines may run
    edge = None
    if not iface.is_empty and not body.is_empty:
        edge = iface.buffer(0.05 * w, quad_segs=2)       # the edge the two regions share
        shapely.prepare(edge)
    for zone, feat, gap, ang in ((body, Feature.SUPPORT, sp / 0.9 if first else s.support_spacing_mm, 0.0),
                                 (iface, Feature.SUPPORT_INTERFACE, sp, math.pi / 2)):
        for inner in polygons(zone):
            avoid = None
            if feat is Feature.SUPPORT:
                for lp in loops(inner):
                    ring = seam_start(lp, "nearest", pos)
                    if edge is None or not edge.intersects(shapely.LineString(ring)):
                        add(ring, feat)
                        continue
                    for piece in _runs_outside(ring, edge):
                        add(piece, feat)
                # the lines run inside the sheath, not along it: the region is the cells grown by
                # half a width, so a line on a cell's edge would lie half a width from the sheath
                # (PrusaSlicer's sheath lies on the cells' edges, its lines on the grid lines inside)
                inner = _clean(inner.buffer(-inset, join_style="mitre", mitre_limit=3.0), 0.5 * sp * sp)
                if inner.is_empty:
                    continue
                if not first:
                    # the body's lines are linked only along the region's edge, over the sheath
                    # of the layer below: a connector across the inside, or along the edge with
                    # the interface, would rest on nothing
                    avoid = inner.buffer(-0.5 * w)
                    if edge is not None:
                        avoid = _union([avoid, iface.buffer(inset + 0.5 * w, quad_segs=2)])
                    shapely.prepare(avoid)
            for piece in polygons(inner):
                segs = fill_lines(piece, gap, ang, phase_mm=_phase(origin, ang, gap))
                if not segs and feat is Feature.SUPPORT_INTERFACE:
                    # narrower than the spacing across the lines (a body region no grid line
                    # crosses is its sheath alone, as PrusaSlicer's one-cell columns: lines across
                    # it would rest on the lines below only where they cross)
                    segs = fill_lines(piece, gap, ang + math.pi / 2, phase_mm=_phase(origin, ang + math.pi / 2, gap))
                for pl in link_lines(segs, piece, 2.5 * gap, pos, avoid):
                    add(pl, feat)
    return out


def _phase(origin, angle: float, gap: float) -> float:
    """The phase of :func:`fill_lines`' lines at ``angle`` that puts one through ``origin``."""
    return (-math.sin(angle) * origin[0] + math.cos(angle) * origin[1]) % gap


def _runs_outside(ring: np.ndarray, edge) -> list[np.ndarray]:
    """The runs of the closed polyline ``ring`` outside ``edge`` (a prepared geometry), as open
    polylines, the run through the ring's start joined to the one before it."""
    import shapely

    pts = np.asarray(shapely.segmentize(shapely.LineString(ring), 0.1).coords)[:, :2]
    mid = (pts[1:] + pts[:-1]) / 2
    keep = ~shapely.contains_xy(edge, mid[:, 0], mid[:, 1])
    if keep.all():
        return [ring]
    # start at a dropped segment, so that no kept run wraps round the ring's end
    k = int(np.flatnonzero(~keep)[0])
    keep = np.roll(keep, -k)
    pts = np.roll(pts[:-1], -k, axis=0)
    pts = np.vstack([pts, pts[:1]])
    # runs of kept segments: segment i joins point i to point i + 1
    flag = np.r_[False, keep, False].astype(np.int8)
    starts = np.flatnonzero(np.diff(flag) == 1)
    ends = np.flatnonzero(np.diff(flag) == -1)          # one past the run's last segment
    lines = np.array([shapely.LineString(pts[a:b + 1]) for a, b in zip(starts, ends)], dtype=object)
    return [np.asarray(g.coords) for g in shapely.simplify(lines, 1e-4)]


def _clean(g, min_area: float):
    import shapely

    return shapely.MultiPolygon([p for p in polygons(g) if p.area >= min_area])


#: a support line's stretch over air may turn by at most this much in all to count as a bridge
#: (the verifier's rule for a bridge: straight, held at both ends)
_BRIDGE_TURN_DEG = 10.0


def held_lines(lines: list[tuple], below: np.ndarray, reach: float, max_span: float,
               min_len: float) -> list[tuple]:
    """Support ``lines`` ((polyline (k, 2), feature) in print order) cut to what the layer below
    holds: ``below`` ((m, 2, 2) segments, the extrusion of the layers under it, support and part),
    ``reach`` the farthest a bead may lie from one of them (w/2 + h·tan(threshold), less a margin).

    The support regions are already kept within reach of the regions below them; this settles
    what the regions cannot: the tip of a sheath that cuts a corner of the region below, a
    line's end past the last line below. A stretch of a line over air between two held points
    stays when it is a bridge (straight, at most ``max_span`` long: an interface line across
    the body's lines); any other (a free end, a curve, a corner) is cut out, and the pieces
    shorter than ``min_len`` are dropped."""
    import shapely

    if not lines:
        return lines
    if not len(below):
        return []
    step = 0.1
    pts_all = np.vstack([xy for xy, _ in lines])
    lo, hi = pts_all.min(axis=0) - reach - 1.0, pts_all.max(axis=0) + reach + 1.0
    seg = below.reshape(-1, 2, 2)
    keep = np.all((seg.max(axis=1) >= lo) & (seg.min(axis=1) <= hi), axis=1)
    seg = seg[keep]
    if not len(seg):
        return []
    tree = shapely.STRtree(shapely.linestrings(seg))
    out: list[tuple] = []
    for xy, feat in lines:
        xy = np.asarray(xy, float)
        d = np.hypot(*np.diff(xy, axis=0).T)
        n = np.maximum(1, np.ceil(d / step - 1e-9)).astype(int)
        # the polyline densified: each segment cut into n pieces
        t = np.concatenate([np.arange(k) / k for k in n])
        k_seg = np.repeat(np.arange(len(d)), n)
        dense = np.vstack([xy[k_seg] + (xy[k_seg + 1] - xy[k_seg]) * t[:, None], xy[-1:]])
        held = np.zeros(len(dense), bool)
        hit = tree.query(shapely.points(dense), predicate="dwithin", distance=reach)[0]
        held[np.unique(hit)] = True
        if held.all():
            out.append((xy, feat))
            continue
        if not held.any():
            continue
        closed = len(xy) > 2 and np.allclose(xy[0], xy[-1])
        if closed:
            # start at a held point, so that no stretch over air wraps round the seam
            s0 = int(np.flatnonzero(held)[0])
            dense = np.vstack([dense[s0:-1], dense[:s0 + 1]])
            held = np.r_[held[s0:-1], held[:s0 + 1]]
        ok = held.copy()
        flag = np.r_[False, ~held, False].astype(np.int8)
        for a, b in zip(np.flatnonzero(np.diff(flag) == 1), np.flatnonzero(np.diff(flag) == -1)):
            # points a .. b-1 over air; a - 1 and b held, if there
            if a == 0 or b == len(dense):
                continue                      # a free end: cut
            run = dense[a - 1:b + 1]
            step_v = np.diff(run, axis=0)
            span = float(np.hypot(*step_v.T).sum())
            ang = np.unwrap(np.arctan2(step_v[:, 1], step_v[:, 0]))
            turn = float(np.abs(np.diff(ang)).sum()) if len(ang) > 1 else 0.0
            if span <= max_span and math.degrees(turn) <= _BRIDGE_TURN_DEG:
                ok[a:b] = True                # a straight bridge, held at both ends
        flag = np.r_[False, ok, False].astype(np.int8)
        for a, b in zip(np.flatnonzero(np.diff(flag) == 1), np.flatnonzero(np.diff(flag) == -1)):
            piece = dense[a:b]
            if len(piece) < 2:
                continue
            g = shapely.simplify(shapely.LineString(piece), 1e-4)
            piece = np.asarray(g.coords)[:, :2]
            if float(np.hypot(*np.diff(piece, axis=0).T).sum()) >= min_len:
                out.append((piece, feat))
    return out

"""Overhangs, bridges and support material for the built-in slicer.

Overhang of layer i: where its section sticks out of the section of layer i − 1 by more than
h·tan(threshold) (threshold measured from the vertical), the whole step counted (the wall
between the two outlines), so that the contact areas of a slope just past the threshold join
from layer to layer into one surface. Each overhang piece is either a
*bridge* -- fill lines in some direction start and end over the layer below (anchored on both
sides) and the longest is at most ``bridge_max_span_mm`` -- printed straight across without
support, or a *contact* area that gets support.

Support: the contact areas of layer i are carried down from layer i − 1 − n_gap (n_gap layers
of Z gap, n_gap = round(z_gap / h)) towards the bed; a column stops where it meets the part
("auto", standing on the part n_gap layers above it) or is removed altogether ("buildplate":
only what stands on the bed is kept). Each support layer keeps ``support_xy_gap_mm`` away from
the part's section. The top ``support_interface_layers`` layers of every support column (where
the support ends within that many layers above) are printed dense (the interface), the rest as sparse parallel lines ``support_spacing_mm`` apart in one
direction, stacked from layer to layer into thin walls that break away easily.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from hybridfab.additive.slicing.fill import fill_lines, polygons
from hybridfab.config.slicing import SliceSettings

#: how far past h·tan(threshold) a layer must stick out to count as overhanging: below this, the
#: steps come from the tessellation of a wall at the threshold angle
_EPS_MM = 0.01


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
            # a little more than that marks a step past the threshold, which then counts whole
            d = hs[i] * tan + _EPS_MM
            over = raw.difference(below.buffer(d, quad_segs=2))
            if over.is_empty or over.area < 0.01 * w * w:
                continue
            over = raw.intersection(over.buffer(d, quad_segs=2))
        sup = []
        for p in polygons(over):
            if p.area < w * w:
                continue
            angle = _bridge_angle(p, below, s, hs[i] * tan) if not below.is_empty else None
            if angle is None:
                sup.append(p)
            else:
                out.bridges[i].append((p, angle))
        out.contact[i] = _union(sup)
        if not out.contact[i].is_empty:
            shapely.prepare(out.contact[i])
    return out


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


def support_areas(regions, contact, s: SliceSettings) -> list[tuple]:
    """Per layer (body, interface) support regions (shapely geometries, possibly empty), kept
    ``support_xy_gap_mm`` plus half an extrusion width away from the part: the regions where
    support lines may run."""
    import shapely

    n = len(regions)
    out = [(_empty(), _empty()) for _ in range(n)]
    if s.support == "none" or all(c.is_empty for c in contact):
        return out
    w = s.extrusion_width_mm
    n_gap = int(math.floor(s.support_z_gap_mm / s.layer_height_mm + 0.5))
    tops = [[] for _ in range(n)]
    for i, c in enumerate(contact):
        j = i - 1 - n_gap
        if not c.is_empty and j >= 0:      # j < 0: the overhang is within the gap above the bed
            tops[j].append(c)
    tops = [_union(t) for t in tops]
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
        carried = _solid(carried, 0.25 * w * w)      # slivers between the unions' outlines
        if shapely.get_num_coordinates(carried) > 4000:
            # the union of many outlines grows; simplifying cuts corners inwards, so seldom
            carried = shapely.simplify(carried, 0.01 * w)
        here = carried
        keep_out = [regions[k] for k in range(max(0, j - n_gap), j) if not regions[k].is_empty]
        if keep_out:
            foot = _union(keep_out)
            if foot.intersects(here):
                here = here.difference(foot)        # the Z gap where the support stands on the part
        if not r.is_empty:
            # support lines are clipped to the region: their centres keep the gap plus half a width
            # (the chords of a 2-segment quarter circle, pushed out to circumscribe it)
            near = r.buffer((s.support_xy_gap_mm + w / 2) / math.cos(math.pi / 8), quad_segs=2)
            if near.intersects(here):
                here = here.difference(near)
        sup[j] = _solid(shapely.simplify(here, 0.1 * w), min_area)
    if s.support == "buildplate":
        for j in range(1, n):
            if not sup[j].is_empty:
                sup[j] = shapely.MultiPolygon([p for p in polygons(sup[j].intersection(sup[j - 1]))
                                               if p.area >= min_area])
    k = s.support_interface_layers
    for j in range(n):
        if sup[j].is_empty:
            continue
        # the interface: where the support ends within k layers above (the part is there)
        if k > 0:
            above = sup[j + 1:j + 1 + k]
            if len(above) < k or any(a.is_empty for a in above):
                iface = sup[j]
            else:
                held = above[0]
                for a in above[1:]:
                    held = held.intersection(a)
                iface = sup[j].difference(held) if not held.is_empty else sup[j]
        else:
            iface = _empty()
        iface = shapely.MultiPolygon([p for p in polygons(iface) if p.area >= w * w])
        body = sup[j].difference(iface) if not iface.is_empty else sup[j]
        body = shapely.MultiPolygon([p for p in polygons(body) if p.area >= w * w])
        out[j] = (body, iface)
    return out

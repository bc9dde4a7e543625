"""The built-in slicer: a mesh → :class:`~hybridfab.toolpath.PartToolpath`.

Per layer (top at z, cut at mid-layer): islands of the section; N perimeters by inward offsets
(external perimeter centred half a width inside the outline, the next ones one bead spacing
apart); solid fill where the part has nothing above or below within ``top_layers`` /
``bottom_layers``; sparse rectilinear or grid fill elsewhere, the angle alternating per layer and
the lines linked into few paths (infill regions under ``solid_infill_below_area_mm2`` solid; a
layer's own top and bottom surfaces, where they reach past its perimeters, grown
``external_infill_margin_mm`` into the infill and carried through the solid layers; solid bands
narrower than six widths, as on a slope, grown three widths into the infill); gap fill along
walls too narrow for the external perimeter; internal bridges (the internal solid fill over
sparse infill two layers deep, where at least six widths wide, at bridge flow and speed across
the sparse lines, each end anchored on the perimeters, solid fill or a sparse line below); bridges across short anchored spans and support material
under the other overhangs (:mod:`~hybridfab.additive.slicing.support`), the support an island of
the part's own layers; skirt or brim on the first layer. Extrusion per segment comes
from the bead cross-section (w − h)·h + π(h/2)² over the filament area. Layers faster than the
minimum layer time are slowed down (not below the minimum print speed).
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from hybridfab.additive.slicing.fill import fill_lines, inset, link_lines, loops, polygons, seam_start
from hybridfab.additive.slicing.sections import layer_heights, sections
from hybridfab.additive.slicing.support import held_lines, overhangs, support_areas, support_lines
from hybridfab.config.slicing import SliceSettings
from hybridfab.machine import Machine
from hybridfab.toolpath import Island, Layer, PartToolpath, Path, bead_area_mm2, filament_area_mm2
from hybridfab.toolpath.features import Feature


def _speed(settings: SliceSettings, feature: Feature, first: bool) -> float:
    v = {Feature.EXTERNAL_PERIMETER: settings.external_perimeter_speed_mm_s,
         Feature.PERIMETER: settings.perimeter_speed_mm_s,
         Feature.SOLID_INFILL: settings.solid_infill_speed_mm_s,
         Feature.TOP: settings.top_speed_mm_s,
         Feature.BOTTOM: settings.bottom_speed_mm_s,
         Feature.SPARSE_INFILL: settings.sparse_infill_speed_mm_s,
         Feature.SKIRT: settings.skirt_speed_mm_s,
         Feature.BRIM: settings.skirt_speed_mm_s,
         Feature.GAP_FILL: settings.gap_fill_speed_mm_s,
         Feature.BRIDGE_INFILL: settings.bridge_speed_mm_s,
         Feature.OVERHANG_PERIMETER: settings.bridge_speed_mm_s,
         Feature.SUPPORT: settings.support_speed_mm_s,
         Feature.SUPPORT_INTERFACE: settings.support_speed_mm_s}[feature]
    return min(v, settings.first_layer_speed_mm_s) if first else v


class _Builder:
    """Collects the paths of one island, inserting travels (with retraction when long)."""

    def __init__(self, settings: SliceSettings, machine: Machine, z: float, h: float, first: bool,
                 pos: np.ndarray | None):
        self.s, self.m, self.z, self.h, self.first = settings, machine, z, h, first
        self.paths: list[Path] = []
        self.pos = pos

    def add(self, xy: np.ndarray, feature: Feature, *, width_mm=None, flow: float = 1.0,
            height_mm: float | None = None) -> None:
        """An extrusion along ``xy``; width_mm: one width or one per segment (default: the
        extrusion width); flow: a factor on the extrusion multiplier; height_mm: the bead's
        height (default: the layer's; a round thread: the width)."""
        if len(xy) < 2:
            return
        s = self.s
        if self.paths:
            a = self.paths[-1].end
            b = np.array([xy[0, 0], xy[0, 1], self.z])
            d = float(np.hypot(*(b[:2] - a[:2])))
            if d > 1e-6:
                long = d >= s.retract_min_travel_mm
                self.paths.append(Path.travel(
                    np.vstack([a, b]), speed_mm_s=s.travel_speed_mm_s,
                    retract_mm=s.retract_length_mm if long else 0.0,
                    retract_speed_mm_s=s.retract_speed_mm_s, z_hop_mm=s.z_hop_mm if long else 0.0,
                    z_speed_mm_s=s.z_travel_speed_mm_s))
        v = _speed(s, feature, self.first)
        if width_mm is None or np.ndim(width_mm) == 0:
            self.paths.append(Path.extrusion(
                xy, self.z, feature=feature, width_mm=s.extrusion_width_mm if width_mm is None else width_mm,
                height_mm=self.h if height_mm is None else height_mm, speed_mm_s=v, filament_diameter_mm=self.m.extrusion.filament_diameter_mm,
                flow=s.extrusion_multiplier * flow))
        else:
            wd = np.asarray(width_mm, float)
            seg = np.hypot(*np.diff(xy, axis=0).T)
            e = (seg * bead_area_mm2(wd, self.h) * s.extrusion_multiplier * flow
                 / filament_area_mm2(self.m.extrusion.filament_diameter_mm))
            self.paths.append(Path(np.c_[xy, np.full(len(xy), self.z)], e, v, feature, wd, self.h))
        self.pos = self.paths[-1].end


def _union(geoms):
    import shapely

    geoms = [g for g in geoms if g is not None and not g.is_empty]
    return shapely.unary_union(geoms) if geoms else shapely.Polygon()


def _window_intersection(regions, same, a: int, b: int, cache: dict):
    """Intersection of regions[a:b]; consecutive equal regions (prismatic parts) are skipped."""
    import shapely

    key = (a, b)
    if key not in cache:
        if b <= a:
            cache[key] = shapely.Polygon()
        else:
            out = regions[a]
            for j in range(a + 1, b):
                if not same[j - 1]:
                    out = out.intersection(regions[j])
            shapely.prepare(out)
            cache[key] = out
    return cache[key]


def _same(a, b) -> bool:
    """Equal sections (prismatic parts), judged by area, bounds and vertex count: cheap, and
    the sections of different shapes practically never agree on all three."""
    import shapely

    if a.is_empty or b.is_empty:
        return a.is_empty and b.is_empty
    return (abs(a.area - b.area) <= 1e-9 * max(a.area, 1.0)
            and np.allclose(a.bounds, b.bounds, atol=1e-6)
            and shapely.get_num_coordinates(a) == shapely.get_num_coordinates(b))


def _exposed(fill, core):
    """The part of ``fill`` not covered by ``core`` (None: nothing covers it)."""
    import shapely

    if core is None:
        return fill
    if core.is_empty:
        return fill
    if core.contains(fill):
        return shapely.Polygon()
    return fill.difference(core)


def slice_mesh(mesh, settings: SliceSettings, machine: Machine, *, name: str = "part",
               progress=None, cooling: bool = True) -> PartToolpath:
    """Slice a trimesh mesh (in bed coordinates, z ≥ 0) into a :class:`PartToolpath`.

    progress : optional callable ``advance(n)`` called once per layer
    cooling : apply the minimum layer time to each layer as if the part were printed alone
    """
    import shapely

    s = settings
    w, sp = s.extrusion_width_mm, s.spacing_mm
    z0 = float(mesh.bounds[0][2])
    if z0 < -1e-6:
        raise ValueError(f"{name}: mesh below the bed (z min {z0:.3f} mm)")
    tops = layer_heights(float(mesh.bounds[1][2]), s.layer_height_mm, s.first_layer_height_mm)
    hs = np.diff(np.r_[0.0, tops])
    regions, warnings = sections(mesh, tops - hs / 2)
    regions = [r if r.area >= s.min_feature_area_mm2 else shapely.Polygon() for r in regions]
    n = len(regions)
    for r in regions:
        shapely.prepare(r)
    same = [_same(regions[j], regions[j + 1]) for j in range(n - 1)]
    cache: dict = {}
    oh = overhangs(regions, hs, s, same)
    # the support's grid through the part's centre (PrusaSlicer slices an object about its centre)
    grid_origin = tuple(float(v) for v in (mesh.bounds[0][:2] + mesh.bounds[1][:2]) / 2)
    supports = support_areas(regions, oh.contact, s, grid_origin)
    floor = _bed_floor(regions, oh.contact, s)
    if not floor.is_empty:
        supports[0] = (_union([supports[0][0], floor]), supports[0][1].difference(floor))
    supports = _held_supports(supports, regions, hs, s)
    supports_any = any(not (bd.is_empty and fc.is_empty) for bd, fc in supports)
    angle0 = math.radians(s.infill_angle_deg)
    # where each island's solid fill starts, inside its outline (see fill_solid below)
    solid_inset = sp / 2 if s.perimeters == 0 else w / 2 + (s.perimeters - 1) * sp + sp - 0.25 * w
    margins: dict = {}
    n_gap = int(math.floor(s.support_z_gap_mm / s.layer_height_mm + 0.5))

    def run(i0: int, i1: int, state, report: bool, keep: tuple = (0, 0)):
        """Layers i0 .. i1 - 1 from ``state``, as layer i0 - 1 left it (:func:`_fresh_state`
        before the first layer): the layers, each one's count of thin islands, and the state each
        one leaves (only of the layers ``keep[0] .. keep[1] - 1``: None for the others). The state:

        - pos: the nozzle's position;
        - sparse_below: the layer below's sparse infill: region, (k, 2, 2) lines, cache of its
          inside (_deep);
        - fill_below: the layer below's fill (inside its perimeters) and every fill line it
          printed (solid, bridge, sparse): what a solid line's end may rest on;
        - sparse_z: (top z, sparse region) of the layers printed so far, latest last (an
          internal bridge needs sparse infill under it through the bridge thread's height:
          PrusaSlicer intersects the sparse infill of every layer down to print z minus the
          bridge height);
        - drawn_below: the extrusion of the layers printed so far, latest last ((k, 2, 2)
          segments of the support, of the part): what a support line rests on (:func:`_support`).
        """
        pos, sparse_below, fill_below, sparse_z, drawn_below = state
        layers, thins, states = [], [], []
        for i in range(i0, i1):
            thin = 0
            z, h = float(tops[i]), float(hs[i])
            first = i == 0
            region = regions[i]
            below = (_window_intersection(regions, same, i - s.bottom_layers, i, cache)
                     if i >= s.bottom_layers and s.bottom_layers > 0 else None if s.bottom_layers else False)
            above = (_window_intersection(regions, same, i + 1, i + 1 + s.top_layers, cache)
                     if i + s.top_layers < n and s.top_layers > 0 else None if s.top_layers else False)
            under = regions[i - 1] if i > 0 else None
            # PrusaSlicer's overhang perimeters: the perimeter runs farther than half a nozzle
            # outside the layer below are round threads at bridge flow and speed
            lower = None
            if under is not None and not under.is_empty and not same[i - 1]:   # a prism has none
                lower = under.buffer(machine.extrusion.nozzle_diameter_mm / 2, quad_segs=4)
                shapely.prepare(lower)
            over = regions[i + 1] if i + 1 < n else None
            angle = angle0 if i % 2 == 0 else -angle0
            islands: list[Island] = []
            if first and s.skirt_loops > 0 and not region.is_empty:
                b = _Builder(s, machine, z, h, first, pos)
                hull = region.convex_hull
                for k in range(s.skirt_loops):
                    ring = hull.buffer(s.skirt_distance_mm + w / 2 + k * sp, join_style="round")
                    for lp in loops(ring)[:1]:
                        b.add(seam_start(lp, s.seam, b.pos), Feature.SKIRT)
                islands.append(Island(b.paths))
                pos = b.pos
            body, iface = supports[i]
            if not (body.is_empty and iface.is_empty):
                b = _Builder(s, machine, z, h, first, pos)
                _support(b, s, body, iface, first, grid_origin,
                         None if first else _below_segments(drawn_below, n_gap), h)
                if b.paths:
                    islands.append(Island(b.paths, outline=_union([body, iface])))
                    pos = b.pos
            grown = _grown_shells(regions, same, i, solid_inset, s, margins)
            bridgeable = _bridgeable(sparse_z, z - w - 1e-6, w) if not first else shapely.Polygon()
            # islands in nearest-neighbour order from the nozzle
            sparse_here: list = []
            fill_here: list = []                 # (fill region, (k, 2, 2) fill lines) per island
            polys = polygons(region)
            order = []
            while polys:
                if pos is None:
                    k = 0
                else:
                    k = int(np.argmin([p.exterior.distance(shapely.Point(pos[:2])) for p in polys]))
                order.append(polys.pop(k))
            for poly in order:
                b = _Builder(s, machine, z, h, first, pos)
                if first and s.brim_width_mm > 0:
                    for k in reversed(range(max(1, int(round(s.brim_width_mm / sp))))):
                        ring = poly.buffer(w / 2 + k * sp, join_style="round")
                        for lp in loops(polygons(ring)[0])[:1]:
                            b.add(seam_start(lp, s.seam, b.pos), Feature.BRIM)
                shells = []
                inner = poly
                for k in range(s.perimeters):
                    g = inset(poly, w / 2 + k * sp)
                    if g.is_empty or g.area < s.min_feature_area_mm2:
                        if k < 2:
                            thin += 1
                        break
                    shells.append((k, g))
                    inner = g
                seq = shells if s.perimeter_order == "outside_in" else shells[::-1]
                for k, g in seq:
                    feat = Feature.EXTERNAL_PERIMETER if k == 0 else Feature.PERIMETER
                    for pg in polygons(g):
                        for lp in loops(pg):
                            _perimeter(b, s, seam_start(lp, s.seam, b.pos), feat, lower)
                if s.perimeters == 0:
                    fill_solid, fill_sparse = inset(poly, sp / 2), inset(poly, sp / 2)
                elif len(shells) == s.perimeters:
                    # infill reaches a quarter width into the inner perimeter (PrusaSlicer's
                    # infill_overlap of 25 %), so that it bonds to it and leaves no gap along the
                    # perimeter (a gap there is a hole in the top surface a groove is cut into);
                    # sparse lines the same unless the sparse fill is itself solid
                    overlap = 0.25 * w
                    fill_solid = inset(inner, sp - overlap)
                    fill_sparse = inset(inner, sp / 2 - (overlap if s.infill_density < 0.999 else 0.0))
                else:
                    fill_solid = fill_sparse = shapely.Polygon()
                if s.perimeters > 0:
                    _gap_fill(b, s, poly, shells, h)
                bridges = [(g, a) for g, a in oh.bridges[i] if g.intersects(poly)]
                emitted: list = []
                sparse_here.append(_fill(b, s, poly, fill_solid, fill_sparse, below, above, under, over, angle,
                                         first, i, bridges, sparse_below, bridgeable, grown, fill_below, emitted))
                fill_here.append((fill_sparse, emitted))
                if b.paths:
                    islands.append(Island(b.paths, outline=poly))
                    pos = b.pos
            sparse_here = [f for f in sparse_here if f is not None]
            sparse_below = (_union([f[0] for f in sparse_here]),
                            np.concatenate([f[1] for f in sparse_here]) if sparse_here else np.zeros((0, 2, 2)), {})
            shapely.prepare(sparse_below[0])
            drawn = [np.asarray(x).reshape(-1, 2, 2) for _, e in fill_here for x in e]
            fill_below = (_union([f for f, _ in fill_here]),
                          np.concatenate(drawn) if drawn else np.zeros((0, 2, 2)), {})
            sparse_z = [(zz, r) for zz, r in sparse_z if zz >= z - 2 * w] + [(z, sparse_below[0])]
            layer = Layer(z_mm=z, height_mm=h, islands=islands, index=i)
            if supports_any:
                drawn_below = (drawn_below + [_segments(islands)])[-(n_gap + 1):]
            if cooling:
                layer = apply_min_layer_time(layer, s.min_layer_time_s if s.min_layer_time_s is not None
                                             else machine.cooling.min_layer_time_s,
                                             s.min_print_speed_mm_s if s.min_print_speed_mm_s is not None
                                             else machine.cooling.min_print_speed_mm_s)
            layers.append(layer)
            thins.append(thin)
            states.append((pos, sparse_below, fill_below, sparse_z, drawn_below) if keep[0] <= i < keep[1]
                          else None)
            if report:
                progress(1)
        return layers, thins, states

    # the layers a fresh start needs to reach a layer's state: the sparse regions two widths deep
    # and the support's rest below the Z gap
    warm = max(n_gap + 1, int(math.ceil(2 * w / float(hs.min()))) + 2)
    layers, thins = _run_layers(run, n, _fresh_state(), progress, warm, supports_any)
    thin = sum(thins)
    part = PartToolpath(name=name, layers=layers, warnings=list(warnings))
    if thin:
        part.warnings.append(f"{thin} islands are thinner than two extrusion widths: printed with "
                             f"fewer perimeters, and gap fill where even one does not fit")
    return part



#: layers above which one part's layers are sliced in two halves at once (two processes)
SPLIT_MIN_LAYERS = 80
#: whether :func:`slice_mesh` may slice a part's halves in two processes (a caller that already
#: slices several parts in a pool of processes turns it off)
PARALLEL_LAYERS = True
#: layers the second half's process slices twice: before its half, to reach the state the first
#: half leaves there (the first half the same number past its end, to find where they agree)
SPLIT_OVERLAP = 8
_SPLIT: tuple = ()        # what the forked process reads (inherited memory, not pickled)
#: how the last part was sliced: "one run", "joined at layer J" or "halves did not agree"
LAST_SPLIT = ""


def _fresh_state():
    import shapely

    return (None, (shapely.Polygon(), np.zeros((0, 2, 2)), {}), (shapely.Polygon(), np.zeros((0, 2, 2)), {}), [], [])


def _state_key(state) -> tuple:
    """A layer's leftover state, exactly (geometry as WKB, arrays as bytes): two runs that leave
    equal states print the same layers from there on."""
    import shapely

    pos, sparse_below, fill_below, sparse_z, drawn_below = state
    return (None if pos is None else np.asarray(pos, dtype=float).tobytes(),
            shapely.to_wkb(sparse_below[0]), np.asarray(sparse_below[1]).tobytes(),
            shapely.to_wkb(fill_below[0]), np.asarray(fill_below[1]).tobytes(),
            tuple((float(zz), shapely.to_wkb(r)) for zz, r in sparse_z),
            tuple(tuple(np.asarray(a).tobytes() for a in d) for d in drawn_below))


def _split_pending(args):
    run, = _SPLIT
    i0, i1, keep, compare_to = args
    layers, thins, states = run(i0, i1, _fresh_state(), False, (keep, compare_to))
    k = keep - i0
    return layers[k:], thins[k:], [_state_key(st) for st in states[k:compare_to - i0]]


def _run_layers(run, n: int, fresh, progress, warm: int, supported: bool = False):
    """Every layer of a part, the same as ``run(0, n, fresh)``: with two CPUs and more than
    :data:`SPLIT_MIN_LAYERS` layers, the second half is sliced at once in a forked process,
    starting ``SPLIT_OVERLAP + warm`` layers early from a fresh state; the first half runs
    ``SPLIT_OVERLAP`` layers past the middle, and the halves are joined after the first layer
    where both leave the same state (from there on both compute the same layers). When they
    never agree there, the first half goes on alone (the answer never depends on the split).

    A part with support material is sliced in one run: each layer's support lines are cut to what
    the support below holds, down to the bed, so no fresh start reaches their state."""
    import multiprocessing
    import os

    global _SPLIT, LAST_SPLIT
    report = progress is not None
    LAST_SPLIT = "one run"
    if (supported or not PARALLEL_LAYERS or n < SPLIT_MIN_LAYERS or (os.cpu_count() or 1) < 2
            or "fork" not in multiprocessing.get_all_start_methods()
            or multiprocessing.current_process().daemon):
        layers, thins, _ = run(0, n, fresh, report)
        return layers, thins
    from concurrent.futures import ProcessPoolExecutor

    m = n // 2
    j1 = min(n, m + SPLIT_OVERLAP)
    _SPLIT = (run,)
    try:
        with ProcessPoolExecutor(max_workers=1, mp_context=multiprocessing.get_context("fork")) as ex:
            job = ex.submit(_split_pending, (max(0, m - SPLIT_OVERLAP - warm), n, m, j1))
            layers, thins, states = run(0, j1, fresh, report, (m, j1))
            upper, upper_thins, upper_keys = job.result()
    finally:
        _SPLIT = ()
    for j in range(m, j1):
        if _state_key(states[j]) == upper_keys[j - m]:
            LAST_SPLIT = f"joined at layer {j}"
            if report:
                progress(n - j1)
            return layers[:j + 1] + upper[j + 1 - m:], thins[:j + 1] + upper_thins[j + 1 - m:]
    LAST_SPLIT = "halves did not agree"
    rest, rest_thins, _ = run(j1, n, states[j1 - 1], report)
    return layers + rest, thins + rest_thins


def _held_supports(supports, regions, hs, s: SliceSettings) -> list:
    """Each support layer's regions (body, interface: where the lines' centres run) kept within
    reach of what holds them, from the bed up: the support regions of the layer below, grown by
    a bead's overhang limit (w/2 + h·tan(threshold), less 0.05 mm), or the part's layers under
    the Z gap. Where a column narrows round a part that narrows upwards, the trimmed grid cells'
    tips otherwise reach farther out at each layer than the layer below, their sheath over air."""
    import shapely

    n = len(supports)
    if s.support == "none" or n < 2:
        return supports
    w = s.extrusion_width_mm
    tan = math.tan(math.radians(s.support_threshold_deg))
    n_gap = int(math.floor(s.support_z_gap_mm / s.layer_height_mm + 0.5))
    out = list(supports)
    prev = _union(out[0])
    for j in range(1, n):
        body, iface = out[j]
        if body.is_empty and iface.is_empty:
            prev = shapely.Polygon()
            continue
        reach = w / 2 + float(hs[j]) * tan - 0.05
        held = [prev.buffer(reach, quad_segs=2)] if not prev.is_empty else []
        held += [regions[k].buffer(float(hs[j]) * tan, quad_segs=2)
                 for k in range(max(0, j - 1 - n_gap), j) if not regions[k].is_empty]
        held = _union(held)
        here = _union([body, iface])
        if held.is_empty or not held.contains(here):
            body, iface = (shapely.MultiPolygon([p for p in polygons(g.intersection(held)) if p.area >= w * w])
                           if not g.is_empty and not held.is_empty else shapely.Polygon() for g in (body, iface))
            out[j] = (body, iface)
        prev = _union([body, iface])
    return out


def _bed_floor(regions, contact, s: SliceSettings):
    """Support on the bed under the overhangs of the layers whose Z gap reaches the bed (layers
    1 .. n_gap, n_gap = round(support_z_gap / h)): there is no room for a support column
    under them, so the first layer is printed there as support (a flange the overhang rests
    on), its lines' centres half a width and 0.05 mm clear of the part's own first layer."""
    import shapely

    if s.support == "none" or len(regions) < 2:
        return shapely.Polygon()
    w = s.extrusion_width_mm
    n_gap = int(math.floor(s.support_z_gap_mm / s.layer_height_mm + 0.5))
    over = _union([contact[i] for i in range(1, min(len(regions), n_gap + 1))])
    if over.is_empty:
        return over
    if not regions[0].is_empty:
        over = over.difference(regions[0].buffer(w / 2 + 0.05, quad_segs=2))
    return shapely.MultiPolygon([p for p in polygons(over) if p.area >= w * w])


def _perimeter(b: _Builder, s: SliceSettings, ring: np.ndarray, feat: Feature, lower) -> None:
    """One perimeter loop; with ``lower`` (the layer below grown by half a nozzle), the runs
    outside it (at least a width long) as overhang perimeters: round threads one width across
    at the bridge flow ratio and speed, labelled ``;TYPE:Overhang perimeter``."""
    import shapely

    if lower is None or lower.contains(shapely.LineString(ring)):
        b.add(ring, feat)
        return
    w = s.extrusion_width_mm
    for xy, over in _runs(ring, lower, w):
        if over:
            b.add(xy, Feature.OVERHANG_PERIMETER, width_mm=w, height_mm=w, flow=s.bridge_flow_ratio)
        else:
            b.add(xy, feat)


def _runs(ring: np.ndarray, region, min_len: float) -> list[tuple[np.ndarray, bool]]:
    """``ring`` ((k, 2), a polyline) cut where it crosses the outline of ``region``, in order:
    (points, outside) runs; an outside run shorter than ``min_len`` joins its neighbours."""
    import shapely

    seg_len = np.hypot(*np.diff(ring, axis=0).T)
    cum = np.r_[0.0, np.cumsum(seg_len)]
    total = float(cum[-1])
    line = shapely.LineString(ring)
    hits = shapely.get_coordinates(shapely.intersection(line, region.boundary))
    ds = np.unique(np.r_[0.0, shapely.line_locate_point(line, shapely.points(hits)) if len(hits) else [], total])
    ds = ds[np.r_[True, np.diff(ds) > 1e-6]]
    if len(ds) < 2:
        return [(ring, False)]
    mids = shapely.line_interpolate_point(line, (ds[:-1] + ds[1:]) / 2)
    out_flags = ~shapely.contains_xy(region, shapely.get_x(mids), shapely.get_y(mids))
    # an outside run too short to matter stays in the perimeter
    for k in np.flatnonzero(out_flags):
        if ds[k + 1] - ds[k] < min_len:
            out_flags[k] = False
    runs = []
    a = 0
    for k in range(1, len(out_flags) + 1):
        if k == len(out_flags) or out_flags[k] != out_flags[a]:
            runs.append((ds[a], ds[k], bool(out_flags[a])))
            a = k
    out = []
    for d0, d1, flag in runs:
        inner = (cum > d0 + 1e-9) & (cum < d1 - 1e-9)
        pts = np.vstack([_at(ring, cum, d0), ring[inner], _at(ring, cum, d1)])
        out.append((pts, flag))
    return out


def _at(ring: np.ndarray, cum: np.ndarray, d: float) -> np.ndarray:
    """The point ``d`` mm along the polyline ``ring`` (cumulative lengths ``cum``)."""
    k = int(np.clip(np.searchsorted(cum, d, side="right") - 1, 0, len(ring) - 2))
    t = 0.0 if cum[k + 1] <= cum[k] else (d - cum[k]) / (cum[k + 1] - cum[k])
    return ring[k] + (ring[k + 1] - ring[k]) * min(max(t, 0.0), 1.0)


def _support(b: _Builder, s: SliceSettings, body, iface, first: bool = False, origin=(0.0, 0.0),
             below=None, h: float | None = None) -> None:
    """One layer of support (:func:`~hybridfab.additive.slicing.support.support_lines`);
    ``below`` ((k, 2, 2) segments of what the layers below printed, see :func:`_below_segments`;
    None on the bed): the lines are cut to what it holds, within a bead's overhang limit
    (w/2 + h·tan(threshold), less 0.06 mm) (:func:`~hybridfab.additive.slicing.support.held_lines`)."""
    lines = support_lines(body, iface, s, first, b.pos, origin)
    if below is not None:
        w = s.extrusion_width_mm
        reach = w / 2 + (b.h if h is None else h) * math.tan(math.radians(s.support_threshold_deg)) - 0.06
        lines = held_lines(lines, below, reach, s.bridge_max_span_mm, w)
    for xy, feat in lines:
        b.add(xy, feat)


def _segments(islands) -> tuple:
    """The extrusion of one layer as ((k, 2, 2) support segments, (k, 2, 2) part segments)."""
    sup, part = [], []
    for isl in islands:
        for p in isl.paths:
            if p.is_travel or len(p.xyz) < 2:
                continue
            xy = p.xyz[:, :2]
            seg = np.stack([xy[:-1], xy[1:]], axis=1)
            (sup if p.feature in (Feature.SUPPORT, Feature.SUPPORT_INTERFACE) else part).append(seg)
    return tuple(np.concatenate(x) if x else np.zeros((0, 2, 2)) for x in (sup, part))


def _below_segments(drawn: list, n_gap: int) -> np.ndarray:
    """What a support line of the next layer may rest on: everything the layer below printed,
    and the part's extrusion of the layer under the Z gap (the support stands on the part)."""
    if not drawn:
        return np.zeros((0, 2, 2))
    out = list(drawn[-1])
    if n_gap >= 1 and len(drawn) > n_gap:
        out.append(drawn[-1 - n_gap][1])
    return np.concatenate(out)


def _gap_fill(b: _Builder, s: SliceSettings, poly, shells, h: float) -> None:
    """Centre lines of the walls narrower than the external perimeter needs (where its inward
    offset vanishes), one variable-width extrusion each (width: twice the distance to the
    outline, at most two extrusion widths).

    With inner perimeters one bead spacing (less than a width) apart, the beads of a perimeter
    loop whose next loop does not fit still cover the strip inside it, so only the outer walls
    can be left empty.
    """
    w = s.extrusion_width_mm
    if shells:
        g0 = shells[0][1]
        if g0.is_empty:
            gaps = poly
        else:
            cover = g0.buffer(w / 2, join_style="mitre", mitre_limit=3.0)
            gaps = poly.difference(cover)
    else:
        gaps = poly
    if gaps.is_empty:
        return
    gaps = gaps.buffer(-0.05 * w, quad_segs=1).buffer(0.05 * w, quad_segs=1)
    for piece in polygons(gaps):
        if piece.area < 0.5 * w * w:
            continue
        mean_w = 2 * piece.area / piece.exterior.length
        if mean_w < 0.25 * w:
            continue
        for xy, wd in _centre_lines(piece, w, h):
            b.add(xy, Feature.GAP_FILL, width_mm=wd)


def _centre_lines(piece, w: float, h: float) -> list[tuple[np.ndarray, np.ndarray]]:
    """Approximate medial axis of a thin polygon: the Voronoi edges of its densified outline
    that lie inside it and away from it, merged into polylines; (xy, width per segment)."""
    import shapely

    edge = shapely.segmentize(piece.boundary, w / 4)
    pts = shapely.extract_unique_points(edge)
    vor = shapely.voronoi_polygons(pts, only_edges=True)
    segs = shapely.get_parts(shapely.intersection(vor, piece))
    segs = [g for g in segs if isinstance(g, shapely.LineString) and g.length > 1e-6]
    if not segs:
        return []
    mids = shapely.line_interpolate_point(segs, 0.5, normalized=True)
    dist = shapely.distance(piece.boundary, mids)
    t = dist.max()
    keep = [g for g, d in zip(segs, dist) if d >= 0.6 * t]
    merged = shapely.line_merge(shapely.MultiLineString(keep))
    out = []
    for ln in shapely.get_parts(merged):
        if ln.length < w:
            continue
        ln = shapely.simplify(ln, 0.02)
        xy = np.asarray(ln.coords)[:, :2]
        m = shapely.points((xy[1:] + xy[:-1]) / 2)
        wd = np.clip(2 * shapely.distance(piece.boundary, m), max(1.05 * h, 0.3 * w), 2 * w)
        out.append((xy, wd))
    return out


def _fill(b: _Builder, s: SliceSettings, poly, fill_solid, fill_sparse, below, above, under, over,
          angle: float, first: bool, i: int, bridges=(), sparse_below=None, bridgeable=None, grown=None,
          fill_below=None, emitted=None):
    """Solid (top / bottom / internal) and sparse fill of one island; returns its sparse infill
    (region, (k, 2, 2) line segments) or None: for the layer above, solid fill over it is an
    internal bridge. ``emitted`` (a list) gets every fill line drawn ((k, 2, 2) arrays);
    ``fill_below``: the layer below's fill region and lines (:func:`_solid_lines`)."""
    import shapely

    if emitted is None:
        emitted = []
    if fill_sparse.is_empty:
        return None
    sp = s.spacing_mm
    min_area = max(s.min_feature_area_mm2, sp * sp)
    # below/above: the region common to the next k layers; None: fewer than k layers there
    # (all solid); False: no solid layers asked for
    ex_below = shapely.Polygon() if below is False else _exposed(fill_solid, below)
    ex_above = shapely.Polygon() if above is False else _exposed(fill_solid, above)
    solid_zone = _union([ex_below, ex_above])
    if (grown is not None and not grown.is_empty and solid_zone.area < 0.999 * fill_solid.area
            and grown.intersects(fill_solid)):
        # the top and bottom surfaces in reach, grown into the infill to anchor them (PrusaSlicer's
        # external_infill_margin): a shell band on a slope is not grown, only a surface wide
        # enough to reach past the perimeters of its own layer
        solid_zone = _union([solid_zone, grown.intersection(fill_solid)])
    if not solid_zone.is_empty and solid_zone.area < 0.999 * fill_solid.area:
        # the parts of the solid layers narrower than six widths (a shell band on a slope) grow
        # three widths into the infill, so that they can be filled and hold (PrusaSlicer's
        # discover_horizontal_shells grows its "too narrow" shells so)
        m = 3 * s.extrusion_width_mm
        narrow = solid_zone.difference(_opening(solid_zone, m, mitre=True))
        if narrow.area > min_area:
            grow = narrow.buffer(m, join_style="mitre", mitre_limit=3.0)
            solid_zone = _union([solid_zone, grow.intersection(fill_solid)])
    if solid_zone.is_empty:
        top = bottom = rest = solid_zone
    else:
        top = _exposed(fill_solid, over) if above is not False else shapely.Polygon()
        bottom = _exposed(fill_solid, under) if below is not False else shapely.Polygon()
        bottom = bottom.difference(top) if not top.is_empty else bottom
        covered = _union([top, bottom])
        rest = solid_zone.difference(covered) if not covered.is_empty else solid_zone
    sparse = fill_sparse.difference(solid_zone.buffer(sp / 2)) if not solid_zone.is_empty else fill_sparse
    w = s.extrusion_width_mm
    for g, a in bridges:
        # straight across the gap and into the anchors, round threads one width apart
        if bottom.is_empty or not bottom.intersects(g):
            continue
        zone = _clean(solid_zone.intersection(g.buffer(2 * w, quad_segs=2)), min_area)
        if zone.is_empty:
            continue
        bottom, rest, top = (z.difference(zone) if not z.is_empty else z for z in (bottom, rest, top))
        flow = s.bridge_flow_ratio * math.pi * (w / 2) ** 2 / float(bead_area_mm2(w, b.h))
        for seg in fill_lines(zone, w, a):
            b.add(seg, Feature.BRIDGE_INFILL, flow=flow)
            emitted.append(seg)
    if bridgeable is not None and not bridgeable.is_empty:
        # internal solid fill only: a top surface over sparse infill stays a top surface
        zones = [rest]
        _internal_bridge(b, s, sparse_below, bridgeable, angle, min_area, zones, fill_sparse, emitted, fill_below)
        rest, = zones
    for zone, feat in ((bottom, Feature.BOTTOM), (rest, Feature.SOLID_INFILL), (top, Feature.TOP)):
        zone = _clean(zone, min_area)
        if zone.is_empty:
            continue
        _solid_lines(b, s, zone, feat, angle, sparse_below, fill_below, fill_sparse, emitted)
    sparse = _clean(sparse, min_area)
    if s.infill_density <= 0 or sparse.is_empty:
        return None
    if s.solid_infill_below_area_mm2 > 0 and s.infill_density < 0.999:
        # small infill regions are printed solid (PrusaSlicer's solid_infill_below_area)
        small = [p for p in polygons(sparse) if p.area < s.solid_infill_below_area_mm2]
        if small:
            sparse = shapely.MultiPolygon([p for p in polygons(sparse)
                                           if p.area >= s.solid_infill_below_area_mm2])
            for p in small:
                zone = _clean(inset(p, sp / 2), min_area)
                if bridgeable is not None and not bridgeable.is_empty:
                    zones = [zone]                # over the sparse infill below: a bridge too
                    _internal_bridge(b, s, sparse_below, bridgeable, angle, min_area, zones, fill_sparse,
                                     emitted, fill_below)
                    zone = _clean(zones[0], min_area)
                _solid_lines(b, s, zone, Feature.SOLID_INFILL, angle, sparse_below, fill_below, fill_sparse,
                             emitted)
            if sparse.is_empty:
                return None
    if s.infill_density >= 0.999:
        printed = None                   # full density: solid, carries the layer above
        segs = fill_lines(sparse, sp, angle)
        link = 2.5 * sp
    elif s.infill_pattern == "grid":
        gap = 2 * sp / s.infill_density
        printed = sparse
        segs = fill_lines(sparse, gap, math.pi / 4) + fill_lines(sparse, gap, -math.pi / 4)
        link = 0.0          # crossing lines: linking along the outline would cross the other set
    else:
        gap = sp / s.infill_density
        printed = sparse
        segs = fill_lines(sparse, gap, angle)
        link = 2.5 * gap
    # no connector along the edge of this layer's solid zone where it lies over the inside of
    # the sparse infill below (where a solid zone starts): it would hang between the ends of the
    # lines below; along the perimeters and over solid fill it rests on them
    avoid = None
    if link > 0 and not solid_zone.is_empty and sparse_below is not None and not sparse_below[0].is_empty:
        deep = _deep(sparse_below, s.extrusion_width_mm)
        if not deep.is_empty and solid_zone.buffer(sp, quad_segs=2).intersects(deep):
            avoid = solid_zone.buffer(sp, quad_segs=2).intersection(deep)
            shapely.prepare(avoid)
    for pl in link_lines(segs, sparse, link, b.pos, avoid):
        b.add(pl, Feature.SPARSE_INFILL)
    emitted.extend(segs)
    return (printed, np.array(segs).reshape(-1, 2, 2)) if printed is not None else None


def _solid_lines(b: _Builder, s: SliceSettings, zone, feat: Feature, angle: float, sparse_below, fill_below,
                 fill_region, emitted: list) -> None:
    """Solid fill lines across ``zone``, linked into paths; the lines drawn are appended to
    ``emitted``. Where the zone's edge lies over the inside of the fill below (``fill_below``:
    the layer below's fill region and fill lines) away from its lines -- the inner edge of a
    slope's solid band over the sparse infill, or over the strip between the band below and its
    sparse infill -- a line ending there would end, or turn back, over air: each such end is
    carried on to the next line below it would cross (inside ``fill_region``, within one sparse
    gap), or to the edge of the fill below (by its perimeters); if it cannot, back to the last
    line it crossed below (:func:`_anchor_ends`; outside the sparse infill at most a width back:
    more would leave a hole under the next layer), so that the bead over a gap is a short bridge held at
    both ends; the connectors between lines may then run along a line below but not across a gap."""
    import shapely

    sp, w = s.spacing_mm, s.extrusion_width_mm
    segs = fill_lines(zone, sp, angle)
    region, avoid = zone, None
    gap = sp / s.infill_density if 0 < s.infill_density < 0.999 else sp
    old = np.array(segs).reshape(-1, 2, 2)
    new = old
    # over the inside of the sparse infill below: on to the next sparse line, or back to the last;
    # then over the rest of the fill below (between a solid band's last line and the sparse
    # infill): on to the next line below, or back by at most a width (more would leave a hole
    # under the next layer there)
    for below, pull_back in ((sparse_below, math.inf), (fill_below, w)):
        if not len(new) or below is None or not len(below[1]) or below[0].is_empty or not below[0].intersects(zone):
            continue
        deep = _deep(below, w)
        if not deep.is_empty and deep.intersects(zone.boundary):
            new = _anchor_ends(new, below[1], deep, fill_region, w / 2 + 0.5 * b.h, 1.05 * gap, w, pull_back)
    moved = np.any(np.abs(new - old) > 1e-9, axis=2) if len(old) else np.zeros((0, 2), bool)
    if moved.any():
        segs = list(new)
        lines = fill_below[1]
        deep = _deep(fill_below, w)
        ext = shapely.union_all(shapely.buffer(
            shapely.linestrings(np.stack([old[moved], new[moved]], axis=1)), 0.6 * sp, quad_segs=2))
        region = _union([zone, ext])
        # round the carried ends, no connector over a gap between the lines below (a point within
        # w/2 of a line rests on it; solid fill below, sp apart, is covered)
        local = deep.intersection(ext.buffer(sp, quad_segs=2))
        shapely.prepare(local)
        if "tree" not in fill_below[2]:
            fill_below[2]["tree"] = shapely.STRtree(shapely.linestrings(lines))
        tree = fill_below[2]["tree"]

        def avoid(pts):
            out = shapely.contains_xy(local, pts[:, 0], pts[:, 1])
            k = np.flatnonzero(out)
            if len(k):
                held = tree.query(shapely.points(pts[k]), predicate="dwithin", distance=w / 2)[0]
                out[k[np.unique(held)]] = False
            return out
    emitted.extend(segs)
    for pl in link_lines(segs, region, 2.5 * sp, b.pos, avoid):
        b.add(pl, feat)


def _grown_shells(regions, same, i: int, solid_inset: float, s: SliceSettings, cache: dict):
    """The top surfaces of layers i .. i + top_layers − 1 and the bottom surfaces of layers
    i − bottom_layers + 1 .. i, each grown ``external_infill_margin_mm`` into its own layer's
    fill area, united (None: no margin). A layer's own top (bottom) surface is the part of its
    fill area (its outline inset by ``solid_inset``) outside the layer above (below); on a slope
    steeper than the perimeters are wide it is empty, so the shell band there stays as it is,
    as in PrusaSlicer, which grows only the top and bottom surfaces left inside the perimeters
    and carries them down (up) through the solid layers."""
    if s.external_infill_margin_mm <= 0:
        return None
    n = len(regions)
    for k in [k for k in cache if k < i - s.bottom_layers]:
        del cache[k]              # no longer in reach of this layer and the ones above
    out = []
    if s.top_layers > 0:
        out += [_own_surfaces(regions, same, j, solid_inset, s, cache)[0] for j in range(i, min(n, i + s.top_layers))]
    if s.bottom_layers > 0:
        out += [_own_surfaces(regions, same, j, solid_inset, s, cache)[1]
                for j in range(max(0, i - s.bottom_layers + 1), i + 1)]
    return _union(out)


def _own_surfaces(regions, same, j: int, solid_inset: float, s: SliceSettings, cache: dict):
    """(top, bottom) surfaces of layer j inside its fill area, grown by the margin, cached."""
    import shapely

    if j not in cache:
        n = len(regions)
        fill = inset(regions[j], solid_inset)
        empty = shapely.Polygon()
        if fill.is_empty:
            cache[j] = (empty, empty)
        else:
            min_area = max(s.min_feature_area_mm2, s.spacing_mm ** 2)
            top = fill if j + 1 >= n else empty if same[j] else _exposed(fill, regions[j + 1])
            bot = fill if j == 0 else empty if same[j - 1] else _exposed(fill, regions[j - 1])
            m = s.external_infill_margin_mm
            grown = []
            for g in (top, bot):
                g = _clean(g, min_area) if not g.is_empty else g
                grown.append(empty if g.is_empty else g.buffer(m, quad_segs=2).intersection(fill))
            cache[j] = tuple(grown)
    return cache[j]


def _bridgeable(sparse_z: list, bottom_z: float, w: float):
    """Where an internal bridge may go: over the sparse infill of every layer whose top is at
    or above ``bottom_z`` (the bridge thread, one width tall, reaches that deep), the
    intersection of those layers' sparse regions ((top z, region) in ``sparse_z``)."""
    import shapely

    regs = [r for zz, r in sparse_z if zz >= bottom_z]
    if not regs or any(r.is_empty for r in regs):
        return shapely.Polygon()
    out = regs[-1]
    for r in regs[:-1]:
        if not r.equals_exact(out, 0.0):
            out = out.intersection(r)
    return out


def _opening(g, d: float, mitre: bool = False):
    """``g`` without its parts narrower than 2·d (shrunk by d, grown back, kept inside g);
    mitre: sharp corners (a corner of ``g`` is not cut off as narrow)."""
    import shapely

    kw = {"join_style": "mitre", "mitre_limit": 5.0} if mitre else {"quad_segs": 2}
    core = g.buffer(-d, **kw)
    if core.is_empty:
        return shapely.Polygon()
    return core.buffer(d, **kw).intersection(g)


def _internal_bridge(b: _Builder, s: SliceSettings, sparse_below, region, angle: float, min_area: float,
                     zones: list, fill_region, emitted: list | None = None, fill_below=None) -> None:
    """The internal solid fill over sparse infill, printed as a bridge (PrusaSlicer's
    internal bridge): ``region`` is where the layers below have sparse infill through the
    bridge thread's height (:func:`_bridgeable`); the solid fill over it, without the parts
    narrower than six widths (PrusaSlicer opens it by three bridge widths: a narrow ring over
    the sparse infill is plain solid fill), becomes round threads one width apart at the bridge flow and speed, straight
    across the sparse lines below (this layer's fill angle, perpendicular to the previous
    layer's rectilinear lines; across one of the two sets of a grid), each line reaching one
    spacing past the sparse region so that its ends rest on the perimeters or the solid fill
    below. A line end that still lies over the sparse infill (the inner edge of a ledge's solid
    ring) is carried on, inside ``fill_region``, to the next sparse line below it (at most two
    sparse gaps), so that it is anchored there. ``zones`` (internal solid fill) lose the
    bridged part, in place."""

    _, lines, _ = sparse_below
    sp, w = s.spacing_mm, s.extrusion_width_mm
    deep = None
    flow = s.bridge_flow_ratio * math.pi * (w / 2) ** 2 / float(bead_area_mm2(w, b.h))
    reach = w / 2                # well inside the check's w/2 + h: an end this close is anchored
    gap = sp / s.infill_density if 0 < s.infill_density < 0.999 else sp
    for k, zone in enumerate(zones):
        if zone.is_empty or not zone.intersects(region):
            continue
        if deep is None:
            deep = _deep(sparse_below, w)
        core = _opening(_clean(zone.intersection(region), min_area), 3 * w)
        if core.is_empty:
            continue
        part = _clean(zone.intersection(core.buffer(sp, quad_segs=2)), min_area)
        if part.is_empty:
            continue
        zones[k] = zone.difference(part)
        # the solid fill stops a spacing short of the inner perimeter; the bridge reaches on
        # into the strip the sparse infill overlaps, to rest on the perimeter (not past the rest
        # of the solid fill)
        reach_in = part.buffer(w, quad_segs=2).intersection(fill_region)
        if not zones[k].is_empty:
            reach_in = reach_in.difference(zones[k])
        part = _clean(reach_in, min_area)
        if part.is_empty:
            continue
        segs = fill_lines(part, w, angle)
        if len(lines) and segs and not deep.is_empty:
            segs = _anchor_ends(np.array(segs), lines, deep, fill_region, reach, 2 * gap, w)
        if segs is not None and len(segs) and fill_below is not None and len(fill_below[1]) \
                and not fill_below[0].is_empty:
            # an end over the rest of the fill below (past a solid band's last line): on to the
            # next line below, or at most a width back (see _solid_lines)
            segs = _anchor_ends(np.asarray(segs).reshape(-1, 2, 2), fill_below[1], _deep(fill_below, w),
                                fill_region, reach, 1.05 * gap, w, pull_back=w)
        if emitted is not None:
            emitted.extend(segs)
        for pl in link_lines(list(segs), part, 2.5 * w, b.pos):
            b.add(pl, Feature.BRIDGE_INFILL, flow=flow)


def _deep(sparse_below, w: float):
    """The inside of the (sparse infill or fill) region below (half a width in from its edge), cached."""
    import shapely

    region, _, cache = sparse_below
    if "deep" not in cache:
        cache["deep"] = region.buffer(-0.5 * w, quad_segs=2)
        shapely.prepare(cache["deep"])
    return cache["deep"]


def _anchor_ends(segs: np.ndarray, lines: np.ndarray, deep, fill_region, reach: float,
                 longest: float, min_len: float, pull_back: float = math.inf) -> np.ndarray:
    """Move each end of ``segs`` ((n, 2, 2)) that lies over ``deep`` (the inside of the region
    below that ``lines`` fill) and farther than ``reach`` from its ``lines`` outwards along the
    segment to the nearest crossing of one of those lines or, if nearer, just past where it
    leaves ``deep`` (within ``longest``, staying in ``fill_region``), else back to the nearest
    crossing inwards (at most ``pull_back`` back, the segment keeping ``min_len``)."""
    import shapely

    out = segs.copy()
    tree = shapely.STRtree(shapely.linestrings(lines))
    for end in (0, 1):
        pts = segs[:, end]
        d = segs[:, end] - segs[:, 1 - end]
        d = d / np.maximum(np.hypot(*d.T), 1e-12)[:, None]
        free = shapely.contains_xy(deep, pts[:, 0], pts[:, 1])
        if free.any():
            # not within reach of a line below
            k = np.flatnonzero(free)
            near = tree.query(shapely.points(pts[k]), predicate="dwithin", distance=reach)[0]
            free[k[np.unique(near)]] = False
        for j in np.flatnonzero(free):
            a = pts[j]
            # the lines below that a ray along the segment, either way, may cross
            cand = tree.query(shapely.LineString([a - d[j] * (float(np.hypot(*(segs[j, 1] - segs[j, 0]))) + 0.2),
                                                  a + d[j] * (longest + 0.2)]))
            p, q = lines[cand, 0], lines[cand, 1]
            e = q - p
            # ray a + u d against the segments p + v e
            den = d[j, 0] * e[:, 1] - d[j, 1] * e[:, 0]
            ok = np.abs(den) > 1e-9
            r = p - a
            u = np.where(ok, (r[:, 0] * e[:, 1] - r[:, 1] * e[:, 0]) / np.where(ok, den, 1), np.inf)
            v = np.where(ok, (r[:, 0] * d[j, 1] - r[:, 1] * d[j, 0]) / np.where(ok, den, 1), -1)
            hit = ok & (u > 0) & (u <= longest) & (v >= 0) & (v <= 1)
            # the nearest crossing, or just past where the line leaves the inside of the sparse
            # region (over its edge, by the perimeters below) if that comes first; within the fill
            cross = float(u[hit].min()) if hit.any() else math.inf
            ray = shapely.LineString([a, a + d[j] * (longest + 0.1)])
            # (the fill may end first: 0.1 mm short of the sparse region's margin, the end lies
            # within w/2 + 0.1 of the edge of the sparse lines below, by the perimeter or solid fill)
            run_deep = _run_in(ray, deep)
            stop = min(cross + 0.1, run_deep + 0.1, _run_in(ray, fill_region) - 0.01)
            ahead = stop if stop > 0 and (stop >= cross or stop >= run_deep - 0.1) else None
            # else end just past the last crossing before this end, if the line keeps at least
            # ``min_len``
            length = float(np.hypot(*(segs[j, 1] - segs[j, 0])))
            back = ok & (u < -0.1) & (u >= -min(length - min_len, pull_back - 0.1)) & (v >= 0) & (v <= 1)
            behind = float(u[back].max()) + 0.1 if back.any() else None
            if ahead is not None:
                out[j, end] = a + d[j] * ahead
            elif behind is not None:
                out[j, end] = a + d[j] * behind
    return out


def _run_in(ray, region) -> float:
    """How far ``ray`` (a LineString) runs from its start inside ``region`` (0: it starts outside)."""
    import shapely

    a = shapely.Point(ray.coords[0])
    for g in shapely.get_parts(shapely.intersection(ray, region)):
        if g.geom_type == "LineString" and shapely.distance(g, a) < 1e-6:
            return float(g.length)
    return 0.0


def _clean(g, min_area: float):
    import shapely

    return shapely.MultiPolygon([p for p in polygons(g) if p.area >= min_area])


def apply_min_layer_time(layer: Layer, min_layer_time_s: float, min_print_speed_mm_s: float,
                         other_time_s: float = 0.0) -> Layer:
    """Slow the extrusions of ``layer`` so that it lasts at least ``min_layer_time_s``.

    other_time_s : time spent elsewhere between two passes over this part (other parts of a
        layer-by-layer plate), which counts towards the cooling time
    Returns a new layer (the input is not changed) if a slowdown applies, else the same layer.
    """
    if min_layer_time_s <= 0:
        return layer
    t_extr = sum(p.nominal_time_s for p in layer.paths() if not p.is_travel)
    t_other = sum(p.nominal_time_s for p in layer.paths() if p.is_travel) + other_time_s
    need = min_layer_time_s - t_other
    if t_extr <= 0 or t_extr >= need:
        return layer
    factor = t_extr / need
    islands = [Island([p if p.is_travel else p.with_speed_factor(factor, min_print_speed_mm_s)
                       for p in isl.paths], isl.outline) for isl in layer.islands]
    return replace(layer, islands=islands)

"""The built-in slicer's support material, bridges and gap fill."""

import numpy as np
import pytest
import shapely
import shapely.affinity
import trimesh
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hybridfab.additive.slicing import slice_mesh
from hybridfab.config.slicing import SliceSettings, apply_overrides
from hybridfab.errors import UserError
from hybridfab.gcode.writer import write_plate
from hybridfab.machine import load_machine
from hybridfab.toolpath import Plate
from hybridfab.toolpath.features import Feature

MACHINE = load_machine("desktop")
SUPPORT = {Feature.SUPPORT, Feature.SUPPORT_INTERFACE}
C = (125.0, 105.0)


def block(x, y, z0, z1, at=C):
    m = trimesh.creation.box((x, y, z1 - z0))
    m.apply_translation((at[0], at[1], (z0 + z1) / 2))
    return m


def mushroom(stem=4.0, cap=14.0, h=4.0, t=1.6, dx=0.0, dy=0.0):
    """A square stem with a wide square cap on top: the cap's underside overhangs."""
    return trimesh.util.concatenate([block(stem, stem, 0, h),
                                     block(cap, cap, h, h + t, (C[0] + dx, C[1] + dy))])


def centre(mesh):
    """The XY centre of a mesh's bounding box: a node of its support's grid."""
    return tuple((mesh.bounds[0][:2] + mesh.bounds[1][:2]) / 2)


def grid_cover(poly, pitch, origin):
    """The cells of the grid of ``pitch`` through ``origin`` that ``poly`` overlaps."""
    x0, y0, x1, y1 = poly.bounds
    ox, oy = origin
    cells = [shapely.box(ox + i * pitch, oy + j * pitch, ox + (i + 1) * pitch, oy + (j + 1) * pitch)
             for i in range(int(np.floor((x0 - ox) / pitch)), int(np.floor((x1 - ox) / pitch)) + 1)
             for j in range(int(np.floor((y0 - oy) / pitch)), int(np.floor((y1 - oy) / pitch)) + 1)]
    return shapely.unary_union([c for c in cells if c.intersection(poly).area > 1e-6])


def paths_of(part, feats):
    return [(lay, p) for lay in part.layers for p in lay.paths() if p.feature in feats]


@pytest.fixture(scope="module")
def capped():
    return slice_mesh(mushroom(), SliceSettings(), MACHINE, name="mushroom")


def test_support_under_the_cap_up_to_the_z_gap(capped):
    s = SliceSettings()
    sup = paths_of(capped, SUPPORT)
    assert sup
    zs = sorted({round(lay.z_mm, 3) for lay, _ in sup})
    assert zs[0] == pytest.approx(0.2)                       # from the bed
    assert zs[-1] == pytest.approx(4.0 - s.support_z_gap_mm)  # one free layer under the cap
    assert all(round(lay.z_mm, 3) <= 4.0 - s.support_z_gap_mm + 1e-6 for lay, _ in sup)
    # the top support_interface_layers layers are interface, the rest is sparse body
    by_z = {}
    for lay, p in sup:
        by_z.setdefault(round(lay.z_mm, 3), set()).add(p.feature)
    top = zs[-s.support_interface_layers:]
    assert all(by_z[z] == {Feature.SUPPORT_INTERFACE} for z in top)
    assert all(Feature.SUPPORT in by_z[z] for z in zs[:-s.support_interface_layers - 1])
    body = sum(p.extruded_mm for _, p in sup if p.feature is Feature.SUPPORT) / len(zs[:-2])
    iface = sum(p.extruded_mm for _, p in sup if p.feature is Feature.SUPPORT_INTERFACE) / 2
    assert iface > 2 * body                                  # the body is sparse, the interface dense
    on_bed = sum(p.extruded_mm for lay, p in sup if lay.index == 0)
    above = sum(p.extruded_mm for lay, p in sup if lay.index == 5)
    assert on_bed > 2.5 * above                              # a solid first layer holds on the bed (both sheathed)


def test_support_keeps_the_xy_gap_and_stays_in_the_footprint(capped):
    s = SliceSettings()
    stem = shapely.box(C[0] - 2, C[1] - 2, C[0] + 2, C[1] + 2)
    cap = shapely.box(C[0] - 7, C[1] - 7, C[0] + 7, C[1] + 7)
    cover = grid_cover(cap, s.support_spacing_mm, C).buffer(s.extrusion_width_mm / 2 + 1e-4, join_style="mitre")
    for lay, p in paths_of(capped, SUPPORT):
        pts = shapely.points(p.xyz[:, :2])
        assert shapely.distance(stem, pts).min() >= s.support_xy_gap_mm + s.extrusion_width_mm / 2 - 1e-6
        if lay.index > 0:                 # the first layer is the base flange
            assert shapely.contains(cover, pts).all()
    fp = capped.footprint()
    assert fp.buffer(1e-4).contains(shapely.MultiPoint(np.vstack(
        [p.xyz[:, :2] for _, p in paths_of(capped, SUPPORT)])))
    assert capped.height_mm == pytest.approx(5.6)


def test_support_none_and_the_setting_names():
    s = apply_overrides(SliceSettings(), ["support=none"])
    assert s.support == "none"
    part = slice_mesh(mushroom(), s, MACHINE, name="m")
    assert not paths_of(part, SUPPORT)
    with pytest.raises(UserError, match="support"):
        SliceSettings.from_dict({"support": "everywhere"})
    with pytest.raises(UserError, match="support_threshold_deg"):
        SliceSettings(support_threshold_deg=95)
    t = SliceSettings.from_dict({"support": "buildplate", "support_threshold_deg": 60, "support_z_gap_mm": 0.4,
                                 "support_xy_gap_mm": 1.0, "support_spacing_mm": 3.0,
                                 "support_interface_layers": 3, "support_speed_mm_s": 40,
                                 "bridge_max_span_mm": 5})
    assert (t.support, t.support_interface_layers, t.bridge_max_span_mm) == ("buildplate", 3, 5)


def test_steep_walls_need_no_support():
    # a cone widening upwards at 30 degrees from the vertical, below the 45 degree threshold
    cone = trimesh.creation.cone(radius=4, height=4 / np.tan(np.radians(30)), sections=64)
    cone.apply_transform(trimesh.transformations.rotation_matrix(np.pi, (1, 0, 0)))
    cone.apply_translation((C[0], C[1], -cone.bounds[0][2]))
    cone = cone.slice_plane((0, 0, 1.0), (0, 0, 1), cap=True)
    cone.apply_translation((0, 0, -cone.bounds[0][2]))
    assert not paths_of(slice_mesh(cone, SliceSettings(), MACHINE, name="cone"), SUPPORT)
    # the same at 60 degrees from the vertical needs it
    flat = trimesh.creation.cone(radius=8, height=8 / np.tan(np.radians(60)), sections=64)
    flat.apply_transform(trimesh.transformations.rotation_matrix(np.pi, (1, 0, 0)))
    flat.apply_translation((C[0], C[1], -flat.bounds[0][2]))
    flat = flat.slice_plane((0, 0, 1.0), (0, 0, 1), cap=True)
    flat.apply_translation((0, 0, -flat.bounds[0][2]))
    assert paths_of(slice_mesh(flat, SliceSettings(), MACHINE, name="flat"), SUPPORT)


def test_buildplate_support_does_not_stand_on_the_part():
    # a wide base, a stem and a cap: the cap's overhang is above the base, except where it
    # reaches beyond it
    mesh = trimesh.util.concatenate([block(10, 10, 0, 1), block(3, 3, 1, 4),
                                     block(16, 6, 4, 5.2)])
    auto = slice_mesh(mesh, SliceSettings(), MACHINE, name="a")
    plate = slice_mesh(mesh, SliceSettings(support="buildplate"), MACHINE, name="b")
    base = shapely.box(C[0] - 5, C[1] - 5, C[0] + 5, C[1] + 5)

    def over_base(part):
        pts = np.vstack([p.xyz[:, :2] for lay, p in paths_of(part, SUPPORT) if lay.z_mm > 1.0])
        return shapely.contains_xy(base, pts[:, 0], pts[:, 1])

    assert over_base(auto).any()               # auto: also on the base's top
    assert not over_base(plate).any()          # buildplate: only the columns beside the base
    assert paths_of(plate, SUPPORT)
    # auto leaves the Z gap above the base: no support on the first layer above it
    s = SliceSettings()
    first_on_base = min(lay.z_mm for lay, p in paths_of(auto, SUPPORT)
                        if lay.z_mm > 1.0 and over_base_path(p, base))
    assert first_on_base >= 1.0 + s.support_z_gap_mm + s.layer_height_mm - 1e-6


def over_base_path(p, base):
    return shapely.contains_xy(base, p.xyz[:, 0], p.xyz[:, 1]).any()


def bridge_mesh(gap):
    """Two pillars ``gap`` mm apart along X with a slab across their tops."""
    a = block(3, 8, 0, 3, (C[0] - gap / 2 - 1.5, C[1]))
    b = block(3, 8, 0, 3, (C[0] + gap / 2 + 1.5, C[1]))
    return trimesh.util.concatenate([a, b, block(gap + 6, 8, 3, 4.2)])


def test_short_bridge_is_bridged_without_support():
    part = slice_mesh(bridge_mesh(6), SliceSettings(), MACHINE, name="bridge")
    assert not paths_of(part, SUPPORT)
    br = paths_of(part, {Feature.BRIDGE_INFILL})
    assert br and {round(lay.z_mm, 3) for lay, _ in br} == {3.2}
    s = SliceSettings()
    for _, p in br:
        d = p.xyz[-1, :2] - p.xyz[0, :2]
        assert abs(d[1]) < 1e-6 * np.hypot(*d) + 1e-9          # straight across the gap (along X)
        assert p.length_mm > 6                                   # from one pillar to the other
        assert p.feed_mm_s.max() <= s.bridge_speed_mm_s + 1e-9
    # a long span gets support instead
    long = slice_mesh(bridge_mesh(24), SliceSettings(), MACHINE, name="long")
    assert paths_of(long, SUPPORT)
    # and with no bridges allowed, the short one too
    strict = slice_mesh(bridge_mesh(6), SliceSettings(bridge_max_span_mm=0), MACHINE, name="strict")
    assert paths_of(strict, SUPPORT) and not paths_of(strict, {Feature.BRIDGE_INFILL})


def test_a_diagonal_bridge_is_bridged_along_its_span():
    mesh = bridge_mesh(6)
    mesh.apply_transform(trimesh.transformations.rotation_matrix(np.radians(30), (0, 0, 1), (*C, 0)))
    part = slice_mesh(mesh, SliceSettings(), MACHINE, name="diag")
    assert not paths_of(part, SUPPORT)
    br = paths_of(part, {Feature.BRIDGE_INFILL})
    assert br
    for _, p in br:
        d = p.xyz[-1, :2] - p.xyz[0, :2]
        assert abs(np.degrees(np.arctan2(d[1], d[0])) % 180 - 30) < 1.0     # along the rotated X


def test_a_cantilever_is_not_a_bridge():
    mesh = trimesh.util.concatenate([block(3, 8, 0, 3, (C[0] - 3, C[1])), block(9, 8, 3, 4.2, (C[0], C[1]))])
    part = slice_mesh(mesh, SliceSettings(), MACHINE, name="shelf")
    assert paths_of(part, SUPPORT)
    assert not paths_of(part, {Feature.BRIDGE_INFILL})


def test_thin_wall_gets_gap_fill_inside_the_wall():
    thin = 0.3
    part = slice_mesh(block(thin, 20, 0, 2), SliceSettings(), MACHINE, name="wall")
    gf = paths_of(part, {Feature.GAP_FILL})
    assert {lay.index for lay, _ in gf} == set(range(10))
    for _, p in gf:
        assert np.abs(p.xyz[:, 0] - C[0]).max() <= thin / 2 + 1e-6
        assert p.length_mm > 15
        assert p.width_mm.max() <= 2 * 0.4 + 1e-9 and p.width_mm.min() > 0.2
    assert any("thinner" in w for w in part.warnings)
    # a wall of two perimeters' width needs none
    assert not paths_of(slice_mesh(block(2, 20, 0, 1), SliceSettings(), MACHINE, name="w"), {Feature.GAP_FILL})


def test_labels_are_prusaslicers_and_support_is_in_the_parts_label_block(capped):
    cube = slice_mesh(block(5, 5, 0, 3, (60, 60)), SliceSettings(), MACHINE, name="cube")
    wall = slice_mesh(block(0.3, 10, 0, 1, (60, 150)), SliceSettings(), MACHINE, name="wall")
    text = write_plate(Plate([capped, cube, wall]), MACHINE)
    assert ";TYPE:Support material\n" in text and ";TYPE:Support material interface\n" in text
    assert ";TYPE:Gap fill\n" in text
    open_obj = None
    seen = set()
    for line in text.splitlines():
        if line.startswith("; printing object "):
            open_obj = line[len("; printing object "):]
        elif line.startswith("; stop printing object"):
            open_obj = None
        elif line.startswith(";TYPE:Support material"):
            assert open_obj is not None and "mushroom" in open_obj
            seen.add(line)
    assert seen == {";TYPE:Support material", ";TYPE:Support material interface"}
    br = slice_mesh(bridge_mesh(6), SliceSettings(), MACHINE, name="bridge")
    assert ";TYPE:Bridge infill\n" in write_plate(Plate([br]), MACHINE)


@settings(max_examples=4, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(stem=st.floats(2.0, 5.0), cap=st.floats(8.0, 14.0), dx=st.floats(-2.0, 2.0), dy=st.floats(-2.0, 2.0),
       gap=st.sampled_from([0.3, 0.6, 1.0]))
def test_xy_gap_holds_for_any_mushroom(stem, cap, dx, dy, gap):
    s = SliceSettings(support_xy_gap_mm=gap)
    mesh = mushroom(stem, cap, 2.0, 0.8, dx, dy)
    part = slice_mesh(mesh, s, MACHINE, name="m")
    sup = paths_of(part, SUPPORT)
    assert sup
    body = shapely.box(C[0] - stem / 2, C[1] - stem / 2, C[0] + stem / 2, C[1] + stem / 2)
    top = shapely.box(C[0] + dx - cap / 2, C[1] + dy - cap / 2, C[0] + dx + cap / 2, C[1] + dy + cap / 2)
    w = s.extrusion_width_mm
    # the cap's overhang where narrower than twice the gap and a width (a ledge the gap would
    # leave on nothing): support may come closer to the stem under it
    over = top.difference(body)
    narrow = over.difference(over.buffer(-(gap + w), quad_segs=2).buffer(gap + w, quad_segs=2))
    for lay, p in sup:
        pts = shapely.points(p.xyz[:, :2])
        d = shapely.distance(body, pts)
        assert d.min() >= w / 2 - 1e-3                        # never on the stem
        close = d < gap + w / 2 - 1e-3
        assert (shapely.distance(narrow, pts[close]) <= w / 2 + s.layer_height_mm + 1e-3).all()
        if lay.index > 0:
            cover = grid_cover(top, s.support_spacing_mm, centre(mesh)).buffer(s.extrusion_width_mm / 2 + 1e-3, join_style="mitre")
            assert shapely.contains(cover, pts).all()


@settings(max_examples=5, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(thin=st.floats(0.25, 0.39), yaw=st.floats(0.0, 180.0))
def test_gap_fill_of_any_thin_wall_stays_in_the_wall(thin, yaw):
    wall = block(thin, 12, 0, 0.6)
    wall.apply_transform(trimesh.transformations.rotation_matrix(np.radians(yaw), (0, 0, 1), (*C, 0)))
    part = slice_mesh(wall, SliceSettings(), MACHINE, name="wall")
    section = shapely.Polygon(shapely.affinity.rotate(shapely.box(C[0] - thin / 2, C[1] - 6, C[0] + thin / 2,
                                                                  C[1] + 6), yaw, origin=C))
    for lay in part.layers:
        gf = [p for p in lay.paths() if p.feature is Feature.GAP_FILL]
        assert sum(p.length_mm for p in gf) > 10                 # along the wall
        for p in gf:
            assert shapely.distance(section, shapely.points(p.xyz[:, :2])).max() <= 1e-3
            assert (p.width_mm <= thin + 1e-3).all()             # no wider than the wall


def _support_points(part, index=None):
    return np.vstack([p.xyz[:, :2] for lay, p in paths_of(part, SUPPORT) if index is None or lay.index == index])


def test_support_fills_whole_grid_cells_beyond_the_overhang():
    # the grid runs through the part's centre: a 14 mm cap (edges 7 mm from it) is off the 2 mm
    # grid by a millimetre, so its support is stretched to the cells it touches, out past the
    # cap's outline (PrusaSlicer's grid-style support), and the footprint grows with it
    s = SliceSettings(support_base_expansion_mm=0.0)
    part = slice_mesh(mushroom(), s, MACHINE, name="m")
    pts = _support_points(part, 10)
    assert pts[:, 0].max() > C[0] + 7 + 0.5 and pts[:, 1].max() > C[1] + 7 + 0.5
    assert part.footprint().buffer(1e-4).contains(shapely.MultiPoint(_support_points(part)))
    snug = slice_mesh(mushroom(cap=16.0), s, MACHINE, name="m")        # on the grid: nothing sticks out
    assert _support_points(snug, 10)[:, 0].max() <= C[0] + 8 + s.extrusion_width_mm / 2 + 1e-6


@settings(max_examples=4, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(dx=st.floats(-3.0, 3.0), dy=st.floats(-3.0, 3.0))
def test_the_support_moves_with_the_part(dx, dy):
    # the grid is the part's own (through its centre): wherever the layout puts the part, its
    # support is the same, moved with it (a grid fixed on the plate would stretch it differently)
    s = SliceSettings()
    mesh = mushroom(3.0, 8.0, 1.6, 0.6)
    here = slice_mesh(mesh, s, MACHINE, name="m")
    moved = mesh.copy()
    moved.apply_translation((dx, dy, 0.0))
    there = slice_mesh(moved, s, MACHINE, name="m")
    body = 0
    for la, lb in zip(here.layers, there.layers):
        for f in SUPPORT:
            pa = [p for p in la.paths() if p.feature is f]
            pb = [p for p in lb.paths() if p.feature is f]
            assert bool(pa) == bool(pb)
            if not pa:
                continue
            ga = shapely.affinity.translate(shapely.MultiLineString([p.xyz[:, :2] for p in pa]), dx, dy)
            gb = shapely.MultiLineString([p.xyz[:, :2] for p in pb])
            d = shapely.hausdorff_distance(ga, gb, densify=0.1)
            if f is Feature.SUPPORT and la.index > 0:
                body += 1                      # the sparse body: the same lines, moved
                assert d < 1e-4 and ga.length == pytest.approx(gb.length, rel=1e-6)
            else:
                # the flange and the interface are dense: a line more or less where the
                # region's rounded edge falls on one, within the line spacing
                assert d < s.spacing_mm / 0.9 + 1e-3 and ga.length == pytest.approx(gb.length, rel=0.005)
    assert body >= 3


def test_the_first_support_layer_is_a_flange_on_the_bed():
    flat = slice_mesh(mushroom(), SliceSettings(support_base_expansion_mm=0.0), MACHINE, name="m")
    flange = slice_mesh(mushroom(), SliceSettings(support_base_expansion_mm=3.0), MACHINE, name="m")
    assert _support_points(flange, 0)[:, 0].max() == pytest.approx(_support_points(flat, 0)[:, 0].max() + 3.0, abs=0.2)
    assert _support_points(flange, 1)[:, 0].max() == pytest.approx(_support_points(flat, 1)[:, 0].max())
    stem = shapely.box(C[0] - 2, C[1] - 2, C[0] + 2, C[1] + 2)
    s = SliceSettings()
    assert shapely.distance(stem, shapely.points(_support_points(flange, 0))).min() >= \
        s.support_xy_gap_mm + s.extrusion_width_mm / 2 - 1e-6


def test_the_support_body_has_a_sheath(capped):
    lay = capped.layers[8]
    body = [p for p in lay.paths() if p.feature is Feature.SUPPORT]
    closed = [p for p in body if np.allclose(p.xyz[0], p.xyz[-1]) and len(p.xyz) >= 4]
    assert closed
    ring = max((shapely.Polygon(p.xyz[:, :2]) for p in closed), key=lambda g: g.area)
    lines = [p for p in body if not any(p is c for c in closed)]
    assert lines and all(ring.buffer(1e-3).contains(shapely.LineString(p.xyz[:, :2])) for p in lines)
    # no line doubles the sheath (one on a cell's edge would run half a width from it)
    w = SliceSettings().extrusion_width_mm
    inside = shapely.MultiLineString([p.xyz[:, :2] for p in lines])
    assert shapely.distance(ring.exterior, inside) > 0.5 * w + 1e-3


def test_a_slope_just_past_the_threshold_gets_no_interface():
    # an upside-down cone at 48 deg from the vertical: each layer overhangs the one below by
    # 0.22 mm, under 0.6 widths: sparse support, no dense interface (as PrusaSlicer)
    import math

    h = 5.0
    cone = trimesh.creation.cone(radius=h * math.tan(math.radians(48)), height=h, sections=96)
    cone.apply_transform(trimesh.transformations.rotation_matrix(math.pi, (1, 0, 0)))
    cone.apply_translation((C[0], C[1], h))
    cone = cone.slice_plane((0, 0, 0.6), (0, 0, 1), cap=True)
    cone.apply_translation((0, 0, -0.6))
    part = slice_mesh(cone, SliceSettings(), MACHINE, name="c")
    feats = {p.feature for lay, p in paths_of(part, SUPPORT)}
    assert Feature.SUPPORT in feats and Feature.SUPPORT_INTERFACE not in feats
    steep = slice_mesh(mushroom(), SliceSettings(), MACHINE, name="m")
    assert Feature.SUPPORT_INTERFACE in {p.feature for lay, p in paths_of(steep, SUPPORT)}


def test_perimeters_over_air_are_overhang_perimeters_with_their_height_written():
    # a ledge sticking out 1.5 mm from a block: the ledge's first layer's outer perimeter runs
    # over nothing there (PrusaSlicer's overhang perimeter: a round thread at bridge flow)
    from hybridfab.gcode.parser import parse_gcode

    s = SliceSettings(support="none")
    m = trimesh.util.concatenate([block(8, 8, 0, 3), block(11, 8, 3, 3.6, (C[0] + 1.5, C[1]))])
    part = slice_mesh(m, s, MACHINE, name="ledge", cooling=False)
    over = [(lay, p) for lay, p in paths_of(part, {Feature.OVERHANG_PERIMETER})]
    assert over and {round(lay.z_mm, 2) for lay, _ in over} == {3.2}
    w = s.extrusion_width_mm
    for _, p in over:
        assert p.xyz[:, 0].min() >= C[0] + 4 + MACHINE.extrusion.nozzle_diameter_mm / 2 - 1e-6   # over air only
        assert np.all(p.height_mm == pytest.approx(w)) and np.allclose(p.feed_mm_s, s.bridge_speed_mm_s)
    # a round thread: pi (w/2)^2 per mm
    p = over[0][1]
    length = float(np.hypot(*np.diff(p.xyz[:, :2], axis=0).T).sum())
    area = np.pi * (w / 2) ** 2 * s.bridge_flow_ratio
    assert p.extruded_mm == pytest.approx(length * area / (np.pi * (MACHINE.extrusion.filament_diameter_mm / 2) ** 2),
                                          rel=1e-3)
    lay = over[0][0]
    plain = [q for q in lay.paths() if q.feature is Feature.EXTERNAL_PERIMETER]
    assert plain                                      # the rest of the loop is a normal perimeter
    text = write_plate(Plate([part]), MACHINE)
    assert ";TYPE:Overhang perimeter\n;HEIGHT:0.4\n" in text.replace(";WIDTH:0.4\n", "")
    parsed = parse_gcode(text)
    feats = parsed.features()
    rows = [i for i in range(len(parsed.moves.line)) if feats[i] is Feature.OVERHANG_PERIMETER and parsed.moves.de[i] > 0]
    assert rows and np.allclose(parsed.moves.height_mm[rows], w)
    after = [i for i in range(rows[-1] + 1, len(parsed.moves.line))
             if parsed.moves.de[i] > 0 and abs(parsed.moves.end[i][2] - 3.2) < 1e-6]
    assert after and np.allclose(parsed.moves.height_mm[after], 0.2)   # the layer's height again


def test_runs_cut_a_ring_where_it_leaves_the_region():
    from hybridfab.additive.slicing.slicer import _runs

    ring = np.array([[0, 0], [10, 0], [10, 10], [0, 10], [0, 0]], float)
    region = shapely.box(-1, -1, 6, 11)                 # the ring's right part is outside
    runs = _runs(ring, region, 0.4)
    assert [o for _, o in runs] == [False, True, False]
    out = runs[1][0]
    assert out[0] == pytest.approx([6, 0]) and out[-1] == pytest.approx([6, 10])
    assert np.vstack([r[0] for r in runs])[0] == pytest.approx([0, 0])
    total = sum(float(np.hypot(*np.diff(r, axis=0).T).sum()) for r, _ in runs)
    assert total == pytest.approx(40.0)
    corner = shapely.box(-1, -1, 11, 11).difference(shapely.box(9.9, -1, 11, 0.1))
    assert [o for _, o in _runs(ring, corner, 0.4)] == [False]     # 0.2 mm out at a corner: too short


def test_the_footprint_holds_the_support_it_will_get():
    from hybridfab.additive.slicing.support import support_reach_points

    s = SliceSettings()
    m = mushroom()
    pts = support_reach_points(m.vertices, m.faces, s)
    part = slice_mesh(m, s, MACHINE, name="m")
    grown = shapely.MultiPoint(np.vstack([m.vertices[:, :2], pts])).convex_hull
    assert grown.buffer(1e-3).contains(shapely.MultiPoint(_support_points(part)))
    assert not shapely.MultiPoint(m.vertices[:, :2]).convex_hull.buffer(0.5).contains(
        shapely.MultiPoint(_support_points(part)))                         # the flange reaches out
    # no overhang (a plain block) or no support: nothing to hold
    assert len(support_reach_points(block(6, 6, 0, 4).vertices, block(6, 6, 0, 4).faces, s)) == 0
    assert len(support_reach_points(m.vertices, m.faces, SliceSettings(support="none"))) == 0


def test_prusaslicers_support_settings_are_kept():
    # PrusaSlicer's defaults through our names: 3 interface layers, lines 2.5 mm apart (pitch 2.857),
    # XY gap 0.2 mm: the top three support layers are interface, the body's lines are one pitch
    # apart on the grid through the part's centre, and every bead keeps the gap from the stem
    s = SliceSettings(support_interface_layers=3, support_spacing_mm=2.5 + SliceSettings().spacing_mm,
                      support_xy_gap_mm=0.2, support_base_expansion_mm=0.0)
    mesh = mushroom(3.0, 10.0, 2.4, 0.8)
    part = slice_mesh(mesh, s, MACHINE, name="m")
    sup = paths_of(part, SUPPORT)
    by_z: dict = {}
    for lay, p in sup:
        by_z.setdefault(lay.index, set()).add(p.feature)
    top = sorted(by_z)[-3:]
    assert all(by_z[i] == {Feature.SUPPORT_INTERFACE} for i in top)
    assert Feature.SUPPORT in by_z[top[0] - 1]
    stem = shapely.box(C[0] - 1.5, C[1] - 1.5, C[0] + 1.5, C[1] + 1.5)
    for _, p in sup:
        assert shapely.distance(stem, shapely.points(p.xyz[:, :2])).min() >= 0.2 + s.extrusion_width_mm / 2 - 1e-6
    # the body's lines along X (not the sheath): at y = centre + k pitch
    lines = [p for lay, p in sup if p.feature is Feature.SUPPORT and 0 < lay.index < top[0]
             and len(p.xyz) == 2 and abs(p.xyz[0, 1] - p.xyz[1, 1]) < 1e-9]
    assert lines
    k = (np.array([p.xyz[0, 1] for p in lines]) - centre(mesh)[1]) / s.support_spacing_mm
    assert np.abs(k - np.round(k)).max() < 1e-6


def test_the_sheath_leaves_out_the_edge_shared_with_the_interface():
    # one layer's body next to its interface: no sheath or connector runs along the shared
    # edge (it would rest between the lines of the body below), the rest of the outline is sheathed
    from hybridfab.additive.slicing.support import support_lines

    s = SliceSettings()
    body, iface = shapely.box(100, 100, 110, 108), shapely.box(110, 100, 114, 108)
    out = support_lines(shapely.MultiPolygon([body]), shapely.MultiPolygon([iface]), s, origin=(100.0, 100.0))
    feats = {f for _, f in out}
    assert feats == {Feature.SUPPORT, Feature.SUPPORT_INTERFACE}
    edge = shapely.LineString([(110, 100.3), (110, 107.7)])
    far = shapely.LineString([(100, 100.3), (100, 107.7)])
    body_lines = shapely.MultiLineString([xy for xy, f in out if f is Feature.SUPPORT])
    assert body_lines.intersection(edge.buffer(0.05)).length < 0.2        # crossed at most
    assert body_lines.intersection(far.buffer(0.05)).length > 7.0         # sheathed along
    # the interface's lines still fill the interface up to the edge
    iface_lines = shapely.MultiLineString([xy for xy, f in out if f is Feature.SUPPORT_INTERFACE])
    assert iface_lines.length > 0.8 * iface.area / s.spacing_mm
    # without an interface the whole outline is a closed loop
    alone = support_lines(shapely.MultiPolygon([body]), shapely.MultiPolygon(), s, origin=(100.0, 100.0))
    rings = [xy for xy, f in alone if np.allclose(xy[0], xy[-1]) and len(xy) >= 4]
    assert rings and shapely.Polygon(rings[0]).area == pytest.approx(80.0, abs=1e-6)


@pytest.mark.parametrize("slope, supported", [(45.0, True), (42.0, False)])
def test_the_threshold_is_inclusive_as_prusaslicers(slope, supported):
    # an upside-down cone at the threshold itself gets support (PrusaSlicer's threshold is
    # inclusive by a degree), one 3 degrees steeper does not
    import math

    h = 3.0
    cone = trimesh.creation.cone(radius=h * math.tan(math.radians(slope)), height=h, sections=96)
    cone.apply_transform(trimesh.transformations.rotation_matrix(math.pi, (1, 0, 0)))
    cone.apply_translation((C[0], C[1], h))
    cone = cone.slice_plane((0, 0, 0.6), (0, 0, 1), cap=True)
    cone.apply_translation((0, 0, -0.6))
    part = slice_mesh(cone, SliceSettings(), MACHINE, name="c")
    assert bool(paths_of(part, SUPPORT)) == supported


def test_the_overhang_check_flags_a_cap_without_support_and_passes_it_with(capped):
    # the cap's underside sticks out 5 mm on every side of the stem: over 10 mm across, more
    # than the longest bridge, and its outline turns at the corners; without support the check
    # finds it, with support nothing rests on air
    from hybridfab.gcode.overhang import check_overhangs
    from hybridfab.gcode.parser import parse_gcode

    bare = slice_mesh(mushroom(), SliceSettings(support="none"), MACHINE, name="bare")
    r = check_overhangs(parse_gcode(write_plate(Plate([bare]), MACHINE)))
    assert r.unsupported_mm > 100, r.summary()
    held = check_overhangs(parse_gcode(write_plate(Plate([capped]), MACHINE)))
    assert held.unsupported_mm == 0, held.summary()


def test_an_overhang_within_the_z_gap_of_the_bed_rests_on_a_support_floor():
    # a 4 mm foot one layer tall under a 10 mm plate: the plate's first layer overhangs the foot
    # with no room for a column under the Z gap; the first layer is support there
    from hybridfab.gcode.overhang import check_overhangs
    from hybridfab.gcode.parser import parse_gcode

    s = SliceSettings()
    m = trimesh.util.concatenate([block(4, 4, 0, 0.2), block(10, 10, 0.2, 1.2)])
    part = slice_mesh(m, s, MACHINE, name="plate")
    floor = [p for p in part.layers[0].paths() if p.feature is Feature.SUPPORT]
    assert floor and not paths_of(part, {Feature.SUPPORT_INTERFACE})
    pts = np.vstack([p.xyz[:, :2] for p in floor])
    d = shapely.distance(shapely.box(C[0] - 2, C[1] - 2, C[0] + 2, C[1] + 2), shapely.points(pts))
    assert d.min() >= s.extrusion_width_mm / 2 + 0.05 - 1e-6           # clear of the foot
    assert np.abs(pts - C).max() <= 5 + 1e-6                             # under the plate only
    r = check_overhangs(parse_gcode(write_plate(Plate([part]), MACHINE)))
    assert r.unsupported_mm == 0, r.summary()
    bare = slice_mesh(m, SliceSettings(support="none"), MACHINE, name="bare")
    assert check_overhangs(parse_gcode(write_plate(Plate([bare]), MACHINE))).unsupported_mm > 50

"""Internal bridges: the first solid layer over sparse infill is printed as a bridge, straight
across the sparse lines below and anchored at both ends."""

import numpy as np
import pytest
import shapely
import shapely.affinity
import trimesh
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hybridfab.additive.slicing import slice_mesh
from hybridfab.config.slicing import SliceSettings
from hybridfab.gcode.overhang import check_overhangs
from hybridfab.gcode.parser import parse_gcode
from hybridfab.gcode.writer import write_plate
from hybridfab.machine import load_machine
from hybridfab.toolpath import Plate
from hybridfab.toolpath.features import Feature

MACHINE = load_machine("desktop")
C = (125.0, 105.0)


def block(x, y, z0, z1):
    m = trimesh.creation.box((x, y, z1 - z0))
    m.apply_translation((C[0], C[1], (z0 + z1) / 2))
    return m


def stepped():
    """Three stacked blocks, each narrower: a ring-shaped top surface (ledge) at every step."""
    return trimesh.util.concatenate([block(20, 20, 0, 4), block(15, 15, 4, 8), block(10, 10, 8, 10)])


@pytest.fixture(scope="module")
def box():
    return slice_mesh(block(20, 20, 0, 6), SliceSettings(), MACHINE, name="box")


def _segments(lay, feature):
    out = []
    for p in lay.paths():
        if p.feature == feature:
            xy = p.xyz[:, :2]
            out.extend(zip(xy[:-1], xy[1:]))
    return out


def test_first_solid_layer_over_sparse_is_a_bridge(box):
    s = SliceSettings()
    n = len(box.layers)
    layers = [i for i, lay in enumerate(box.layers) if any(p.feature == Feature.BRIDGE_INFILL for p in lay.paths())]
    assert layers == [n - s.top_layers]             # under the top layers, over the sparse infill
    lay, below = box.layers[layers[0]], box.layers[layers[0] - 1]
    assert not any(p.feature == Feature.SOLID_INFILL for p in lay.paths())
    bridge = [p for p in lay.paths() if p.feature == Feature.BRIDGE_INFILL]
    assert max(p.feed_mm_s.max() for p in bridge) <= s.bridge_speed_mm_s + 1e-9
    # bridge flow: a round thread of the extrusion width per mm of line
    p = max(bridge, key=lambda p: p.length_mm)
    w = s.extrusion_width_mm
    per_mm = p.e_mm.sum() / p.length_mm * np.pi * (MACHINE.extrusion.filament_diameter_mm / 2) ** 2
    assert per_mm == pytest.approx(s.extrusion_multiplier * s.bridge_flow_ratio * np.pi * (w / 2) ** 2, rel=0.05)
    # one direction, across the sparse lines of the layer below
    long = [(a, b) for a, b in _segments(lay, Feature.BRIDGE_INFILL) if np.hypot(*(b - a)) > 3]
    sparse = [(a, b) for a, b in _segments(below, Feature.SPARSE_INFILL) if np.hypot(*(b - a)) > 6]
    assert long and sparse
    u = np.array([(b - a) / np.hypot(*(b - a)) for a, b in long])
    v = np.array([(b - a) / np.hypot(*(b - a)) for a, b in sparse])
    assert np.all(np.abs(u @ u[0]) > 0.999)
    assert np.all(np.abs(u @ v.T) < 0.05)                # perpendicular to every sparse line below


def test_bridge_ends_are_anchored_and_the_check_finds_nothing(box):
    text = write_plate(Plate([box]), MACHINE)
    assert ";TYPE:Bridge infill" in text
    r = check_overhangs(parse_gcode(text))
    assert r.unsupported_mm < 1.0, r.by_feature
    assert r.excused_bridge_mm > 50                      # the bridge does span the sparse gaps
    # the same lines as plain solid infill span the same gaps between the sparse lines: short
    # straight anchored stretches, excused as bridges too; not once the longest span is 0
    plain = check_overhangs(parse_gcode(text.replace(";TYPE:Bridge infill", ";TYPE:Solid infill")))
    assert plain.excused_by_feature.get("Solid infill", 0) > 50
    strict = check_overhangs(parse_gcode(text.replace(";TYPE:Bridge infill", ";TYPE:Solid infill")),
                             bridge_span_mm=0.0)
    assert strict.by_feature.get("Solid infill", 0) > 50


def test_stepped_tower_has_no_unsupported_solid_or_bridge_infill():
    part = slice_mesh(stepped(), SliceSettings(), MACHINE, name="stepped")
    r = check_overhangs(parse_gcode(write_plate(Plate([part]), MACHINE)))
    assert r.by_feature.get("Solid infill", 0) == 0, r.by_feature
    assert r.by_feature.get("Bridge infill", 0) < 1.0, r.by_feature
    assert r.unsupported_mm < 5.0, r.by_feature
    # the ledges' rings were bridged where they lie over the sparse infill
    assert r.excused_bridge_mm > 0


@settings(max_examples=6, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(outer=st.floats(12, 22), inner=st.floats(5, 10), dx=st.floats(-2, 2), dy=st.floats(-2, 2),
       yaw=st.floats(0, 90))
def test_internal_bridges_stay_in_the_part_and_are_anchored(outer, inner, dx, dy, yaw):
    base = block(outer, outer, 0, 2.4)
    top = trimesh.creation.box((inner, inner, 1.2))
    top.apply_translation((C[0] + dx, C[1] + dy, 3.0))
    mesh = trimesh.util.concatenate([base, top])
    mesh.apply_transform(trimesh.transformations.rotation_matrix(np.radians(yaw), (0, 0, 1), (*C, 0)))
    s = SliceSettings()
    part = slice_mesh(mesh, s, MACHINE, name="ledge")
    w = s.extrusion_width_mm
    seen = 0
    for lay in part.layers:
        pts = np.array([xy for p in lay.paths() if p.feature == Feature.BRIDGE_INFILL for xy in p.xyz[:, :2]])
        if not len(pts):
            continue
        seen += 1
        zmid = lay.z_mm - lay.height_mm / 2
        poly = (shapely.box(C[0] - outer / 2, C[1] - outer / 2, C[0] + outer / 2, C[1] + outer / 2) if zmid < 2.4
                else shapely.box(C[0] + dx - inner / 2, C[1] + dy - inner / 2, C[0] + dx + inner / 2, C[1] + dy + inner / 2))
        poly = shapely.affinity.rotate(poly, yaw, origin=C)
        # inside the inner perimeter's outer edge
        assert np.all(shapely.contains_xy(poly.buffer(-1.5 * w + 1e-3), pts[:, 0], pts[:, 1]))
    assert seen                       # the base's first solid layer under the ledge at least
    r = check_overhangs(parse_gcode(write_plate(Plate([part]), MACHINE)))
    assert r.by_feature.get("Bridge infill", 0) < 1.0, r.by_feature


def test_link_lines_keeps_connectors_out_of_avoid():
    from hybridfab.additive.slicing.fill import link_lines

    segs = [np.array([[0.0, 0.0], [10.0, 0.0]]), np.array([[10.0, 1.0], [0.0, 1.0]])]
    region = shapely.box(-0.1, -0.1, 10.1, 1.1)
    assert len(link_lines(segs, region, 2.0)) == 1                       # joined at x = 10
    avoid = shapely.box(9.5, 0.2, 11, 0.8)
    assert len(link_lines(segs, region, 2.0, avoid=avoid)) == 2          # the connector would cross it
    assert len(link_lines(segs, region, 2.0, avoid=shapely.box(-5, 5, -4, 6))) == 1

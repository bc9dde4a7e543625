"""Internal bridges: the first solid layer over sparse infill is printed as a bridge, straight
across the sparse lines below and anchored at both ends."""

import numpy as np
import pytest
import trimesh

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
    # the same lines as plain solid infill would rest on nothing between the sparse lines
    plain = check_overhangs(parse_gcode(text.replace(";TYPE:Bridge infill", ";TYPE:Solid infill")))
    assert plain.by_feature.get("Solid infill", 0) > 50


def test_stepped_tower_has_no_unsupported_solid_or_bridge_infill():
    part = slice_mesh(stepped(), SliceSettings(), MACHINE, name="stepped")
    r = check_overhangs(parse_gcode(write_plate(Plate([part]), MACHINE)))
    assert r.by_feature.get("Solid infill", 0) == 0, r.by_feature
    assert r.by_feature.get("Bridge infill", 0) < 1.0, r.by_feature
    assert r.unsupported_mm < 5.0, r.by_feature
    # the ledges' rings were bridged where they lie over the sparse infill
    assert r.excused_bridge_mm > 0

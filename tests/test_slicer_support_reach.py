"""Support that the overhangs rest on: lines cut to what the layer below holds, support round
holes closing in over a bridge, support close to the wall under a ledge narrower than the XY gap."""

import math

import numpy as np
import pytest
import shapely
import trimesh
from hypothesis import given, settings
from hypothesis import strategies as st

from hybridfab.additive.slicing import slice_mesh
from hybridfab.additive.slicing.support import held_lines
from hybridfab.config.slicing import SliceSettings
from hybridfab.gcode.overhang import check_overhangs
from hybridfab.gcode.parser import parse_gcode
from hybridfab.gcode.writer import write_plate
from hybridfab.machine import load_machine
from hybridfab.toolpath import Plate
from hybridfab.toolpath.features import Feature

MACHINE = load_machine("desktop")
SUPPORT = {Feature.SUPPORT, Feature.SUPPORT_INTERFACE}
C = (125.0, 105.0)


def box(x0, y0, z0, x1, y1, z1):
    m = trimesh.creation.box((x1 - x0, y1 - y0, z1 - z0))
    m.apply_translation(((x0 + x1) / 2, (y0 + y1) / 2, (z0 + z1) / 2))
    return m


def over_air(part):
    parsed = parse_gcode(write_plate(Plate([part]), MACHINE))
    return check_overhangs(parsed, filament_mm=MACHINE.extrusion.filament_diameter_mm,
                           nozzle_mm=MACHINE.extrusion.nozzle_diameter_mm)


def dense(xy, step=0.02):
    line = shapely.LineString(xy)
    return np.asarray(shapely.segmentize(line, step).coords)[:, :2]


def test_a_corner_past_the_layer_below_is_cut_and_a_bridge_kept():
    below = np.array([[[0.0, 0.0], [10.0, 0.0]], [[0.0, 2.0], [4.0, 2.0]], [[6.0, 2.0], [10.0, 2.0]]])
    reach = 0.4
    # a sheath loop whose corner at x = 12 lies 2 mm past the lines below
    loop = np.array([[0.0, 0.0], [12.0, 0.0], [12.0, 2.0], [0.0, 2.0], [0.0, 0.0]])
    out = held_lines([(loop, Feature.SUPPORT)], below, reach, 10.0, 0.4)
    pts = np.vstack([xy for xy, _ in out])
    assert pts[:, 0].max() <= 10.0 + reach + 1e-6            # the corner is gone
    # the stretch along y = 2 over the 2 mm gap between the lines below stays: a straight bridge
    line = [shapely.LineString(xy) for xy, _ in out]
    assert any(g.distance(shapely.Point(3, 2)) < 1e-6 and g.distance(shapely.Point(7, 2)) < 1e-6 for g in line)
    assert all(f is Feature.SUPPORT for _, f in out)
    # nothing below: nothing held
    assert held_lines([(loop, Feature.SUPPORT)], np.zeros((0, 2, 2)), reach, 10.0, 0.4) == []


def test_a_bent_line_over_air_is_cut_even_when_held_at_both_ends():
    below = np.array([[[0.0, 0.0], [0.0, 4.0]], [[6.0, 0.0], [6.0, 4.0]]])
    vee = np.array([[0.0, 1.0], [3.0, 3.0], [6.0, 1.0]])      # a V over the 6 mm gap
    out = held_lines([(vee, Feature.SUPPORT_INTERFACE)], below, 0.4, 10.0, 0.1)
    assert all(np.hypot(*(xy - [3.0, 3.0]).T).min() > 1.0 for xy, _ in out)


@settings(max_examples=40, deadline=None)
@given(st.lists(st.tuples(st.floats(0, 10), st.floats(0, 10)), min_size=2, max_size=6),
       st.lists(st.tuples(st.floats(0, 10), st.floats(0, 10), st.floats(0, 10), st.floats(0, 10)),
                min_size=1, max_size=5))
def test_every_kept_point_is_held_or_on_a_straight_bridge(line, segs):
    """Each point of what is kept lies within reach of the lines below, or on a straight run
    between two held points at most the longest span long."""
    xy = np.array(line, float)
    if np.hypot(*np.diff(xy, axis=0).T).min() < 1e-3:
        return
    below = np.array(segs, float).reshape(-1, 2, 2)
    reach, span = 0.5, 3.0
    tree = shapely.STRtree(shapely.linestrings(below))
    for piece, _ in held_lines([(xy, Feature.SUPPORT)], below, reach, span, 0.0):
        p = dense(piece)
        held = np.zeros(len(p), bool)
        held[np.unique(tree.query(shapely.points(p), predicate="dwithin", distance=reach + 1e-6)[0])] = True
        assert held[0] and held[-1]                           # no free end over air
        flag = np.r_[False, ~held, False].astype(np.int8)
        for a, b in zip(np.flatnonzero(np.diff(flag) == 1), np.flatnonzero(np.diff(flag) == -1)):
            run = p[a - 1:b + 1]
            step = np.diff(run, axis=0)
            assert np.hypot(*step.T).sum() <= span + 0.05
            ang = np.unwrap(np.arctan2(step[:, 1], step[:, 0]))
            assert np.degrees(np.abs(np.diff(ang)).sum()) <= 10.0 + 1.0


@pytest.fixture(scope="module")
def pocket():
    """A 20 mm plate whose underside has a 10 x 5 mm pocket 1 mm deep, a 0.8 mm hole on from it
    off the pocket's centre: the layer over the pocket bridges it, round the hole."""
    x0, y0 = C[0] - 10, C[1] - 10
    hx, hy = x0 + 9.0, y0 + 9.0                               # the hole, 1.5 mm from the pocket's wall
    plate = shapely.box(x0, y0, x0 + 20, y0 + 20)
    ring = trimesh.creation.extrude_polygon(plate.difference(shapely.box(x0 + 5, y0 + 7.5, x0 + 15, y0 + 12.5)), 1.0)
    top = trimesh.creation.extrude_polygon(plate.difference(shapely.box(hx, hy, hx + 0.8, hy + 0.8)), 1.0)
    top.apply_translation((0, 0, 1.0))
    mesh = trimesh.util.concatenate([ring, top])
    return slice_mesh(mesh, SliceSettings(), MACHINE, name="pocket"), (hx, hy)


def test_a_hole_closing_in_over_a_bridge_has_support_round_it(pocket):
    part, (hx, hy) = pocket
    hole = shapely.box(hx, hy, hx + 0.8, hy + 0.8)
    sup = [p for lay in part.layers if lay.z_mm < 1.0 for p in lay.paths() if p.feature in SUPPORT]
    near = [p for p in sup if shapely.distance(hole, shapely.points(p.xyz[:, :2])).min() < 1.0]
    assert near                                              # support in the pocket, by the hole
    r = over_air(part)
    assert r.unsupported_mm == 0.0, r.by_feature


@pytest.fixture(scope="module")
def ledge():
    """A 2 mm web along Y whose top widens by 0.7 mm on each side (70 deg from vertical), on
    a plate: the step is narrower than the XY gap and a width."""
    x0 = C[0] - 1
    mesh = trimesh.util.concatenate([box(x0 - 6, C[1] - 6, 0, x0 + 8, C[1] + 6, 1.0),
                                     box(x0, C[1] - 6, 1.0, x0 + 2, C[1] + 6, 3.0),
                                     box(x0 - 0.7, C[1] - 6, 3.0, x0 + 2.7, C[1] + 6, 4.0)])
    return slice_mesh(mesh, SliceSettings(), MACHINE, name="ledge"), x0


def test_support_comes_close_to_the_wall_under_a_narrow_ledge(ledge):
    part, x0 = ledge
    s = SliceSettings()
    web = shapely.box(x0, C[1] - 6, x0 + 2, C[1] + 6)
    sup = [p for lay in part.layers if 2.0 < lay.z_mm < 3.0 for p in lay.paths() if p.feature in SUPPORT]
    d = min(shapely.distance(web, shapely.points(p.xyz[:, :2])).min() for p in sup)
    # within a bead's reach of the ledge's perimeter (0.7 mm out), closer than the XY gap
    assert d < s.support_xy_gap_mm + s.extrusion_width_mm / 2
    assert d >= 0.1 + s.extrusion_width_mm / 2 - 1e-3
    r = over_air(part)
    assert r.unsupported_mm == 0.0, r.by_feature
    assert math.isfinite(r.extruded_path_mm)

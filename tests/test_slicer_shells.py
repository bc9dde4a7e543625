"""Solid shells on slopes and ledges, and where internal bridges go (the rules PrusaSlicer 2.5
follows: the top/bottom margin grows only a layer's own top and bottom surfaces, narrow shell
bands grow three widths into the infill, internal bridges only over sparse infill through the
bridge thread's height and only where at least six widths wide)."""

import numpy as np
import pytest
import trimesh

from hybridfab.additive.slicing import slice_mesh
from hybridfab.config.slicing import SliceSettings
from hybridfab.machine import load_machine
from hybridfab.toolpath.features import Feature

MACHINE = load_machine("desktop")
C = (125.0, 105.0)
S = SliceSettings(perimeters=2, top_layers=3, bottom_layers=3, infill_density=0.17)
SOLID = {Feature.SOLID_INFILL, Feature.TOP, Feature.BOTTOM, Feature.BRIDGE_INFILL}


def points(layer, feats):
    pts = [p.xyz[:, :2] for p in layer.paths() if p.feature in feats]
    return np.vstack(pts) if pts else np.zeros((0, 2))


@pytest.fixture(scope="module")
def cone():
    """A gentle cone (radius 15, height 6 mm: 22 deg from the horizontal): its outline steps
    0.5 mm in per 0.2 mm layer, less than the perimeters are wide."""
    m = trimesh.creation.cone(radius=15.0, height=6.0, sections=96)
    m.apply_translation((C[0], C[1], 0.0))
    return m, slice_mesh(m, S, MACHINE, name="cone")


def _radius(layer):
    return 15.0 * (1 - (layer.z_mm - layer.height_mm / 2) / 6.0)


def test_slope_shell_is_a_band_not_grown_by_the_margin(cone):
    _, part = cone
    d = 0.2 * 15.0 / 6.0                  # outline step per layer
    w = S.extrusion_width_mm
    for i in range(6, 13):                # above the bottom layers, below the small solid top
        lay = part.layers[i]
        r = _radius(lay)
        pts = points(lay, SOLID)
        assert len(pts), i                # the slope needs a shell
        depth = r - np.hypot(*(pts - C).T)
        # three layers' steps plus the three widths a narrow band grows, and the line ends over
        # the sparse infill below carried on to the next sparse line (at most one sparse gap),
        # not the 3 mm margin (that and the carried ends: past 6 mm)
        gap = S.spacing_mm / S.infill_density
        assert depth.max() <= S.top_layers * d + 3 * w + S.spacing_mm + 0.1 + gap, (i, depth.max())
        assert len(points(lay, {Feature.SPARSE_INFILL})), i       # sparse inside the band


def test_no_internal_bridge_on_a_gentle_slope(cone):
    """The inner edge of each slope band lies over sparse infill only in a strip one or two
    steps wide: too narrow to bridge, plain solid fill (higher up the sparse middle is small
    enough to be solid, and the first layer over it a bridge)."""
    _, part = cone
    for i in range(4, 13):
        assert not len(points(part.layers[i], {Feature.BRIDGE_INFILL})), i


def block(x, y, z0, z1):
    m = trimesh.creation.box((x, y, z1 - z0))
    m.apply_translation((C[0], C[1], (z0 + z1) / 2))
    return m


@pytest.fixture(scope="module")
def ledge():
    """A 30 x 30 block 4 mm tall and a 20 x 20 block on it: a ledge 5 mm wide at z = 4."""
    m = trimesh.util.concatenate([block(30, 30, 0, 4), block(20, 20, 4, 8)])
    return slice_mesh(m, S, MACHINE, name="ledge")


def cheb(pts):
    return np.abs(pts - C).max(axis=1)


def test_ledge_solid_grows_the_margin_under_the_upper_block(ledge):
    # the layers under the ledge: solid under the ring and on into the infill under the upper
    # block by the margin (PrusaSlicer's external_infill_margin), sparse in the middle
    m = S.external_infill_margin_mm
    for i in (18, 19):                    # (17: a bridge, its ends carried on to sparse lines)
        lay = ledge.layers[i]
        inner = cheb(points(lay, SOLID)).min()
        assert 10.0 - m - 0.6 < inner < 10.0 - m + 0.6, (i, inner)
        assert cheb(points(lay, {Feature.SPARSE_INFILL})).max() < 10.0 - m + 0.6, i


def test_internal_bridges_over_sparse_infill(ledge):
    """The first solid layer over the sparse infill is a bridge: under the ledge and under the
    upper block's top; the layers over solid fill are not."""
    n = len(ledge.layers)
    bridged = [i for i in range(n) if len(points(ledge.layers[i], {Feature.BRIDGE_INFILL}))]
    assert bridged == [17, n - S.top_layers]


def test_internal_bridge_needs_sparse_infill_two_layers_deep():
    """30 x 30 to z = 4, 20 x 20 to 4.8, 10 x 10 to 8: the 20 x 20 block's top (z = 4.8) makes
    layers 21-23 solid out to its edge (the ring and its margin), over layer 20, sparse, and
    layer 19, solid out from 7 mm (the 30 x 30 block's ring and margin). Only the part over
    sparse infill on both is a bridge: the bridge thread, a width tall, rests on two layers."""
    m = trimesh.util.concatenate([block(30, 30, 0, 4), block(20, 20, 4, 4.8), block(10, 10, 4.8, 8)])
    part = slice_mesh(m, S, MACHINE, name="steps")
    assert not len(points(part.layers[20], SOLID))                 # all sparse
    solid19 = cheb(points(part.layers[19], SOLID)).min()
    assert 6.4 < solid19 < 7.6, solid19
    br = points(part.layers[21], {Feature.BRIDGE_INFILL})
    assert len(br)
    # over sparse infill on both (a line end may go on to the next sparse line to anchor)
    assert np.mean(cheb(br) <= solid19 + S.spacing_mm + S.extrusion_width_mm) > 0.5
    # the rest of that solid layer, out to the 20 x 20 block's perimeters, plain solid fill
    plain = cheb(points(part.layers[21], {Feature.SOLID_INFILL}))
    assert np.any((plain > solid19 + 0.5) & (plain < 9.5))


def test_slope_bands_rest_on_the_sparse_lines_below(cone):
    """The inner edge of a slope's solid band lies over the sparse infill below: each solid line
    ending there is carried on to the next sparse line (or pulled back to the last one), so the
    overhang check finds nothing, only short straight spans held at both ends (bridges); the
    lines ending between two sparse lines, as before, left 87 mm of solid infill over air."""
    from hybridfab.gcode.overhang import check_overhangs
    from hybridfab.gcode.parser import parse_gcode
    from hybridfab.gcode.writer import write_plate
    from hybridfab.toolpath import Plate

    _, part = cone
    r = check_overhangs(parse_gcode(write_plate(Plate([part]), MACHINE)))
    assert r.unsupported_mm == 0, r.summary()
    assert r.excused_by_feature.get("Solid infill", 0) > 50         # it does span the gaps

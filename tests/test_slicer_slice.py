"""The built-in slicer: cube, holes, islands, thin walls, open meshes, settings, CLI."""

from pathlib import Path

import numpy as np
import pytest
import shapely
import trimesh

from hybridfab.additive.gcode_import import import_gcode
from hybridfab.additive.slicing import apply_min_layer_time, slice_mesh
from hybridfab.cli import main
from hybridfab.config.slicing import SliceSettings, apply_overrides
from hybridfab.errors import UserError
from hybridfab.gcode.parser import parse_file
from hybridfab.gcode.writer import write_plate
from hybridfab.machine import load_machine
from hybridfab.toolpath import Plate, filament_area_mm2
from hybridfab.toolpath.features import Feature

MACHINE = load_machine("desktop")
MODELS = Path(__file__).parent / "data" / "models"


def box(x, y, z, at=(125, 105)):
    m = trimesh.creation.box((x, y, z))
    m.apply_translation((at[0], at[1], z / 2))
    return m


def features(layer):
    return [p.feature for p in layer.paths() if not p.is_travel]


@pytest.fixture(scope="module")
def cube_full():
    return slice_mesh(box(20, 20, 20), SliceSettings(infill_density=1.0), MACHINE, name="cube")


@pytest.fixture(scope="module")
def cube_sparse():
    return slice_mesh(box(20, 20, 20), SliceSettings(), MACHINE, name="cube")


def test_cube_layers_perimeters_and_solid_counts(cube_sparse):
    part = cube_sparse
    assert len(part.layers) == 100 and part.height_mm == pytest.approx(20)
    solid = {Feature.TOP, Feature.BOTTOM, Feature.SOLID_INFILL, Feature.BRIDGE_INFILL}
    for i, lay in enumerate(part.layers):
        f = features(lay)
        assert f.count(Feature.EXTERNAL_PERIMETER) == 1 and f.count(Feature.PERIMETER) == 1
        has_solid = any(x in solid for x in f)
        has_sparse = Feature.SPARSE_INFILL in f
        if i < 3 or i >= 97:
            assert has_solid and not has_sparse, i
        else:
            assert has_sparse and not has_solid, i
    assert Feature.BOTTOM in features(part.layers[0]) and Feature.TOP in features(part.layers[-1])
    assert Feature.TOP not in features(part.layers[50])
    # the first solid layer over the sparse infill is an internal bridge, the next ones solid
    assert Feature.BRIDGE_INFILL in features(part.layers[97])
    assert Feature.SOLID_INFILL not in features(part.layers[97])
    assert Feature.BRIDGE_INFILL not in features(part.layers[98])


def test_cube_volume_at_full_infill_within_3_percent(cube_full):
    vol = cube_full.extruded_mm * filament_area_mm2(1.75)
    assert vol == pytest.approx(8000, rel=0.03)


def test_no_extrusion_outside_the_section(cube_full):
    w = 0.4
    sq = shapely.box(115, 95, 135, 115)
    for lay in cube_full.layers[::7]:
        pts = lay.xy_points()
        d = shapely.distance(sq.exterior, shapely.points(pts))
        assert np.all(shapely.contains_xy(sq, pts[:, 0], pts[:, 1]))
        assert d.min() >= w / 2 - 1e-3


def test_cube_gcode_parses_back_into_the_same_model(cube_sparse, tmp_path):
    text = write_plate(Plate([cube_sparse]), MACHINE)
    back = import_gcode(text)
    assert back.warnings == []
    (part,) = back.parts
    assert [round(lay.z_mm, 3) for lay in part.layers] == [round(lay.z_mm, 3) for lay in cube_sparse.layers]
    a, b = cube_sparse.extruded_by_label(), part.extruded_by_label()
    assert a.keys() == b.keys()
    for k in a:
        assert b[k] == pytest.approx(a[k], rel=1e-3)


def test_penholder_hole_is_never_filled():
    mesh = trimesh.load(MODELS / "penholder.stl")
    mesh.apply_translation((125, 105, -mesh.bounds[0][2]))
    mesh = mesh.slice_plane((0, 0, 5), (0, 0, -1), cap=True)
    part = slice_mesh(mesh, SliceSettings(), MACHINE, name="penholder")
    assert len(part.layers) == 25
    centre = shapely.Point(125, 105)
    for lay in part.layers[12:]:            # above the 2 mm floor: a ring
        r = np.hypot(*(lay.xy_points() - (125, 105)).T)
        lines = [shapely.LineString(p.xyz[:, :2]) for p in lay.paths() if not p.is_travel]
        assert min(centre.distance(g) for g in lines) >= 27.5 + 0.2 - 0.05
        assert r.max() <= 30 - 0.2 + 0.05
        n_loops = sum(1 for p in lay.paths() if p.feature is Feature.EXTERNAL_PERIMETER)
        assert n_loops == 2                 # outer wall and hole wall
    floor = [shapely.LineString(p.xyz[:, :2]) for p in part.layers[0].paths() if not p.is_travel]
    assert min(centre.distance(g) for g in floor) < 0.5      # the floor is filled


def test_several_islands_per_layer():
    mesh = trimesh.util.concatenate([box(10, 10, 2, (100, 100)), box(8, 8, 2, (140, 100)),
                                     box(6, 6, 2, (120, 130))])
    part = slice_mesh(mesh, SliceSettings(), MACHINE, name="three")
    assert all(len(lay.islands) == 3 for lay in part.layers)
    for lay in part.layers:
        outlines = [isl.outline for isl in lay.islands]
        assert not any(a.intersects(b) for i, a in enumerate(outlines) for b in outlines[i + 1:])


@pytest.mark.parametrize("thickness", [0.3, 0.6, 0.75])
def test_thin_walls_do_not_crash(thickness):
    part = slice_mesh(box(thickness, 20, 2), SliceSettings(), MACHINE, name="wall")
    assert len(part.layers) == 10
    if thickness > 0.4:
        assert part.extruded_mm > 0
        assert any("thinner" in w for w in part.warnings)
        for lay in part.layers:
            x = lay.xy_points()[:, 0]
            assert x.min() >= 125 - thickness / 2 - 1e-6 and x.max() <= 125 + thickness / 2 + 1e-6


def test_open_mesh_is_warned_and_sliced():
    mesh = box(10, 10, 2)
    keep = np.ones(len(mesh.faces), bool)
    keep[np.argmax(mesh.triangles_center[:, 0])] = False      # one side triangle missing
    mesh.update_faces(keep)
    assert not mesh.is_watertight
    part = slice_mesh(mesh, SliceSettings(), MACHINE, name="open")
    assert any("open" in w for w in part.warnings)
    assert all(lay.extruded_mm > 0 for lay in part.layers)


def test_min_layer_time_slows_small_layers():
    s = SliceSettings(min_layer_time_s=8, min_print_speed_mm_s=5)
    part = slice_mesh(box(5, 5, 1), s, MACHINE, name="small")
    fast = slice_mesh(box(5, 5, 1), s, MACHINE, name="small", cooling=False)
    for a, b in zip(part.layers, fast.layers):
        assert b.nominal_time_s() < 8
        assert a.nominal_time_s() == pytest.approx(8, rel=1e-6) or all(
            p.feed_mm_s.min() >= 5 - 1e-9 for p in a.paths())
        assert a.extruded_mm == pytest.approx(b.extruded_mm)
    big = part.layers[0]
    assert apply_min_layer_time(big, 0.0, 5) is big


def test_settings_from_dict_and_overrides():
    s = SliceSettings.from_dict({"layer_height_mm": 0.3, "perimeters": 3, "infill_pattern": "grid"})
    assert s.layer_height_mm == 0.3 and s.perimeters == 3
    with pytest.raises(UserError, match="did you mean 'perimeters'"):
        SliceSettings.from_dict({"perimeter": 3})
    with pytest.raises(UserError, match="fraction"):
        SliceSettings.from_dict({"infill_density": 17})
    t = apply_overrides(s, ["infill_density=0.25", "infill_pattern=rectilinear", "skirt_loops=2"])
    assert t.infill_density == 0.25 and t.skirt_loops == 2 and t.infill_pattern == "rectilinear"
    with pytest.raises(UserError, match="unknown setting"):
        apply_overrides(s, ["infil_density=0.2"])


def test_grid_infill_and_skirt_and_brim():
    s = SliceSettings(infill_pattern="grid", skirt_loops=2, brim_width_mm=2, infill_density=0.2)
    part = slice_mesh(box(15, 15, 1.4), s, MACHINE, name="g")
    f0 = features(part.layers[0])
    assert f0.count(Feature.SKIRT) == 2 and Feature.BRIM in f0
    assert Feature.SKIRT not in features(part.layers[1])
    fp = part.footprint()
    assert fp.bounds[0] < 125 - 7.5 - 1.5       # brim widens the footprint, skirt is left out
    assert fp.bounds[0] > 125 - 7.5 - 3


def test_cli_slice_writes_printable_gcode(tmp_path, capsys):
    out = tmp_path / "cube.gcode"
    stl = tmp_path / "cube.stl"
    box(10, 10, 1, (0, 0)).export(stl)
    assert main(["slice", str(stl), "--out", str(out), "--set", "perimeters=3", "--quiet"]) == 0
    p = parse_file(out)
    assert p.warnings == [] and len(p.layers) == 5 and len(p.objects) == 1
    pts = p.moves.end[p.moves.kind == 0]
    assert np.allclose(pts[:, :2].mean(axis=0), (125, 105), atol=1.0)       # centred on the bed
    assert main(["slice", str(stl), "--out", str(out), "--set", "perimetres=3"]) == 2
    assert "did you mean 'perimeters'" in capsys.readouterr().err
    assert main(["slice", str(tmp_path / "missing.stl"), "--out", str(out)]) == 2

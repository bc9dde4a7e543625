"""3MF plates as input: every build item a part (with its transform), PrusaSlicer's per-object
settings where they map onto ours, clear errors for the rest, and keep-placement."""

from __future__ import annotations

import zipfile

import numpy as np
import pytest
import trimesh
from hypothesis import given, settings
from hypothesis import strategies as st

from hybridfab.additive.layout import plan_layout, write_plate
from hybridfab.additive.plan import part_settings, slice_layout
from hybridfab.cli import main
from hybridfab.config.job import job_from_dict, plate_job
from hybridfab.errors import UserError
from hybridfab.threemf import parse_transform, read_plate

NS = "http://schemas.microsoft.com/3dmanufacturing/core/2015/02"


def _mesh_xml(mesh) -> str:
    v = "".join(f'<vertex x="{x:.6f}" y="{y:.6f}" z="{z:.6f}"/>' for x, y, z in mesh.vertices)
    f = "".join(f'<triangle v1="{a}" v2="{b}" v3="{c}"/>' for a, b, c in mesh.faces)
    return f"<mesh><vertices>{v}</vertices><triangles>{f}</triangles></mesh>"


def _tf(M) -> str:
    """A 4 x 4 column-vector matrix as a 3MF transform (row-vector convention)."""
    return " ".join(f"{x:g}" for x in [*M[:3, :3].T.ravel(), *M[:3, 3]])


def write_3mf(path, objects, items, config=None):
    """objects: {id: mesh or [(child id, 4x4)]}; items: [(id, 4x4)]; config: {id: {key: value}}."""
    res = []
    for oid, body in objects.items():
        if isinstance(body, list):
            comps = "".join(f'<component objectid="{c}" transform="{_tf(M)}"/>' for c, M in body)
            res.append(f'<object id="{oid}" type="model"><components>{comps}</components></object>')
        else:
            res.append(f'<object id="{oid}" type="model">{_mesh_xml(body)}</object>')
    build = "".join(f'<item objectid="{oid}" transform="{_tf(M)}"/>' for oid, M in items)
    model = (f'<?xml version="1.0" encoding="UTF-8"?><model unit="millimeter" xmlns="{NS}">'
             f'<resources>{"".join(res)}</resources><build>{build}</build></model>')
    with zipfile.ZipFile(path, "w") as z:
        z.writestr("3D/3dmodel.model", model)
        if config:
            objs = "".join(f'<object id="{oid}">' + "".join(
                f'<metadata type="object" key="{k}" value="{v}"/>' for k, v in meta.items()) + "</object>"
                for oid, meta in config.items())
            z.writestr("Metadata/Slic3r_PE_model.config", f'<?xml version="1.0"?><config>{objs}</config>')
    return path


def T(x=0.0, y=0.0, z=0.0, yaw_deg=0.0):
    M = np.eye(4)
    a = np.radians(yaw_deg)
    M[:2, :2] = [[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]]
    M[:3, 3] = [x, y, z]
    return M


def box(size=(10, 10, 2)):
    m = trimesh.creation.box(size)
    m.apply_translation(-m.bounds[0])      # corner at the origin
    return m


@pytest.fixture
def plate(tmp_path):
    """Object 1 'cube' placed twice, object 2 'slab' with its own settings, object 3 'pair' made of
    two components."""
    objects = {1: box((10, 10, 2)), 2: box((20, 8, 1)), 3: [(1, T(0, 0)), (1, T(14, 0))], }
    items = [(1, T(40, 40)), (1, T(40, 100, yaw_deg=90)), (2, T(120, 40)), (3, T(150, 120))]
    config = {1: {"name": "cube"}, 2: {"name": "slab", "layer_height": "0.1", "fill_density": "40%",
                                        "perimeters": "3"}, 3: {"name": "pair"}}
    return write_3mf(tmp_path / "plate.3mf", objects, items, config)


def test_every_build_item_is_a_part_with_its_transform(plate):
    objs = read_plate(plate)
    assert [o.name for o in objs] == ["cube #1", "cube #2", "slab", "pair"]
    b = {o.name: o.mesh.bounds for o in objs}
    assert np.allclose(b["cube #1"], [[40, 40, 0], [50, 50, 2]])
    assert np.allclose(b["cube #2"], [[30, 100, 0], [40, 110, 2]])      # turned 90° about its origin
    assert np.allclose(b["pair"], [[150, 120, 0], [174, 130, 2]])         # two components, 14 mm apart
    assert objs[2].settings == {"layer_height_mm": 0.1, "infill_density": 0.4, "perimeters": 3}
    assert objs[0].settings == {}


@settings(max_examples=30, deadline=None)
@given(st.lists(st.floats(-3, 3, allow_nan=False), min_size=12, max_size=12))
def test_transform_follows_the_row_vector_convention(v):
    text = " ".join(repr(x) for x in v)
    M = parse_transform(text)
    p = np.array([1.5, -2.0, 0.5])
    expect = np.array([p[0] * v[0] + p[1] * v[3] + p[2] * v[6] + v[9],
                       p[0] * v[1] + p[1] * v[4] + p[2] * v[7] + v[10],
                       p[0] * v[2] + p[1] * v[5] + p[2] * v[8] + v[11]])
    assert np.allclose(M[:3, :3] @ p + M[:3, 3], expect)


def test_keep_placement_keeps_the_plate(plate):
    job = plate_job(plate, keep_placement=True)
    assert [p.label for p in job.parts] == ["cube #1", "cube #2", "slab", "pair"]
    layout = plan_layout(job)
    placed = {p.name: p for p in layout.parts}
    assert np.allclose([placed["cube #1"].min_rect[k] for k in (0, 1)], [40, 40])
    assert np.allclose([placed["pair"].min_rect[k] for k in (0, 1, 2, 3)], [150, 120, 174, 130])
    for p in layout.parts:           # no rotation, no shift
        assert np.allclose(p.transform, np.eye(4))


def test_a_plate_laid_out_afresh_keeps_every_object(plate, tmp_path):
    layout = plan_layout(plate_job(plate))
    assert sorted(p.name for p in layout.parts) == ["cube #1", "cube #2", "pair", "slab"]
    assert layout.pack_result.status.has_solution
    # the layout's own plate.3mf reads back with every part where the layout put it
    p3, _ = write_plate(layout, tmp_path)
    back = {o.name: o.mesh.bounds for o in read_plate(p3)}
    for part in layout.parts:
        b = back[f"{part.name}-{part.copy}"]
        assert np.allclose(b[0, :2], part.min_rect[:2], atol=1e-3)
        assert np.allclose(b[1, :2], part.min_rect[2:], atol=1e-3)
        assert abs(b[0, 2]) < 1e-6


def test_per_object_settings_reach_the_slicer(plate):
    job = plate_job(plate, keep_placement=True)
    per = part_settings(job)
    slab = next(i for i, p in enumerate(job.parts) if p.label == "slab")
    assert set(per) == {slab} and per[slab].layer_height_mm == 0.1 and per[slab].perimeters == 3
    plate_tp = slice_layout(plan_layout(job), job.slicing, job.load_machine(), workers=1, per_spec=per)
    layers = {tp.name: len(tp.layers) for tp in plate_tp.parts}
    assert layers["slab-1"] == 9                      # 1 mm: a 0.2 mm first layer, then 0.1 mm
    assert layers["cube #1-1"] == 10                  # 2 mm at the job's 0.2 mm


def test_job_toml_names_one_object(plate, tmp_path):
    job = job_from_dict({"parts": [{"mesh": plate.name, "object": "slab", "copies": 2}]}, tmp_path / "job.toml")
    assert [(p.label, p.copies, dict(p.slicing)["layer_height_mm"]) for p in job.parts] == [("slab", 2, 0.1)]
    job = job_from_dict({"parts": [{"mesh": plate.name, "object": "cube"}]}, tmp_path / "job.toml")
    assert [p.label for p in job.parts] == ["cube #1", "cube #2"]
    with pytest.raises(UserError, match="no object 'cube2'.*cube #1, cube #2, slab, pair"):
        job_from_dict({"parts": [{"mesh": plate.name, "object": "cube2"}]}, tmp_path / "job.toml")


@pytest.mark.parametrize("meta, needle", [
    ({"support_material": "1"}, "supports are not generated"),
    ({"infill_pattern": "gyroid"}, "'infill_pattern', which the built-in slicer cannot follow"),
    ({"layer_height": "abc"}, "layer_height = 'abc'"),
])
def test_settings_that_cannot_be_mapped_are_clear_errors(tmp_path, meta, needle):
    p = write_3mf(tmp_path / "bad.3mf", {1: box()}, [(1, T(50, 50))], {1: {"name": "part", **meta}})
    with pytest.raises(UserError, match=needle) as e:
        read_plate(p)
    assert "'part'" in str(e.value)


def test_modifier_volumes_are_a_clear_error(tmp_path):
    p = write_3mf(tmp_path / "mod.3mf", {1: box()}, [(1, T(50, 50))])
    with zipfile.ZipFile(p, "a") as z:      # PrusaSlicer's config with a modifier volume
        z.writestr("Metadata/Slic3r_PE_model.config",
                   '<?xml version="1.0"?><config><object id="1"><metadata type="object" key="name" value="part"/>'
                   '<volume firstid="0" lastid="5"><metadata type="volume" key="volume_type" value="ModelPart"/></volume>'
                   '<volume firstid="6" lastid="11"><metadata type="volume" key="volume_type" '
                   'value="ParameterModifier"/></volume></object></config>')
    with pytest.raises(UserError, match="'part' has ParameterModifier volumes"):
        read_plate(p)


def test_kept_parts_off_the_bed_or_overlapping_are_errors(tmp_path):
    off = write_3mf(tmp_path / "off.3mf", {1: box()}, [(1, T(245, 50))], {1: {"name": "edge"}})
    with pytest.raises(UserError, match="off the 250 x 210"):
        plan_layout(plate_job(off, keep_placement=True))
    both = write_3mf(tmp_path / "both.3mf", {1: box()}, [(1, T(50, 50)), (1, T(52, 50))], {1: {"name": "a"}})
    with pytest.raises(UserError, match="kept placement.*overlap.*without keep_placement"):
        plan_layout(plate_job(both, keep_placement=True))


def test_cli_errors_for_a_broken_3mf(tmp_path, capsys):
    bad = tmp_path / "x.3mf"
    bad.write_bytes(b"not a zip")
    assert main(["layout", str(bad), "--out", str(tmp_path / "o")]) == 2
    assert "not a 3MF file" in capsys.readouterr().err


@pytest.mark.backend
def test_prusaslicer_plate_kept_in_place_from_the_command_line(tmp_path):
    """A plate saved by PrusaSlicer (two objects, names in its model config) laid out with
    --keep-placement: both objects, where PrusaSlicer had them."""
    import json
    import shutil
    import subprocess

    prusa = shutil.which("prusa-slicer")
    if prusa is None:
        pytest.skip("prusa-slicer is not installed (Debian package prusa-slicer)")
    stls = []
    for name, x, y in (("left.stl", 60, 60), ("right.stl", 150, 120)):
        m = box((10, 10, 3))
        m.apply_translation((x - 5, y - 5, 0))
        stls.append(tmp_path / name)
        m.export(stls[-1])
    plate = tmp_path / "plate.3mf"
    subprocess.run([prusa, "--export-3mf", "--merge", "--dont-arrange", *map(str, stls), "--output", str(plate)],
                   check=True, capture_output=True, timeout=120)
    assert main(["layout", str(plate), "--keep-placement", "--out", str(tmp_path / "out"), "--quiet"]) == 0
    parts = json.loads((tmp_path / "out" / "layout.json").read_text())["parts"]
    rects = {p["name"]: p["min_rect"] for p in parts}
    assert set(rects) == {"left.stl", "right.stl"}
    assert rects["left.stl"] == pytest.approx({"xmin": 55, "ymin": 55, "xmax": 65, "ymax": 65})
    assert rects["right.stl"] == pytest.approx({"xmin": 145, "ymin": 115, "xmax": 155, "ymax": 125})

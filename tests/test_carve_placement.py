"""Carving a part where the print layout put it: the pose (and mesh, scale) of a placed part read
from layout.json / plan.json (``[part]`` in the carve TOML, ``--layout FILE --part NAME[#COPY]``)."""

import csv
import dataclasses
import json

import cv2
import numpy as np
import pytest
import trimesh

from hybridfab.cli import main
from hybridfab.config.carve import load_job
from hybridfab.errors import UserError
from hybridfab.subtractive.carve import run_job
from hybridfab.subtractive.placement import parse_part_spec, read_placed_part, split_transform


@pytest.fixture(scope="module")
def laid_out(tmp_path_factory):
    """A dome lying on its side in its file, stood up by the job (orient) and yawed by the layout;
    two copies of it and a block, laid out on the gantry away from the bed's edges."""
    d = tmp_path_factory.mktemp("placed")
    dome = trimesh.creation.icosphere(subdivisions=3, radius=20.0).slice_plane([0, 0, 8.0], [0, 0, 1.0], cap=True)
    dome.apply_translation([0, 0, -8.0])
    dome.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [1, 0, 0]))
    dome.export(d / "dome_side.stl")
    box = trimesh.creation.box([20, 15, 8])
    box.apply_translation([0, 0, 4])
    box.export(d / "block.stl")
    img = np.full((120, 200), 255, np.uint8)
    cv2.putText(img, "Q", (60, 100), cv2.FONT_HERSHEY_SIMPLEX, 3, 0, 10)
    cv2.imwrite(str(d / "logo.png"), img)
    (d / "job.toml").write_text(
        'machine = "hybrid-gantry"\n'
        '[[parts]]\nmesh = "dome_side.stl"\nname = "dome"\ncopies = 2\norient = [-90, 0, 0]\n'
        '[[parts]]\nmesh = "block.stl"\norient = "keep"\n'
        '[layout]\ntime_limit_s = 5\nsolver = ["cpsat", "ga"]\nmargin_mm = 200\n')
    assert main(["layout", str(d / "job.toml"), "--out", str(d / "lay"), "--quiet"]) == 0
    return d


def _placed_mesh(d, name, copy):
    entry = next(p for p in json.loads((d / "lay" / "layout.json").read_text())["parts"]
                 if p["name"] == name and p["copy"] == copy)
    m = trimesh.load(entry["mesh"])
    m.apply_transform(np.array(entry["transform"]))
    return m, np.array(entry["transform"])


def test_cli_carves_the_placed_copy_on_its_surface_in_the_bed_frame(laid_out, tmp_path):
    d = laid_out
    assert main(["carve", "--layout", str(d / "lay" / "layout.json"), "--part", "dome#2", "--image",
                 str(d / "logo.png"), "--width-mm", "8", "--out", str(tmp_path), "--no-report"]) == 0
    placed, transform = _placed_mesh(d, "dome", 2)
    assert not np.allclose(transform[:3, :3], np.eye(3))          # a real rotation, not a shift
    rows = list(csv.DictReader((tmp_path / "path.csv").open()))
    part = np.array([[float(r[k]) for k in "xyz"] for r in rows])
    axis = np.array([[float(r[k]) for k in ("nx", "ny", "nz")] for r in rows])
    carve = np.array([r["carve"] == "1" for r in rows])
    assert carve.sum() > 20
    bed = part @ transform[:3, :3].T + transform[:3, 3]           # scale 1: part frame = file frame
    _, dist, _ = trimesh.proximity.closest_point(placed, bed[carve])
    assert dist.max() < 1e-6
    # the logo is on the placed part's top, the tool axis points up in the bed frame
    assert bed[carve][:, 2].min() > placed.bounds[1, 2] - 3.0
    axis_bed = axis @ transform[:3, :3].T
    assert axis_bed[carve][:, 2].min() > 0.9
    summary = json.loads((tmp_path / "carve.json").read_text())
    assert summary["placement"]["part"] == "dome#2"
    np.testing.assert_allclose(summary["placement"]["pose"], transform, atol=1e-9)


def test_toml_part_table_and_the_gcode_tip(laid_out):
    d = laid_out
    (d / "carve.toml").write_text('image = "logo.png"\nwidth_mm = 8\ndepth_mm = 0.2\n'
                                  '[part]\nlayout = "lay/layout.json"\nname = "dome"\ncopy = 1\n')
    job = load_job(d / "carve.toml")
    out = run_job(job)
    placed, transform = _placed_mesh(d, "dome", 1)
    tp = out.toolpath
    # machine frame = bed frame here (no frame offset): the tip is the placed surface point at depth
    surface = tp.part[tp.carve] @ transform[:3, :3].T + transform[:3, 3]
    np.testing.assert_allclose(tp.tip[tp.carve] + 0.2 * tp.axis_machine[tp.carve], surface, atol=1e-9)
    _, dist, _ = trimesh.proximity.closest_point(placed, surface)
    assert dist.max() < 1e-6
    # the same carve through the TOML pose key gives the same G-code
    pose = [list(r) for r in out.summary["placement"]["pose"]]
    same = run_job(dataclasses.replace(job, part=None, mesh=str(d / "dome_side.stl"), pose=pose))
    assert same.gcode.splitlines()[3:] == out.gcode.splitlines()[3:]


def test_plan_json_layout_entry_is_read(laid_out, tmp_path):
    layout = json.loads((laid_out / "lay" / "layout.json").read_text())
    (tmp_path / "plan.json").write_text(json.dumps({"parts": [{"name": "dome-1", "time_s": 1.0}],
                                                    "layout": layout}))
    a = read_placed_part(tmp_path / "plan.json", "block")
    b = read_placed_part(laid_out / "lay" / "layout.json", "block", 1)
    np.testing.assert_allclose(a.pose, b.pose)
    assert a.label == "block#1" and a.mesh.endswith("block.stl") and a.scale == 1.0


@pytest.mark.parametrize("name, copy, message", [
    ("dom", None, "did you mean 'dome'? placed parts: dome#1, dome#2, block#1"),
    ("dome", None, "has 2 copies"),
    ("dome", 7, "no copy 7 of 'dome'"),
    ("", None, "holds 3 placed parts"),
])
def test_wrong_part_lists_the_placed_parts(laid_out, name, copy, message):
    with pytest.raises(UserError, match=message.replace("?", r"\?")):
        read_placed_part(laid_out / "lay" / "layout.json", name, copy)


def test_errors_from_the_cli(laid_out, tmp_path, capsys):
    lay = str(laid_out / "lay" / "layout.json")
    img = str(laid_out / "logo.png")
    for argv, message in [
        (["--layout", lay, "--part", "tower", "--image", img], "no part 'tower'"),
        (["--layout", lay, "--part", "dome#x", "--image", img], "copy after '#' must be a number"),
        (["--part", "dome", "--image", img], "--part needs --layout"),
        (["--layout", str(laid_out / "job.toml"), "--part", "dome#1", "--image", img], "not a JSON layout"),
    ]:
        assert main(["carve", *argv, "--out", str(tmp_path)]) == 2
        err = capsys.readouterr().err.strip()
        assert err.startswith("hybridfab: error:") and message in err and "\n" not in err, err


def test_part_spec_and_transform_split():
    assert parse_part_spec("tower") == ("tower", None)
    assert parse_part_spec("my#part#3") == ("my#part", 3)
    m = np.eye(4)
    m[:3, :3] = 25.4 * trimesh.transformations.rotation_matrix(0.3, [0, 0, 1])[:3, :3]
    m[:3, 3] = [1, 2, 3]
    s, pose = split_transform(m, "x")
    assert s == pytest.approx(25.4)
    np.testing.assert_allclose(pose[:3, :3] * s, m[:3, :3])
    mirrored = np.diag([-1.0, 1, 1, 1])
    with pytest.raises(UserError, match="mirrors"):
        split_transform(mirrored, "x")

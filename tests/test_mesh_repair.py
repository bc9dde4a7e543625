"""Open and non-manifold meshes of a part to print (docs/meshes.md): holes are filled, open
surfaces enclosing nothing (a dangling fin) are removed, closed bodies touching along an edge are
sliced together, each with a warning; a body that stays open is refused with one line. The
reported height is the printed one."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from hypothesis import given, settings
from hypothesis import strategies as st

from hybridfab.cli import main
from hybridfab.errors import UserError
from hybridfab.mesh import load_mesh


def _box(size=(20, 20, 10), at=(0, 0, 0)):
    b = trimesh.creation.box(size)
    b.apply_translation(np.asarray(at, float) + [0, 0, size[2] / 2])
    return b


def _fin_part():
    fin = trimesh.Trimesh([[-5, 0, 10], [5, 0, 10], [5, 0, 20], [-5, 0, 20]], [[0, 1, 2], [0, 2, 3]], process=False)
    return trimesh.util.concatenate([_box(), fin])


@settings(max_examples=12, deadline=None)
@given(face=st.integers(0, 11), x=st.floats(2, 30), y=st.floats(2, 30), z=st.floats(2, 30))
def test_a_hole_is_filled_and_the_volume_kept(face, x, y, z, tmp_path_factory):
    b = _box((x, y, z))
    vol = b.volume
    b.update_faces(np.arange(len(b.faces)) != face)
    f = tmp_path_factory.mktemp("hole") / "open.stl"
    b.export(f)
    lm = load_mesh(f, solid=True)
    assert lm.mesh.is_watertight and lm.mesh.volume == pytest.approx(vol, rel=1e-6)
    assert any("holes were filled" in w for w in lm.warnings)


def test_an_open_mesh_is_left_as_is_when_not_a_part_to_print(tmp_path):
    b = _box()
    b.update_faces(np.arange(len(b.faces)) >= 2)
    b.export(tmp_path / "open.stl")
    lm = load_mesh(tmp_path / "open.stl")      # e.g. a patch to flatten: nothing is filled
    assert not lm.mesh.is_watertight and any("not watertight" in w for w in lm.warnings)


def test_a_dangling_fin_is_removed_and_the_height_is_the_printed_one(tmp_path, capsys):
    _fin_part().export(tmp_path / "fin.stl")
    assert main(["slice", str(tmp_path / "fin.stl"), "--out", str(tmp_path / "o.gcode"), "--quiet"]) == 0
    cap = capsys.readouterr()
    assert "dangling fin" in cap.err and "removed" in cap.err
    assert "50 layers, height 10.00 mm" in cap.out


def test_bodies_touching_along_an_edge_slice_as_two_boxes(tmp_path, capsys):
    trimesh.util.concatenate([_box((10, 10, 10)), _box((10, 10, 10), (10, 10, 0))]).export(tmp_path / "two.stl")
    _box((10, 10, 10)).export(tmp_path / "one.stl")
    assert main(["slice", str(tmp_path / "one.stl"), "--out", str(tmp_path / "one.gcode"), "--quiet"]) == 0
    one = capsys.readouterr().out
    assert main(["slice", str(tmp_path / "two.stl"), "--out", str(tmp_path / "two.gcode"), "--quiet"]) == 0
    cap = capsys.readouterr()
    assert "touch along an edge" in cap.err

    def filament(text):
        return float(text.split("filament ")[1].split(" m")[0])

    assert filament(cap.out) == pytest.approx(2 * filament(one), rel=0.03)


def test_an_open_body_that_cannot_be_closed_is_refused(tmp_path, monkeypatch, capsys):
    import hybridfab.mesh as meshmod

    b = _box()
    b.update_faces(np.arange(len(b.faces)) >= 2)
    b.export(tmp_path / "open.stl")
    monkeypatch.setattr(trimesh.repair, "fill_holes", lambda m: False)   # a hole fill_holes cannot close
    with pytest.raises(UserError, match=r"open.stl: a body of 10 triangles is open \(4 open edges\)"):
        meshmod.load_mesh(tmp_path / "open.stl", solid=True)
    assert main(["slice", str(tmp_path / "open.stl"), "--out", str(tmp_path / "o.gcode")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "cannot be filled" in err[0]


def test_only_open_surfaces_is_refused(tmp_path):
    sheet = trimesh.Trimesh([[0, 0, 0], [10, 0, 0], [10, 10, 0], [0, 10, 0]], [[0, 1, 2], [0, 2, 3]], process=False)
    sheet.export(tmp_path / "sheet.stl")
    with pytest.raises(UserError, match="encloses no volume"):
        load_mesh(tmp_path / "sheet.stl", solid=True)

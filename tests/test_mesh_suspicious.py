"""Meshes that load but would print the wrong part: NaN vertices are refused (one line naming the
file and the bad facets); a part too small to be in millimetres gets a warning that suggests
``scale = 25.4``, and ``slice --scale`` applies it. Warnings go to stderr, ``--quiet`` or not."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from hybridfab.cli import main
from hybridfab.errors import UserError
from hybridfab.mesh import load_mesh


def _nan_box(path, n_bad: int, ascii_: bool):
    box = trimesh.creation.box([10, 10, 10])
    tri = box.vertices[box.faces].copy()          # (12, 3, 3): one triangle per facet, as in an STL
    tri[:n_bad, 1] = np.nan
    m = trimesh.Trimesh(tri.reshape(-1, 3), np.arange(36).reshape(12, 3), process=False)
    if ascii_:
        path.write_text(trimesh.exchange.stl.export_stl_ascii(m))
    else:
        path.write_bytes(trimesh.exchange.stl.export_stl(m))
    return path


@pytest.mark.parametrize("ascii_", [False, True])
def test_nan_vertices_are_refused_with_the_number_of_bad_facets(tmp_path, ascii_):
    f = _nan_box(tmp_path / "nan.stl", 3, ascii_)
    with pytest.raises(UserError, match=r"nan\.stl: 3 of 12 facets have NaN"):
        load_mesh(f)


def test_slice_of_a_nan_mesh_is_one_line_exit_2(tmp_path, capsys):
    f = _nan_box(tmp_path / "nan.stl", 2, False)
    assert main(["slice", str(f), "--out", str(tmp_path / "o.gcode")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "nan.stl: 2 of 12 facets" in err[0]
    assert not (tmp_path / "o.gcode").exists()


def _inch_box(path):
    b = trimesh.creation.box([1, 1, 0.5])
    b.apply_translation([0, 0, 0.25])
    b.export(path)
    return path


def test_a_part_in_inches_gets_a_warning_on_stderr_even_when_quiet(tmp_path, capsys):
    f = _inch_box(tmp_path / "inch.stl")
    assert main(["slice", str(f), "--out", str(tmp_path / "o.gcode"), "--quiet"]) == 0
    cap = capsys.readouterr()
    assert "only 1 x 1 x 0.5 mm" in cap.err and "scale = 25.4" in cap.err
    assert "warning" not in cap.out


def test_slice_scale_applies_to_the_mesh(tmp_path, capsys):
    f = _inch_box(tmp_path / "inch.stl")
    assert main(["slice", str(f), "--out", str(tmp_path / "o.gcode"), "--scale", "25.4"]) == 0
    cap = capsys.readouterr()
    assert "scale = 25.4" not in cap.err
    assert "height 12.60 mm" in cap.out      # 0.5 in = 12.7 mm in 0.2 mm layers


def test_a_millimetre_part_gets_no_unit_warning():
    b = trimesh.creation.box([20, 20, 10])
    assert not any("inches" in w for w in load_mesh_from(b))


def load_mesh_from(mesh):
    from pathlib import Path

    from hybridfab.mesh import validate

    return validate(mesh, Path("box.stl")).warnings

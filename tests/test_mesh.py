"""Mesh loading and validation."""

import numpy as np
import pytest
import trimesh

from hybridfab.errors import UserError
from hybridfab.mesh import load_mesh


def test_load_binary_and_ascii_stl(tmp_path):
    box = trimesh.creation.box((20, 20, 20))
    b = tmp_path / "b.stl"
    box.export(b)
    a = tmp_path / "a.stl"
    a.write_text(trimesh.exchange.stl.export_stl_ascii(box))
    for p in (a, b):
        lm = load_mesh(p)
        assert lm.mesh.is_watertight and np.isclose(lm.mesh.volume, 8000)
        assert lm.warnings == []


def test_inverted_normals_fixed(tmp_path):
    box = trimesh.creation.box((20, 20, 20))
    box.invert()
    p = tmp_path / "inv.stl"
    box.export(p)
    lm = load_mesh(p)
    assert lm.mesh.volume > 0 and any("inverted" in w for w in lm.warnings)


def test_wrong_units_and_garbage(tmp_path):
    p = tmp_path / "tiny.stl"
    trimesh.creation.box((0.02, 0.02, 0.02)).export(p)
    with pytest.raises(UserError, match="metres or inches"):
        load_mesh(p)
    g = tmp_path / "garbage.stl"
    g.write_bytes(b"\x00\x01garbage" * 10)
    with pytest.raises(UserError, match="garbage.stl"):
        load_mesh(g)
    with pytest.raises(UserError, match="not found"):
        load_mesh(tmp_path / "none.stl")
    e = tmp_path / "empty.obj"
    e.write_text("")
    with pytest.raises(UserError, match="empty"):
        load_mesh(e)


def test_open_mesh_warns(tmp_path):
    box = trimesh.creation.box((20, 20, 20))
    box.update_faces(np.arange(len(box.faces)) != 0)
    p = tmp_path / "open.stl"
    box.export(p)
    assert any("not watertight" in w for w in load_mesh(p).warnings)

"""``hybridfab flatten``: OBJ out in input order, JSON keys, clear errors, the plot."""

import json

import numpy as np
import pytest
import trimesh

from formulations.flatten import meshes as M
from hybridfab.cli import main


def _write(tmp_path, name, v, f):
    path = tmp_path / name
    trimesh.Trimesh(v, f, process=False).export(path)
    return path


def test_flatten_json_and_obj_keep_the_input_order(tmp_path, capsys):
    v, f = M.cylinder_strip(n_along=6, n_around=7)
    perm = np.random.default_rng(0).permutation(len(v))
    inv = np.argsort(perm)
    v2, f2 = v[perm], inv[f]
    src = _write(tmp_path, "strip.obj", v2, f2)
    out = tmp_path / "flat.obj"
    assert main(["flatten", str(src), "--out", str(out), "--json", "--time-limit", "5"]) == 0
    data = json.loads(capsys.readouterr().out)
    for key in ("len_err", "ang_err", "area_err", "flips", "boundary_simple", "scale", "status", "wall_time_s"):
        assert key in data
    assert data["status"] == "feasible" and data["flips"] == 0 and data["len_err"] < 1e-6
    flat = trimesh.load(out, process=False)
    assert np.allclose(np.asarray(flat.vertices)[:, 2], 0.0)
    assert np.array_equal(np.asarray(flat.faces), f2)
    uv = np.asarray(flat.vertices)[:, :2]
    # input order: every 3D edge keeps its length in the output (developable strip)
    for a, b in f2[:, :2]:
        assert np.linalg.norm(uv[a] - uv[b]) == pytest.approx(np.linalg.norm(v2[a] - v2[b]), rel=1e-6)


def test_open_seam_is_not_merged(tmp_path, capsys):
    # a full cylinder cut along one seam: the seam's two vertex columns sit at the same positions
    v, f = M.cylinder_strip(radius_mm=20, angle_rad=2 * np.pi, n_along=5, n_around=25)
    src = _write(tmp_path, "seam.obj", v, f)
    assert main(["flatten", str(src), "--json", "--time-limit", "5"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["n_vertices"] == len(v) and data["flips"] == 0 and data["len_err"] < 1e-6


def test_text_output_and_plot(tmp_path, capsys):
    src = _write(tmp_path, "hemi.obj", *M.hemisphere(30.0))
    png = tmp_path / "hemi.png"
    assert main(["flatten", str(src), "--solver", "lscm", "--plot", str(png)]) == 0
    text = capsys.readouterr().out
    assert "length error" in text and "flips 0" in text and "flatten/lscm" in text
    assert png.stat().st_size > 1000


def test_closed_mesh_is_a_clear_error(tmp_path, capsys):
    src = _write(tmp_path, "octa.obj", *M.octahedron(10.0))
    assert main(["flatten", str(src)]) == 2
    err = capsys.readouterr().err
    assert "closed surface: cut it first" in err and "Traceback" not in err


def test_unknown_solver_is_a_clear_error(tmp_path, capsys):
    src = _write(tmp_path, "hemi.obj", *M.hemisphere(30.0))
    assert main(["flatten", str(src), "--solver", "slimm"]) == 2
    assert "known" in capsys.readouterr().err

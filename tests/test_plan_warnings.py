"""Nothing silently dropped: the warnings of the plan's stages (mesh checks, slicing) reach the
user (printed by ``hybridfab plan`` and kept in plan.json)."""

import json

import pytest
import trimesh

from hybridfab.cli import main


@pytest.mark.parametrize("quiet", [False, True])
def test_plan_reports_mesh_and_slicing_warnings(tmp_path, capsys, quiet):
    box = trimesh.creation.box([10, 0.6, 4])       # thinner than two extrusion widths: a slicing warning
    box.apply_translation([0, 0, 2])
    box.update_faces([i for i in range(len(box.faces)) if i != 0])   # one triangle missing: filled, with a warning
    box.export(tmp_path / "open.stl")
    (tmp_path / "job.toml").write_text('machine = "desktop"\n[[parts]]\nmesh = "open.stl"\norient = "keep"\n'
                                       '[plan]\ntsp_solver = ""\n')
    assert main(["plan", str(tmp_path / "job.toml"), "--out", str(tmp_path / "out")] + ["--quiet"] * quiet) == 0
    cap = capsys.readouterr()
    out = cap.err      # warnings go to stderr, and --quiet hides only progress and the summary
    assert "warning" not in cap.out and (cap.out == "") == quiet
    assert "warning: open: 1 open body closed: the holes were filled" in out
    assert "warning: open-1:" in out and "thinner than two extrusion widths" in out
    data = json.loads((tmp_path / "out" / "plan.json").read_text())
    assert any("holes were filled" in w for w in data["warnings"])

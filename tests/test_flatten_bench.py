"""``hybridfab bench flatten``: the stage module's instance specs and a small harness run."""

import json
from pathlib import Path

import pytest

from hybridfab.benchmarks.flatten import default_instances, load_instance
from hybridfab.cli import main
from hybridfab.errors import UserError

MOAI = Path(__file__).parent / "data" / "flatten" / "moai.stl"


def test_specs_build_the_thesis_meshes_and_a_scan_patch():
    assert load_instance("wave:20").problem.n_faces == 722
    hemi = load_instance("hemisphere")
    assert (hemi.problem.n, hemi.problem.n_faces) == (145, 264)
    patch = load_instance(f"patch:{MOAI}:16,0,45:10")
    assert patch.problem.n_holes == 0 and 300 < patch.problem.n_faces < 2000
    assert "wave:20" in default_instances() and "hemisphere" in default_instances()
    with pytest.raises(UserError, match="unknown flatten instance"):
        load_instance("torus")
    with pytest.raises(UserError, match="bad flatten instance"):
        load_instance("wave:x")


def test_bench_flatten_writes_rows_with_the_metrics(tmp_path):
    out = tmp_path / "bench"
    assert main(["bench", "flatten", "--instances", "wave:8", "hemisphere", "--solvers", "arap,lscm",
                 "--time-limit", "5", "--out", str(out), "--no-plot"]) == 0
    rows = json.loads((out / "flatten.json").read_text())
    assert {(r["instance"], r["solver"]) for r in rows} == {(i, s) for i in ("wave8", "hemisphere")
                                                             for s in ("arap", "lscm")}
    for r in rows:
        assert r["status"] == "feasible" and r["extra"]["metrics"]["flips"] == 0
        assert r["extra"]["metrics"]["len_err"] > 0

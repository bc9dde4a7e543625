"""``hybridfab bench STAGE ...``: a one-stage study built from the flags, run by the study runner
and reported; instance specs per stage; bad input is one line and exit code 2."""

from __future__ import annotations

import argparse
from pathlib import Path

import pytest

from hybridfab.benchmarks.study.spec import build_instance, instance_specs
from hybridfab.benchmarks.study.stage import build_study, default_instances
from hybridfab.benchmarks.study.store import read_rows
from hybridfab.cli import main
from hybridfab.errors import UserError

DATA = Path(__file__).resolve().parent / "data"
MOAI = DATA / "flatten" / "moai.stl"


def _args(**kw):
    base = {"instances": None, "solvers": None, "time_limit": 5.0, "seeds": 1, "threads": 1, "budget": "time",
            "work_limit": None, "open": False, "pack_metric": "chebyshev", "orient_objective": "robust"}
    base.update(kw)
    return argparse.Namespace(**base)


def _built(stage, specs, **kw):
    study = build_study(stage, _args(instances=specs, **kw))
    return {s.name: build_instance(s) for s in instance_specs(study)}


def test_flatten_specs_build_the_thesis_meshes_and_a_scan_patch():
    got = _built("flatten", ["wave:20", "hemisphere", f"patch:{MOAI}:16,0,45:10"], solvers="lscm")
    wave = next(v for k, v in got.items() if k.startswith("wave20"))
    hemi = next(v for k, v in got.items() if k.startswith("hemisphere"))
    patch = next(v for k, v in got.items() if k.startswith("moai"))
    assert wave.problem.n_faces == 722 and (hemi.problem.n, hemi.problem.n_faces) == (145, 264)
    assert patch.problem.n_holes == 0 and 300 < patch.problem.n_faces < 2000
    assert "wave:20" in default_instances("flatten")
    with pytest.raises(UserError, match="neither a file nor an instance spec"):
        _built("flatten", ["torus"], solvers="lscm")
    with pytest.raises(UserError, match="bad flatten instance"):
        _built("flatten", ["wave:x"], solvers="lscm")


def test_other_stage_specs():
    tsp = _built("tsp", ["random:9:3", str(DATA / "tsplib" / "eil51.tsp")], solvers="two_opt", open=True)
    r9 = next(v for k, v in tsp.items() if k.startswith("random9"))
    assert r9.problem.n == 9 and not r9.problem.closed
    assert tsp["eil51"].known_optimum is None          # the TSPLIB optimum is the closed tour's
    assert _built("tsp", [str(DATA / "tsplib" / "eil51.tsp")], solvers="two_opt")["eil51"].known_optimum == 426
    pack = _built("pack", ["random:4:1"], solvers="ga", pack_metric="manhattan")
    (p,) = pack.values()
    assert p.problem.n == 4
    orient = _built("orient", ["primitive:cone:2"], solvers="sampled", orient_objective="thesis")
    assert next(iter(orient.values())).problem.objective_name == "thesis"
    tr = _built("transition", ["random:2:5"], solvers="stop")
    assert len(tr) == 1


def test_bench_stage_runs_a_study_and_writes_the_report(tmp_path, capsys):
    out = tmp_path / "b"
    code = main(["bench", "tsp", "--instances", "random:8:1", str(DATA / "tsplib" / "eil51.tsp"),
                 "--solvers", "two_opt,circuit", "--time-limit", "20", "--budget", "work", "--work-limit", "0.2",
                 "--seeds", "2", "--executor", "serial", "--out", str(out)])
    assert code == 0
    rows, bad = read_rows(out)
    assert bad == 0 and len(rows) == 2 * 2 * 2
    assert {r["budget"] for r in rows} == {"work"} and all(r["options"]["work_limit"] == 0.2 for r in rows)
    assert {r["seed"] for r in rows} == {0, 1}
    md = (out / "report" / "report.md").read_text()
    assert "virtual best" in md and "SGM time" in md and "426 (optimum)" in md
    assert (out / "results.parquet").is_file() and (out / "benchopt.parquet").is_file()
    pq = pytest.importorskip("pyarrow.parquet")
    bo = pq.read_table(out / "benchopt.parquet").to_pylist()
    assert {"objective_name", "solver_name", "data_name", "idx_rep", "stop_val", "time",
            "objective_value", "final"} <= set(bo[0])
    finals = [b for b in bo if b["final"]]
    assert len(finals) == len(rows) and {b["solver_name"] for b in finals} == {"two_opt", "circuit"}
    assert "report.html" in capsys.readouterr().out


@pytest.mark.parametrize("args, fragment", [
    (["bench", "nostage", "--instances", "random:5"], "unknown benchmark stage 'nostage'"),
    (["bench", "tsp", "--instances", "random:5", "--solvers", "nope"], "no solver 'nope'"),
    (["bench", "tsp", "--instances", "random:5", "--time-limit", "-2"], "--time-limit: must be a positive number"),
    (["bench", "tsp", "--instances", "random:x"], "bad instance 'random:x'"),
    (["bench", "tsp", "--instances", "random:5", "--seeds", "0"], "--seeds must be at least 1"),
    (["bench", "tsp", "--instances", "random:5", "--budget", "work", "--work-limit", "0"], "work_limit must be > 0"),
])
def test_bench_bad_input(tmp_path, capsys, args, fragment):
    try:
        code = main(args + ["--out", str(tmp_path)])
    except SystemExit as exc:          # argparse's own one-line error (a bad option value)
        code = exc.code
    assert code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and fragment in err, err

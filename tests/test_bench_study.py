"""Benchmark studies: strict study files, deterministic rows across executors, resumable sweeps."""

from __future__ import annotations

import json
import textwrap
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

from hybridfab.benchmarks.study.generators import describe_generators, get_generator
from hybridfab.benchmarks.study.rows import comparable, plan_rows
from hybridfab.benchmarks.study.spec import load_study
from hybridfab.benchmarks.study.store import read_rows
from hybridfab.benchmarks.study.sweep import run_sweep
from hybridfab.cli import main

# two stages, two solvers each, three instances per stage, two seeds: 24 rows, all deterministic
# (CP-SAT with one worker, two_opt with a kick budget, LSCM and ARAP run to convergence)
SWEEP = """
[study]
name = "exec-check"
time_limit_s = 1.0
threads = 1
seeds = [0, 1]

[[instances]]
stage = "tsp"
generator = "random_points"
params = { n = 8 }
seeds = [0, 1, 2]

[[solvers]]
stage = "tsp"
name = "circuit"

[[solvers]]
stage = "tsp"
name = "two_opt"
backend = { kicks = 40 }

[[instances]]
stage = "flatten"
generator = "wave"
params = { n = 6, noise_rel = 0.05 }
seeds = [0, 1, 2]

[[solvers]]
stage = "flatten"
name = "lscm"

[[solvers]]
stage = "flatten"
name = "arap"
"""


def write(tmp: Path, text: str, name: str = "study.toml") -> Path:
    p = tmp / name
    p.write_text(textwrap.dedent(text))
    return p


def by_key(rows):
    return {r["key"]: comparable(r) for r in rows}


@pytest.fixture(scope="module")
def sweep_file(tmp_path_factory) -> Path:
    return write(tmp_path_factory.mktemp("study"), SWEEP)


@pytest.fixture(scope="module")
def local_rows(sweep_file, tmp_path_factory):
    out = tmp_path_factory.mktemp("local")
    summary = run_sweep(sweep_file, out, executor="local", workers=2, quiet=True)
    assert summary.planned == summary.ran == 24
    return read_rows(out)[0]


def test_local_sweep_rows_have_the_fields(local_rows):
    assert len(local_rows) == 24
    assert len({r["key"] for r in local_rows}) == 24
    for r in local_rows:
        for k in ("stage", "instance", "solver", "seed", "status", "objective", "bound", "gap",
                  "wall_time_s", "stop_reason", "history"):
            assert k in r
        assert r["status"] in ("optimal", "feasible"), r
    counts = Counter((r["stage"], r["solver"]) for r in local_rows)
    assert counts == {("tsp", "circuit"): 6, ("tsp", "two_opt"): 6, ("flatten", "lscm"): 6,
                      ("flatten", "arap"): 6}
    # the heuristic never beats the proven optimum of the same instance
    opt = {r["instance"]: r["objective"] for r in local_rows if r["solver"] == "circuit"}
    for r in local_rows:
        if r["solver"] == "two_opt":
            assert r["objective"] >= opt[r["instance"]] - 1e-6


@pytest.mark.slow
def test_dask_local_cluster_gives_the_same_rows(sweep_file, local_rows, tmp_path):
    pytest.importorskip("dask.distributed", reason="dask.distributed not installed")
    out = tmp_path / "dask"
    code = main(["bench", str(sweep_file), "--out", str(out), "--executor", "dask", "--workers", "2"])
    assert code == 0
    dask_rows, bad = read_rows(out)
    assert bad == 0 and len(dask_rows) == 24
    assert by_key(dask_rows) == by_key(local_rows)


@pytest.mark.slow
def test_dask_scheduler_address_and_threads_resource(sweep_file, local_rows, tmp_path):
    distributed = pytest.importorskip("dask.distributed", reason="dask.distributed not installed")
    with distributed.LocalCluster(n_workers=1, threads_per_worker=2, processes=True, host="127.0.0.1",
                                  dashboard_address=None, resources={"threads": 1}) as cluster:
        out = tmp_path / "sched"
        code = main(["bench", str(sweep_file), "--out", str(out), "--executor", "dask",
                     "--scheduler", cluster.scheduler_address])
        assert code == 0
    rows, _ = read_rows(out)
    assert by_key(rows) == by_key(local_rows)
    assert json.loads((out / "study.json").read_text())["runs"][-1]["scheduler"] == cluster.scheduler_address


def test_scheduler_needs_dask_executor(sweep_file, tmp_path, capsys):
    assert main(["bench", str(sweep_file), "--out", str(tmp_path), "--scheduler", "tcp://127.0.0.1:1"]) == 2
    assert "--scheduler needs --executor dask" in capsys.readouterr().err


def test_interrupted_sweep_resumes_missing_rows_only(sweep_file, local_rows, tmp_path):
    out = tmp_path / "resume"
    first = run_sweep(sweep_file, out, workers=1, max_rows=5, quiet=True)
    assert (first.ran, first.skipped) == (5, 0)
    # a kill in the middle of a write leaves a partial last line
    with (out / "results.jsonl").open("a") as fh:
        fh.write('{"key": "trunc')
    second = run_sweep(sweep_file, out, workers=2, quiet=True)
    assert (second.planned, second.skipped, second.ran) == (24, 5, 19)
    rows, bad = read_rows(out)
    assert bad == 1 and len(rows) == 24
    keys = [r["key"] for r in rows]
    assert len(set(keys)) == 24
    assert set(keys) == {t.key for t in plan_rows(load_study(sweep_file))}
    assert by_key(rows) == by_key(local_rows)
    third = run_sweep(sweep_file, out, quiet=True)
    assert third.ran == 0 and len(read_rows(out)[0]) == 24
    side = json.loads((out / "study.json").read_text())
    assert side["study_sha256"] == load_study(sweep_file).sha256 and len(side["runs"]) == 3
    assert side["versions"]["ortools"] and side["machine"]["cpu_count"]
    assert (out / "results.parquet").is_file()


def test_row_keys_ignore_where_the_study_lives(tmp_path):
    a = plan_rows(load_study(write(tmp_path, SWEEP, "a.toml")))
    (tmp_path / "sub").mkdir()
    b = plan_rows(load_study(write(tmp_path / "sub", SWEEP, "b.toml")))
    assert [t.key for t in a] == [t.key for t in b]
    changed = plan_rows(load_study(write(tmp_path, SWEEP.replace("kicks = 40", "kicks = 41"), "c.toml")))
    assert len({t.key for t in a} & {t.key for t in changed}) == 18  # only the two_opt rows change


def test_custom_cost_is_reported_by_name(tmp_path):
    (tmp_path / "mycosts.py").write_text(textwrap.dedent("""
        import numpy as np

        def l1(a, b):
            return float(np.abs(np.asarray(a) - np.asarray(b)).sum())
    """))
    study = write(tmp_path, """
        [study]
        time_limit_s = 1.0
        [[instances]]
        stage = "tsp"
        generator = "random_points"
        params = { n = 7 }
        cost = "mycosts:l1"
        [[solvers]]
        stage = "tsp"
        name = "two_opt"
        backend = { kicks = 10 }
    """)
    run_sweep(study, tmp_path / "out", workers=1, quiet=True)
    (row,) = read_rows(tmp_path / "out")[0]
    assert row["cost"] == "mycosts:l1" and row["instance"].endswith("@mycosts:l1")
    pts = np.random.default_rng(0).uniform(0, 100, size=(7, 2))
    assert row["status"] == "feasible"
    # any closed tour under L1 is at least the L1 perimeter of the bounding box
    assert row["objective"] >= 2 * np.ptp(pts, axis=0).sum() - 1e-9


@pytest.mark.parametrize("gen", describe_generators(), ids=lambda g: f"{g['stage']}-{g['name']}")
def test_generators_are_seeded_and_valid(gen):
    fn = get_generator(gen["stage"], gen["name"], "test")
    small = {"tsp": {"n": 6}, "pack": {"n": 3}, "flatten": {"noise_rel": 0.02}}.get(gen["stage"], {})
    if gen["name"] == "wave":
        small = {"n": 5, "noise_rel": 0.02}
    if gen["name"] == "patch":
        small = {"mesh": str(Path(__file__).parent / "data" / "flatten" / "moai.stl"), "point": [16, 0, 45],
                 "radius_mm": 8.0, "noise_rel": 0.02}
    a, b, c = fn(0, **small), fn(0, **small), fn(1, **small)
    assert a.size and a.problem.stage == gen["stage"]

    def arrays(p):
        return [np.asarray(getattr(p, f)) for f in ("points", "sizes", "vertices", "waypoints")
                if getattr(p, f, None) is not None]

    assert arrays(a.problem) and all(np.array_equal(x, y) for x, y in zip(arrays(a.problem), arrays(b.problem)))
    assert any(not np.array_equal(x, y) for x, y in zip(arrays(a.problem), arrays(c.problem)))


BAD = [
    ('[study]\ntime_limt_s = 1\n', "unknown key 'time_limt_s'", "time_limit_s"),
    ('[[instances]]\nstage = "tps"\ngenerator = "random_points"\n', "unknown stage 'tps'", "'tsp'"),
    ('[[instances]]\nstage = "tsp"\ngenerator = "random_pionts"\n[[solvers]]\nstage = "tsp"\nname = "two_opt"\n',
     "unknown generator 'random_pionts'", "random_points"),
    ('[[instances]]\nstage = "tsp"\ngenerator = "random_points"\nparams = { nn = 5 }\n'
     '[[solvers]]\nstage = "tsp"\nname = "two_opt"\n', "unknown parameter 'nn'", "'n'"),
    ('[[instances]]\nstage = "tsp"\ngenerator = "random_points"\n[[solvers]]\nstage = "tsp"\nname = "two_opts"\n',
     "no solver 'two_opts'", "two_opt"),
    ('[[instances]]\nstage = "tsp"\nfiles = ["nothing/*.tsp"]\n[[solvers]]\nstage = "tsp"\nname = "two_opt"\n',
     "no file matches", ""),
    ('[[instances]]\nstage = "tsp"\ngenerator = "random_points"\n', "has instances but no solvers", ""),
    ('[[instances]]\nstage = "tsp"\ngenerator = "random_points"\ncost = "nomodule:f"\n'
     '[[solvers]]\nstage = "tsp"\nname = "two_opt"\n', "cannot import module 'nomodule'", ""),
    ('[study]\nseeds = [0]\n[[instances]]\nstage = "tsp"\ngenerator = "random_points"\n'
     '[[solvers]]\nstage = "tsp"\nname = "two_opt"\n[[solvers]]\nstage = "tsp"\nname = "two_opt"\n',
     "appears twice", "label"),
]


@pytest.mark.parametrize("text,message,hint", BAD)
def test_study_file_errors_exit_2_with_one_line(tmp_path, capsys, text, message, hint):
    study = write(tmp_path, text)
    assert main(["bench", str(study), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and message in err and hint in err, err
    assert not (tmp_path / "out" / "results.jsonl").exists()


def test_a_copy_of_the_example_studies_finds_its_data(tmp_path):
    """The examples name shipped data as package:PATH (hybridfab/data), so a copy works anywhere."""
    import shutil

    from hybridfab.benchmarks.study.spec import instance_specs, load_study

    root = Path(__file__).resolve().parents[1]
    shutil.copy(root / "examples" / "bench" / "smoke.toml", tmp_path / "smoke.toml")
    specs = instance_specs(load_study(tmp_path / "smoke.toml"))
    files = [s for s in specs if s.stage == "tsp" and "eil51" in s.name]
    assert files, [s.name for s in specs]


def test_a_missing_study_file_says_where_it_was_looked_for(tmp_path):
    from hybridfab.benchmarks.study.spec import instance_specs, load_study
    from hybridfab.errors import UserError

    for name, looked in (("../nope.tsp", "relative to the study file's folder"),
                         ("package:tsplib/nope.tsp", "in the data installed with hybridfab")):
        study = tmp_path / "s.toml"
        study.write_text(f'[study]\nname = "x"\n[[instances]]\nstage = "tsp"\nfiles = ["{name}"]\n'
                         '[[solvers]]\nstage = "tsp"\nname = "two_opt"\n')
        with pytest.raises(UserError, match=looked):
            instance_specs(load_study(study))

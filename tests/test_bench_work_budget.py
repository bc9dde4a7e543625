"""Work budgets: ``SolveOptions.work_limit`` per solver, and studies with ``budget = "work"``
that give the same rows on one process and on a Dask cluster of several workers."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from formulations.pack.problem import PackProblem
from formulations.tsp import TourProblem
from hybridfab.benchmarks.study.rows import comparable, plan_rows
from hybridfab.benchmarks.study.spec import load_study
from hybridfab.benchmarks.study.store import read_rows
from hybridfab.benchmarks.study.sweep import run_sweep
from solvers import InvalidOptions, SolveOptions, describe_all, get_solver

SMOKE = Path(__file__).resolve().parents[1] / "examples" / "bench" / "smoke.toml"


@pytest.mark.parametrize("bad", [0, -1, float("nan"), True, "10"])
def test_work_limit_must_be_positive(bad):
    with pytest.raises(InvalidOptions, match="work_limit"):
        SolveOptions(work_limit=bad)


def test_work_limit_is_additive_and_rounds_up():
    assert SolveOptions().work_limit is None and SolveOptions().work(7) == 7
    assert SolveOptions(work_limit=2.2).work(7) == 3
    assert SolveOptions.from_dict({"work_limit": 5}).to_dict()["work_limit"] == 5


def test_every_solver_with_a_loop_declares_its_work_unit():
    units = {(r["stage"], r["name"]): r["work_unit"] for r in describe_all()}
    for key in [("pack", "ga"), ("pack", "cpsat"), ("tsp", "two_opt"), ("tsp", "circuit"), ("tsp", "ga"),
                ("tsp", "mtz"), ("tsp", "routing"), ("orient", "sampled"), ("orient", "nelder_mead"),
                ("flatten", "arap"), ("flatten", "slim"), ("flatten", "spring"), ("flatten", "ipopt")]:
        assert units[key], key


def _pack() -> PackProblem:
    from hybridfab.benchmarks.study.gen_pack import random_rectangles

    return random_rectangles(3, n=5, min_mm=20, max_mm=50).problem


def test_ga_runs_exactly_its_work_limit_in_generations():
    res = get_solver("pack", "ga").solve(_pack(), SolveOptions(time_limit_s=60, work_limit=7, seed=1,
                                                               backend={"patience": 10_000}))
    assert res.stop_reason == "work_limit"
    assert res.extra["generations"] == 7 and len(res.extra["best_per_generation"]) == 7
    again = get_solver("pack", "ga").solve(_pack(), SolveOptions(time_limit_s=60, work_limit=7, seed=1,
                                                                 backend={"patience": 10_000}))
    assert again.objective == res.objective and again.extra == res.extra


def test_two_opt_kicks_and_history_do_not_depend_on_the_clock():
    pts = np.random.default_rng(0).random((60, 2)) * 100
    p = TourProblem(points=pts)
    a = get_solver("tsp", "two_opt").solve(p, SolveOptions(time_limit_s=60, work_limit=300))
    b = get_solver("tsp", "two_opt").solve(p, SolveOptions(time_limit_s=60, work_limit=300))
    assert a.stop_reason == b.stop_reason == "work_limit" and a.extra["kicks"] == 300
    assert [v for _, v in a.history] == [v for _, v in b.history] and a.objective == b.objective


def test_cpsat_work_limit_is_deterministic_time():
    pts = np.random.default_rng(1).random((40, 2)) * 1000
    res = get_solver("tsp", "circuit").solve(TourProblem(points=pts),
                                             SolveOptions(time_limit_s=60, work_limit=0.05))
    # stopped by its deterministic budget well before the clock, or proven within it
    assert res.stop_reason in ("work_limit", "proven"), res.stop_reason
    assert res.wall_time_s < 30


def test_work_budget_study_puts_work_limits_in_the_options(tmp_path):
    study = load_study(SMOKE)
    assert study.study.budget == "work"
    tasks = plan_rows(study)
    ga = [t for t in tasks if t.solver == "ga"]
    assert ga and all(t.options["work_limit"] == 20 for t in ga)
    # a solver entry without work_limit gets its class default (None: it runs to its own end)
    orient = [t for t in tasks if t.solver == "sampled"]
    assert orient and all(t.options["work_limit"] is None for t in orient)
    text = SMOKE.read_text().replace('budget = "work"', 'budget = "hours"')
    (tmp_path / "bad.toml").write_text(text.replace("../../tests/data", str(SMOKE.parents[2] / "tests/data")))
    from hybridfab.errors import UserError

    with pytest.raises(UserError, match="budget must be one of time, work"):
        load_study(tmp_path / "bad.toml")


@pytest.mark.slow
def test_smoke_study_same_rows_on_one_process_and_on_dask_workers(tmp_path):
    pytest.importorskip("dask.distributed", reason="dask.distributed not installed")
    one = run_sweep(SMOKE, tmp_path / "serial", executor="serial", quiet=True)
    two = run_sweep(SMOKE, tmp_path / "dask", executor="dask", workers=2, quiet=True)
    assert one.planned == one.ran == two.ran == 18 and one.errors == two.errors == 0
    a, b = read_rows(tmp_path / "serial")[0], read_rows(tmp_path / "dask")[0]
    assert all(r["budget"] == "work" and r["stop_reason"] != "time_limit" for r in a)
    ka = {r["key"]: comparable(r) for r in a}
    kb = {r["key"]: comparable(r) for r in b}
    assert ka.keys() == kb.keys()
    for k in ka:
        assert ka[k] == kb[k], (ka[k]["solver"], ka[k]["instance"])
    # the heuristics' time-limited counterparts are what differ: their work counts are in the rows
    ga = next(r for r in a if r["solver"] == "ga")
    assert ga["extra"]["generations"] == 20 and ga["stop_reason"] == "work_limit"


def test_comparable_drops_measured_times_only():
    row = {"key": "k", "objective": 3.0, "wall_time_s": 1.0, "history": [[0.1, 5.0], [0.5, 3.0]],
           "extra": {"generations": 7, "solver_time_s": 0.2, "lkh_wall_s": 0.3}}
    other = {**row, "wall_time_s": 9.0, "history": [[0.7, 5.0], [2.5, 3.0]],
             "extra": {"generations": 7, "solver_time_s": 4.0, "lkh_wall_s": 0.1}}
    assert comparable(row) == comparable(other)
    assert comparable(row)["history"] == [5.0, 3.0] and comparable(row)["extra"] == {"generations": 7}
    assert comparable(row) != comparable({**other, "objective": 3.5})
    assert comparable(row) != comparable({**other, "history": [[0.7, 5.0]]})
    assert comparable(row) != comparable({**other, "extra": {"generations": 8}})


def test_every_stage_has_a_solver_with_a_bound(capsys):
    from hybridfab.cli import main

    rows = describe_all()
    for stage in {r["stage"] for r in rows}:
        assert any(r["bound"] == "proven" for r in rows if r["stage"] == stage), stage
    assert main(["solvers", "--stage", "orient"]) == 0
    out = capsys.readouterr().out
    assert "bnb" in out and "bound proven" in out and "work limit in branch-and-bound nodes" in out

"""The benchmark harness and ``hybridfab bench``: rows straight from Results, references for
gaps, the four output files, stage discovery and bad input."""

import json
from pathlib import Path

import numpy as np
import pytest

from formulations.tsp import TourProblem
from hybridfab.benchmarks import stage_modules
from hybridfab.benchmarks.harness import Instance, references, run_benchmark, summarize, write_reports
from hybridfab.cli import main

DATA = Path(__file__).parent / "data" / "tsplib"
ROW_KEYS = {"stage", "instance", "solver", "seed", "status", "objective", "bound", "gap", "wall_time_s",
            "stop_reason", "history", "known_optimum", "options"}


def _instances():
    rng = np.random.default_rng(4)
    a = TourProblem(points=rng.random((9, 2)) * 100, name="a9")
    big = TourProblem(points=rng.random((301, 2)), name="big301")
    return [Instance("a9", a, size=9), Instance("known", a, known_optimum=1.0, size=9),
            Instance("big301", big, size=301)]


def test_rows_come_from_results_and_refusals_are_rows():
    insts = _instances()
    rows = run_benchmark("tsp", insts[:1] + insts[2:], ["dfj", "mtz"], time_limit_s=2, seeds=[0, 1])
    assert len(rows) == 2 * 2 * 2
    for r in rows:
        assert ROW_KEYS <= set(r) and r["stage"] == "tsp"
    small = [r for r in rows if r["instance"] == "a9"]
    assert all(r["status"] == "optimal" for r in small)
    assert {r["seed"] for r in small} == {0, 1}
    refused = [r for r in rows if r["instance"] == "big301" and r["solver"] == "mtz"]
    assert refused and all(r["status"] == "error" and r["stop_reason"] == "unsupported" for r in refused)
    assert "limited to 300 nodes" in refused[0]["message"]


def test_references_and_summary():
    rows = [
        {"instance": "k", "solver": "s", "status": "feasible", "objective": 12.0, "bound": None,
         "known_optimum": 10.0, "wall_time_s": 1.0, "stop_reason": "", "seed": 0},
        {"instance": "p", "solver": "s", "status": "optimal", "objective": 7.0, "bound": 7.0,
         "known_optimum": None, "wall_time_s": 2.0, "stop_reason": "proven", "seed": 0},
        {"instance": "b", "solver": "s", "status": "feasible", "objective": 9.0, "bound": 6.0,
         "known_optimum": None, "wall_time_s": 3.0, "stop_reason": "time_limit", "seed": 0},
        {"instance": "f", "solver": "s", "status": "feasible", "objective": 5.0, "bound": None,
         "known_optimum": None, "wall_time_s": 4.0, "stop_reason": "", "seed": 0},
    ]
    refs = references(rows)
    assert refs == {"k": (10.0, "known optimum"), "p": (7.0, "proven optimum"), "b": (6.0, "best bound"),
                    "f": (5.0, "best found")}
    gaps = {s["instance"]: s["gap_mean"] for s in summarize(rows)}
    assert gaps == {"k": pytest.approx(0.2), "p": 0.0, "b": pytest.approx(0.5), "f": 0.0}


def test_write_reports_files_and_jsonl_appends(tmp_path):
    insts = _instances()[:2]
    rows = run_benchmark("tsp", insts, ["circuit"], time_limit_s=2)
    paths = write_reports("tsp", rows, tmp_path)
    assert json.loads(paths["json"].read_text()) == json.loads(json.dumps(rows))
    md = paths["md"].read_text()
    assert "| a9 | 9 |" in md and "circuit" in md and "(known optimum)" in md
    assert paths["png"].stat().st_size > 1000 and paths["png"].read_bytes()[:4] == b"\x89PNG"
    write_reports("tsp", rows, tmp_path, plot=False)
    lines = paths["jsonl"].read_text().splitlines()
    assert len(lines) == 2 * len(rows) and json.loads(lines[0])["instance"] == "a9"


def test_stage_discovery():
    mods = stage_modules()
    assert "tsp" in mods and callable(mods["tsp"].load_instances)


def test_bench_command(tmp_path, capsys):
    out = tmp_path / "b"
    code = main(["bench", "tsp", "--instances", str(DATA / "berlin52.tsp"), "random:10:2",
                 "--solvers", "dfj,circuit", "--time-limit", "5", "--seeds", "2", "--out", str(out)])
    assert code == 0
    rows = json.loads((out / "tsp.json").read_text())
    assert len(rows) == 2 * 2 * 2
    berlin = [r for r in rows if r["instance"] == "berlin52"]
    assert all(r["objective"] == 7542 and r["known_optimum"] == 7542 for r in berlin)
    for name in ("tsp.md", "tsp.png", "results.jsonl"):
        assert (out / name).is_file()
    assert "tsp.md" in capsys.readouterr().out


def test_bench_open_paths(tmp_path):
    code = main(["bench", "tsp", "--instances", "random:8:1", "--solvers", "dfj", "--time-limit", "3",
                 "--open", "--no-plot", "--out", str(tmp_path)])
    assert code == 0
    row = json.loads((tmp_path / "tsp.json").read_text())[0]
    assert row["status"] == "optimal" and not (tmp_path / "tsp.png").exists()


@pytest.mark.parametrize("args, fragment", [
    (["bench", "nostage", "--instances", "random:5"], "unknown benchmark stage 'nostage'"),
    (["bench", "tsp", "--instances", "random:5", "--solvers", "nope"], "no solver 'nope'"),
    (["bench", "tsp", "--instances", "random:5", "--time-limit", "-2"], "positive number"),
    (["bench", "tsp", "--instances", "random:x"], "bad random instance"),
    (["bench", "tsp", "--instances", "random:5", "--seeds", "0"], "--seeds must be at least 1"),
])
def test_bench_bad_input(tmp_path, capsys, args, fragment):
    assert main(args + ["--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and fragment in err

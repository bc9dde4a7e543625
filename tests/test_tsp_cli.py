"""``hybridfab tsp``: JSON and text output, open paths, and one-line errors with exit code 2."""

import json
from pathlib import Path

import numpy as np
import pytest

from formulations.tsp.tsplib import read_tsplib
from hybridfab.cli import main
from hybridfab.commands.tsp import default_solver
from solvers import solvers_for

DATA = Path(__file__).parent / "data" / "tsplib"
BERLIN = str(DATA / "berlin52.tsp")


def run_json(capsys, *args):
    code = main(["tsp", *args, "--json"])
    out = capsys.readouterr().out
    return code, json.loads(out)


def test_json_output_is_a_valid_tour(capsys):
    code, d = run_json(capsys, BERLIN, "--solver", "dfj", "--time-limit", "30")
    assert code == 0
    assert {"solver", "status", "objective", "bound", "gap", "wall_time_s", "tour"} <= set(d)
    assert d["solver"] == "dfj" and d["status"] == "optimal"
    assert d["objective"] == 7542 and d["bound"] == 7542 and d["gap"] == 0
    p = read_tsplib(BERLIN)
    assert sorted(d["tour"]) == list(range(52)) and p.objective(d["tour"]) == d["objective"]
    assert d["wall_time_s"] < 30 + 2


def test_default_solver_and_status_strings(capsys):
    assert default_solver() in solvers_for("tsp")
    code, d = run_json(capsys, str(DATA / "eil51.tsp"), "--time-limit", "2", "--seed", "3")
    assert code == 0 and d["solver"] == default_solver()
    assert d["status"] in ("optimal", "feasible") and d["objective"] >= 426
    assert d["wall_time_s"] < 2 + 2


def test_open_path(capsys):
    code, d = run_json(capsys, BERLIN, "--solver", "circuit", "--open", "--time-limit", "20")
    assert code == 0 and d["closed"] is False and len(d["tour"]) == 52
    p = read_tsplib(BERLIN, closed=False)
    assert p.objective(d["tour"]) == d["objective"] < 7542  # a path is shorter than the tour


def test_text_output(capsys):
    assert main(["tsp", BERLIN, "--solver", "dfj"]) == 0
    out = capsys.readouterr().out
    for word in ("objective  7542", "bound      7542", "optimal", "time"):
        assert word in out


def _write(tmp_path, coords, name="t.tsp"):
    lines = ["NAME: t", "TYPE: TSP", f"DIMENSION: {len(coords)}", "EDGE_WEIGHT_TYPE: EUC_2D",
             "NODE_COORD_SECTION", *(f"{k + 1} {x} {y}" for k, (x, y) in enumerate(coords)), "EOF"]
    path = tmp_path / name
    path.write_text("\n".join(lines) + "\n")
    return str(path)


@pytest.mark.parametrize("case, fragment", [
    ("unknown_solver", "no solver 'nope' for stage 'tsp'; known:"),
    ("negative_time", "positive number of seconds"),
    ("nan_time", "positive number of seconds"),
    ("nan_coordinates", "not a finite number"),
    ("empty", "no DIMENSION line"),
    ("one_point", "at least 2 nodes"),
    ("malformed", "t.tsp:6: NODE_COORD_SECTION: expected 'id x y'"),
    ("missing", "no such file"),
    ("bad_dimension", "t.tsp:3: DIMENSION 'many' is not an integer"),
])
def test_bad_input_is_one_line_exit_2(tmp_path, capsys, case, fragment):
    good = _write(tmp_path, [(0, 0), (3, 4), (6, 0)])
    args = {
        "unknown_solver": [good, "--solver", "nope"],
        "negative_time": [good, "--time-limit", "-1"],
        "nan_time": [good, "--time-limit", "nan"],
        "nan_coordinates": [_write(tmp_path, [(0, 0), (np.nan, 4), (6, 0)], "nan.tsp")],
        "one_point": [_write(tmp_path, [(1, 1)], "one.tsp")],
        "missing": [str(tmp_path / "absent.tsp")],
    }.get(case)
    if case == "empty":
        (tmp_path / "t.tsp").write_text("")
        args = [str(tmp_path / "t.tsp")]
    elif case == "malformed":
        (tmp_path / "t.tsp").write_text("NAME: t\nTYPE: TSP\nDIMENSION: 2\nEDGE_WEIGHT_TYPE: EUC_2D\n"
                                        "NODE_COORD_SECTION\n1 0\n2 1 1\nEOF\n")
        args = [str(tmp_path / "t.tsp")]
    elif case == "bad_dimension":
        (tmp_path / "t.tsp").write_text("NAME: t\nTYPE: TSP\nDIMENSION: many\n")
        args = [str(tmp_path / "t.tsp")]
    code = main(["tsp", *args])
    err = capsys.readouterr().err
    assert code == 2
    assert err.count("\n") == 1 and err.startswith("hybridfab: error: ")
    assert fragment in err and "Traceback" not in err

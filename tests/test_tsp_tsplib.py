"""TSPLIB reader: the bundled instances, every metric and matrix format, optimum sources, and
one-line errors naming the file and line for malformed input."""

from pathlib import Path

import numpy as np
import pytest

from formulations.errors import InvalidProblem
from formulations.tsp.tsplib import parse_tsplib, read_tour, read_tsplib
from solvers import SolveOptions, Status, get_solver

DATA = Path(__file__).parent / "data" / "tsplib"
OPTIMA = {"eil51": 426, "berlin52": 7542, "pr76": 108159, "kroB100": 22141, "lin105": 14379,
          "ch130": 6110, "d198": 15780, "lin318": 42029, "pr439": 107217, "u724": 41910,
          "vm1084": 239297, "d1655": 62128}

# burma14 (TSPLIB, GEO, optimum 3323), small enough to inline
BURMA14 = """NAME: burma14
TYPE: TSP
COMMENT: 14-Staedte in Burma (Zaw Win)
DIMENSION: 14
EDGE_WEIGHT_TYPE: GEO
EDGE_WEIGHT_FORMAT: FUNCTION
DISPLAY_DATA_TYPE: COORD_DISPLAY
NODE_COORD_SECTION
   1  16.47       96.10
   2  16.47       94.44
   3  20.09       92.54
   4  22.39       93.37
   5  25.23       97.24
   6  22.00       96.05
   7  20.47       97.02
   8  17.20       96.29
   9  16.30       97.38
  10  14.05       98.12
  11  16.53       97.38
  12  21.52       95.59
  13  19.41       97.13
  14  20.09       94.55
EOF
"""


def write(tmp_path, text, name="x.tsp"):
    p = tmp_path / name
    p.write_text(text)
    return p


def coords_file(coords, ewt="EUC_2D", comment="test", extra=""):
    lines = ["NAME : t", f"COMMENT : {comment}", "TYPE : TSP", f"DIMENSION : {len(coords)}",
             f"EDGE_WEIGHT_TYPE : {ewt}", *([extra] if extra else []), "NODE_COORD_SECTION"]
    lines += [f"{k + 1} {x} {y}" for k, (x, y) in enumerate(coords)]
    return "\n".join(lines + ["EOF", ""])


@pytest.mark.parametrize("name", sorted(OPTIMA))
def test_bundled_instances_and_optima(name):
    p = read_tsplib(DATA / f"{name}.tsp")
    assert p.name == name and p.metric == "euc_2d" and p.closed
    assert p.n == int("".join(c for c in name if c.isdigit()))
    assert p.optimum == OPTIMA[name]


@pytest.mark.parametrize("tour", sorted(DATA.glob("*.opt.tour")), ids=lambda t: t.name)
def test_optimal_tours_have_the_optimal_length(tour):
    p = read_tsplib(DATA / tour.name.replace(".opt.tour", ".tsp"))
    t = read_tour(tour, p.n)
    assert p.violations(t) == [] and p.objective(t) == p.optimum


def test_open_path_has_no_known_optimum():
    p = read_tsplib(DATA / "eil51.tsp", closed=False, start=0)
    assert not p.closed and p.optimum is None and p.start == 0


def test_geo_burma14_optimum(tmp_path):
    p = read_tsplib(write(tmp_path, BURMA14))
    assert p.metric == "geo" and p.n == 14
    res = get_solver("tsp", "dfj").solve(p, SolveOptions(time_limit_s=20))
    assert res.status == Status.OPTIMAL and res.objective == 3323


def test_att_and_ceil_metrics(tmp_path):
    att = read_tsplib(write(tmp_path, coords_file([(0, 0), (10, 0)], "ATT")))
    # r = sqrt(100 / 10) = 3.16, nint -> 3 < r -> 4; closed tour of two nodes: 8
    assert att.objective([0, 1]) == 8
    ceil = read_tsplib(write(tmp_path, coords_file([(0, 0), (3, 4.1)], "CEIL_2D")))
    assert ceil.objective([0, 1]) == 12  # ceil(5.08) = 6, twice
    euc = read_tsplib(write(tmp_path, coords_file([(0, 0), (3, 4.4)], "EUC_2D")))
    assert euc.objective([0, 1]) == 10  # nint(5.33) = 5


M = np.array([[0, 3, 5, 9], [3, 0, 4, 7], [5, 4, 0, 2], [9, 7, 2, 0]], float)


def matrix_file(fmt, values, n=4, typ="TSP"):
    return "\n".join(["NAME: m", f"TYPE: {typ}", f"DIMENSION: {n}", "EDGE_WEIGHT_TYPE: EXPLICIT",
                      f"EDGE_WEIGHT_FORMAT: {fmt}", "EDGE_WEIGHT_SECTION", values, "EOF", ""])


@pytest.mark.parametrize("fmt, values", [
    ("FULL_MATRIX", "0 3 5 9\n3 0 4 7\n5 4 0 2\n9 7 2 0"),
    ("UPPER_ROW", "3 5 9\n4 7\n2"),
    ("LOWER_ROW", "3\n5 4\n9 7 2"),
    ("UPPER_DIAG_ROW", "0 3 5 9 0 4 7 0 2 0"),       # values may wrap across lines freely
    ("LOWER_DIAG_ROW", "0\n3 0\n5 4 0\n9 7 2 0"),
])
def test_explicit_formats(tmp_path, fmt, values):
    p = read_tsplib(write(tmp_path, matrix_file(fmt, values)))
    assert np.array_equal(p.matrix, M)


def test_explicit_asymmetric_full_matrix(tmp_path):
    p = read_tsplib(write(tmp_path, matrix_file("FULL_MATRIX", "0 1 9\n9 0 1\n1 9 0", 3, "ATSP")))
    assert p.objective([0, 1, 2]) == 3 and p.objective([0, 2, 1]) == 27


def test_optimum_from_sidecar_and_comment(tmp_path):
    f = write(tmp_path, coords_file([(0, 0), (1, 0), (1, 1)], comment="optimal tour length: 4"))
    assert read_tsplib(f).optimum == 4
    (tmp_path / "x.opt").write_text("5\n")
    assert read_tsplib(f).optimum == 5  # the sidecar wins over the comment


def test_tour_reader(tmp_path):
    good = write(tmp_path, "NAME: t\nTYPE: TOUR\nDIMENSION: 4\nTOUR_SECTION\n1 3\n2\n4\n-1\nEOF\n", "t.tour")
    assert read_tour(good).tolist() == [0, 2, 1, 3]
    with pytest.raises(InvalidProblem, match="DIMENSION 4 but the instance has 5"):
        read_tour(good, 5)
    dup = write(tmp_path, "NAME: t\nTYPE: TOUR\nDIMENSION: 3\nTOUR_SECTION\n1\n2\n2\n-1\n", "d.tour")
    with pytest.raises(InvalidProblem, match=r"d\.tour:7: TOUR_SECTION lists 3 ids \(2 distinct\)"):
        read_tour(dup)
    unterminated = write(tmp_path, "TYPE: TOUR\nDIMENSION: 2\nTOUR_SECTION\n1\n2\nEOF\n", "u.tour")
    with pytest.raises(InvalidProblem, match="does not end with -1"):
        read_tour(unterminated)


GOOD = coords_file([(0, 0), (1, 0), (1, 1)]).splitlines()


@pytest.mark.parametrize("lines, line_no, message", [
    (GOOD[:3] + GOOD[4:], None, "DIMENSION"),                              # no DIMENSION line
    (GOOD[:8] + ["3 abc 0"] + GOOD[9:], 9, "'abc' is not a number"),
    (GOOD[:8] + ["3 nan 0"] + GOOD[9:], 9, "not a finite number"),
    (GOOD[:8] + ["3 1"] + GOOD[9:], 9, "expected 'id x y'"),
    (GOOD[:8] + ["7 1 0"] + GOOD[9:], 9, "outside 1..3"),
    (GOOD[:8] + ["1 1 0"] + GOOD[9:], 9, "appears twice"),
    (GOOD[:8] + GOOD[9:], 9, "has 2 of 3 nodes"),
    (GOOD[:1] + ["SIZE : 3"] + GOOD[1:], 2, "unknown keyword 'SIZE'"),
    (GOOD[:4] + ["EDGE_WEIGHT_TYPE : MAN_2D"] + GOOD[5:], None, "MAN_2D is not supported"),
    (GOOD[:3] + ["DIMENSION : 1"] + GOOD[4:], 4, "at least 2 nodes"),
    (GOOD[:3] + ["DIMENSION : three"] + GOOD[4:], 4, "not an integer"),
    (GOOD[:1] + ["this is not a header"] + GOOD[1:], 2, "expected 'KEY : VALUE'"),
    (GOOD[:2] + ["TYPE : CVRP"] + GOOD[3:], None, "TYPE CVRP is not a TSP instance"),
    ([], None, "DIMENSION"),                                                # empty file
])
def test_malformed_files_name_file_and_line(tmp_path, lines, line_no, message):
    path = write(tmp_path, "\n".join(lines) + "\n")
    with pytest.raises(InvalidProblem) as err:
        read_tsplib(path)
    text = str(err.value)
    assert "\n" not in text and message in text
    assert text.startswith(f"{path}:{line_no}:" if line_no else f"{path}:")


def test_matrix_with_too_many_values(tmp_path):
    path = write(tmp_path, matrix_file("UPPER_ROW", "3 5 9\n4 7\n2 8"))
    with pytest.raises(InvalidProblem, match=r"x\.tsp:9: EDGE_WEIGHT_SECTION has more than 6 values"):
        read_tsplib(path)


def test_missing_and_binary_files(tmp_path):
    with pytest.raises(InvalidProblem, match="no such file"):
        read_tsplib(tmp_path / "absent.tsp")
    bad = tmp_path / "bin.tsp"
    bad.write_bytes(b"\xff\xfe\x00\x01")
    with pytest.raises(InvalidProblem, match="cannot read it as a text file"):
        read_tsplib(bad)


def test_parse_keeps_header_fields():
    d = parse_tsplib(DATA / "berlin52.tsp")
    assert d.dimension == 52 and d.edge_weight_type == "EUC_2D" and "Berlin" in d.comment
    assert d.coords.shape == (52, 2) and d.coords[0].tolist() == [565.0, 575.0]

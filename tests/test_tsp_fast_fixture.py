"""The fast evaluator's tours are a pure function of the matrix, and faster kernels must keep
them: tours of asymmetric, Euclidean and tie-heavy matrices (closed, open, fixed start and end)
compared with those the straightforward local search (a full 2-opt and Or-opt scan after every
move) gave, stored once in tests/data/tsp/fast_tours.json."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from formulations.tsp.fast import shortest_tour

FIXTURE = Path(__file__).parent / "data" / "tsp" / "fast_tours.json"

KINDS = ("uniform", "euclid", "ties", "manhattan", "band")
#: (seed, n, kind, mode): mode 0 closed, 1 open, 2 open from node 0, 3 open from 0 to n - 1
CASES = [(s, n, KINDS[s % len(KINDS)], s % 4) for s, n in enumerate(
    [13, 14, 17, 20, 23, 26, 30, 33, 38, 41, 45, 52, 57, 60, 64, 71, 77, 83, 90, 96, 101, 102, 110, 118,
     15, 19, 25, 31, 44, 58, 66, 79, 88, 102, 120, 16, 27, 35, 49, 73])]


def case_matrix(seed: int, n: int, kind: str, mode: int):
    rng = np.random.default_rng(seed)
    if kind == "uniform":
        D = rng.random((n, n))
    elif kind == "euclid":
        P = rng.random((n, 2)) * 100
        D = np.linalg.norm(P[:, None] - P[None], axis=2)
    elif kind == "ties":
        D = rng.integers(0, 4, (n, n)).astype(float)
    elif kind == "manhattan":
        P = rng.integers(0, 6, (n, 2)).astype(float)
        D = np.abs(P[:, None] - P[None]).sum(axis=2)
    else:   # the sequencer's kind: from block ends to block starts, rest-to-rest-like costs
        ends = rng.random((n, 2)) * 300
        starts = ends + rng.normal(0, 5, (n, 2))
        D = np.sqrt(np.linalg.norm(ends[:, None] - starts[None], axis=2)) * 0.1 + 0.3
    np.fill_diagonal(D, 0.0)
    kw = [dict(closed=True), dict(closed=False), dict(closed=False, start=0),
          dict(closed=False, start=0, end=n - 1)][mode]
    return D, kw


@pytest.mark.parametrize("k", range(len(CASES)))
def test_tours_equal_the_full_scan_search(k):
    ref = json.loads(FIXTURE.read_text())[k]
    assert tuple(ref["case"]) == CASES[k]
    D, kw = case_matrix(*CASES[k])
    tour, length = shortest_tour(D, **kw)
    assert [int(x) for x in tour] == ref["tour"]
    assert length == ref["length"]

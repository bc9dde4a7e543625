"""The TSP formulations: objective, violations, metrics, bad input."""

import math

import numpy as np
import pytest

from formulations.errors import InvalidProblem
from formulations.tsp import ItemOrder, OrderProblem, TourProblem
from formulations.tsp.metrics import att, ceil_2d, euc_2d

SQUARE = np.array([[0, 0], [3, 0], [3, 4], [0, 4]], float)


def test_closed_and_open_lengths():
    assert TourProblem(points=SQUARE).objective([0, 1, 2, 3]) == 14
    assert TourProblem(points=SQUARE, closed=False).objective([0, 1, 2, 3]) == 10
    assert TourProblem(points=SQUARE).objective([0, 2, 1, 3]) == 10 + 8
    assert TourProblem(points=SQUARE, metric="chebyshev").objective([0, 2, 1, 3]) == 4 + 4 + 4 + 4
    assert TourProblem(points=SQUARE, metric="manhattan").objective([0, 2, 1, 3]) == 7 + 4 + 7 + 4


def test_callable_metric_and_matrix():
    p = TourProblem(points=SQUARE, metric=lambda a, b: 1.0)
    assert p.objective([3, 2, 1, 0]) == 4
    m = TourProblem(matrix=np.array([[0, 1, 9], [1, 0, 2], [9, 2, 0]]))
    assert m.objective([0, 1, 2]) == 12 and m.integer_costs


def test_violations():
    p = TourProblem(points=SQUARE, closed=False, start=0, end=3)
    assert p.violations([0, 1, 2, 3]) == []
    assert p.violations([1, 0, 2, 3])
    assert p.violations([0, 1, 2]) and p.violations([0, 1, 1, 3]) and p.violations([0, 1, 2, 9])


def test_problem_is_frozen():
    p = TourProblem(points=SQUARE)
    with pytest.raises(ValueError):
        p.points[0, 0] = 5


@pytest.mark.parametrize("kw,msg", [
    (dict(points=[[0, 0]]), "at least 2"),
    (dict(points=np.zeros((0, 2))), "at least 2"),
    (dict(points=[[0, 0], [np.nan, 1]]), "NaN"),
    (dict(points=SQUARE, metric="hamming"), "unknown metric"),
    (dict(points=SQUARE, closed=True, end=2), "closed tour"),
    (dict(matrix=np.zeros((2, 3))), "square"),
    (dict(), "either points"),
])
def test_bad_instances(kw, msg):
    with pytest.raises(InvalidProblem, match=msg):
        TourProblem(**kw)


def test_tsplib_metrics():
    assert euc_2d([0, 0], [1.5, 0]) == 2 and euc_2d([0, 0], [1.49, 0]) == 1
    assert ceil_2d([0, 0], [1.01, 0]) == 2
    # att: r = sqrt(100/10)=3.162 -> t=3 < r -> 4
    assert att([0, 0], [10, 0]) == 4


def test_order_problem():
    starts = np.array([[0, 0], [10, 0]], float)
    ends = np.array([[1, 0], [11, 0]], float)
    p = OrderProblem(starts, ends, reversible=[True, False], origin=[0, 0])
    fwd = ItemOrder(np.array([0, 1]), np.array([False, False]))
    assert p.objective(fwd) == 9
    rev = ItemOrder(np.array([1, 0]), np.array([True, False]))
    assert p.violations(rev)  # item 1 is not reversible
    ok = ItemOrder(np.array([0, 1]), np.array([True, False]))
    assert p.violations(ok) == [] and math.isclose(p.objective(ok), 1 + 10)

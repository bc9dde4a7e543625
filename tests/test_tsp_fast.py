"""formulations.tsp.fast: Held-Karp against brute force, shortest_tour validity and optimality."""

import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from formulations.errors import InvalidProblem
from formulations.tsp.fast import EXACT_MAX_N, shortest_tour, tour_length


def _euclid(pts):
    return np.sqrt(((pts[:, None, :] - pts[None, :, :]) ** 2).sum(-1))


def _brute(D, closed, start, end):
    """Shortest tour/path by enumerating every permutation (n <= 8)."""
    n = D.shape[0]
    best = np.inf
    for perm in itertools.permutations(range(n)):
        if closed and perm[0] != (0 if start is None else start):
            continue
        if start is not None and perm[0] != start:
            continue
        if end is not None and perm[-1] != end:
            continue
        best = min(best, tour_length(D, perm, closed))
    return best


@st.composite
def instances(draw, min_n=2, max_n=8):
    n = draw(st.integers(min_n, max_n))
    seed = draw(st.integers(0, 2**31 - 1))
    rng = np.random.default_rng(seed)
    asym = draw(st.booleans())
    D = rng.random((n, n)) * 100 if asym else _euclid(rng.random((n, 2)) * 100)
    np.fill_diagonal(D, 0.0)
    closed = draw(st.booleans())
    start = draw(st.one_of(st.none(), st.integers(0, n - 1)))
    end = None
    if not closed:
        end = draw(st.one_of(st.none(), st.integers(0, n - 1)))
        if end == start:
            end = None
    return D, closed, start, end


def _check_valid(tour, n, closed, start, end):
    assert sorted(tour.tolist()) == list(range(n))
    if start is not None:
        assert tour[0] == start
    if end is not None:
        assert tour[-1] == end


@settings(max_examples=60, deadline=None)
@given(instances())
def test_held_karp_equals_brute_force(inst):
    D, closed, start, end = inst
    tour, length = shortest_tour(D, closed=closed, start=start, end=end)
    _check_valid(tour, D.shape[0], closed, start, end)
    assert length == pytest.approx(tour_length(D, tour, closed))
    assert length == pytest.approx(_brute(D, closed, start, end), rel=1e-12, abs=1e-9)


@pytest.mark.parametrize("closed", [True, False])
def test_exact_up_to_twelve_matches_dp_with_other_labelling(closed):
    # relabelling the nodes must not change the optimal length (n = 12, the exact limit)
    rng = np.random.default_rng(3)
    D = _euclid(rng.random((EXACT_MAX_N, 2)) * 100)
    perm = rng.permutation(EXACT_MAX_N)
    _, a = shortest_tour(D, closed=closed)
    _, b = shortest_tour(D[np.ix_(perm, perm)], closed=closed)
    assert a == pytest.approx(b)


@pytest.mark.parametrize("n", [13, 16, 30, 60])
@pytest.mark.parametrize("closed,start,end", [(True, None, None), (True, 5, None), (False, None, None),
                                              (False, 2, None), (False, None, 7), (False, 3, 9)])
def test_heuristic_valid_beyond_exact(n, closed, start, end):
    rng = np.random.default_rng(n)
    D = _euclid(rng.random((n, 2)) * 100)
    tour, length = shortest_tour(D, closed=closed, start=start, end=end)
    _check_valid(tour, n, closed, start, end)
    assert length == pytest.approx(tour_length(D, tour, closed))
    # deterministic: the same matrix gives the same answer
    assert shortest_tour(D, closed=closed, start=start, end=end)[1] == length


def test_heuristic_close_to_optimal_at_thirteen():
    # at n = 13 the exact DP is still cheap: compare the heuristic branch against it
    from formulations.tsp import fast

    rng = np.random.default_rng(0)
    gaps = []
    for _ in range(20):
        D = _euclid(rng.random((13, 2)) * 100)
        t = fast._heuristic(D, True, 0, -1)
        opt = tour_length(D, fast._exact(D, True, 0, -1), True)
        gaps.append(tour_length(D, t, True) / opt - 1)
    assert min(gaps) >= -1e-12
    assert np.mean(gaps) < 0.005


def test_asymmetric_heuristic_deltas_are_exact():
    rng = np.random.default_rng(5)
    D = rng.random((20, 20)) * 10
    tour, length = shortest_tour(D, closed=True)
    assert length == pytest.approx(tour_length(D, tour, True))
    assert length <= tour_length(D, np.arange(20), True)


def test_small_and_bad_inputs():
    assert shortest_tour(np.zeros((1, 1)))[0].tolist() == [0]
    tour, length = shortest_tour(np.array([[0, 2.0], [3.0, 0]]), closed=False, start=1, end=0)
    assert tour.tolist() == [1, 0] and length == 3.0
    with pytest.raises(InvalidProblem):
        shortest_tour(np.zeros((3, 2)))
    with pytest.raises(InvalidProblem):
        shortest_tour(np.full((3, 3), np.nan))
    with pytest.raises(InvalidProblem):
        shortest_tour(np.zeros((3, 3)), closed=True, end=1)
    with pytest.raises(InvalidProblem):
        shortest_tour(np.zeros((3, 3)), start=4)

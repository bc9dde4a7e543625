"""Costs of a placement: the tour over rectangle centres (thesis eq. 3-8..3-14) and its metrics.

A pack cost is any callable ``cost(problem, centres) -> float``. The built-in one is
:class:`TourCost`: the shortest closed tour over the centres (``formulations.tsp.fast``: exact
Held-Karp up to 12 parts, a deterministic heuristic beyond) under a metric:

``"euclidean"``, ``"manhattan"``, ``"chebyshev"``
    distances in mm;
:class:`TransitionTime` (or ``"time"`` with the default limits)
    the rest-to-rest move time of a gantry whose axes each follow a trapezoid velocity profile
    with their own maximum speed and acceleration, the move ending when the slowest axis
    arrives (max over axes), in seconds -- the thesis closed form (eq. 3-15..3-20) per axis
    with zero entry and exit speed (a travel starts and ends at rest
    because the retraction forces a stop);
a callable ``metric(a, b) -> float`` between two points.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from formulations.errors import InvalidProblem
from formulations.tsp.fast import EXACT_MAX_N, shortest_tour
from formulations.tsp.metrics import METRICS

METRIC_NAMES = ("euclidean", "manhattan", "chebyshev", "time")


def axis_move_time_s(d_mm, v_max_mm_s: float, a_max_mm_s2: float):
    """Rest-to-rest time along one axis: a triangle below ``v^2/a``, else a trapezoid."""
    d = np.abs(np.asarray(d_mm, dtype=float))
    d_full = v_max_mm_s ** 2 / a_max_mm_s2   # distance to reach full speed and stop again
    tri = 2.0 * np.sqrt(d / a_max_mm_s2)
    trap = d / v_max_mm_s + v_max_mm_s / a_max_mm_s2
    return np.where(d <= d_full, tri, trap)


@dataclass(frozen=True)
class TransitionTime:
    """Gantry move time between two bed points, max over the X and Y trapezoid times (s)."""

    v_max_mm_s: tuple[float, float] = (150.0, 150.0)
    a_max_mm_s2: tuple[float, float] = (1500.0, 1500.0)

    def __post_init__(self):
        for v in (*self.v_max_mm_s, *self.a_max_mm_s2):
            if not (np.isfinite(v) and v > 0):
                raise InvalidProblem(f"transition time needs positive speeds and accelerations, got {v}")

    @property
    def __name__(self) -> str:
        return "time"

    def __call__(self, a, b):
        d = np.abs(np.asarray(a, float) - np.asarray(b, float))
        tx = axis_move_time_s(d[..., 0], self.v_max_mm_s[0], self.a_max_mm_s2[0])
        ty = axis_move_time_s(d[..., 1], self.v_max_mm_s[1], self.a_max_mm_s2[1])
        return np.maximum(tx, ty)

    def of_linf(self, d_mm):
        """A lower bound of the time of any move whose L-infinity length is at least ``d_mm``."""
        return np.minimum(axis_move_time_s(d_mm, self.v_max_mm_s[0], self.a_max_mm_s2[0]),
                          axis_move_time_s(d_mm, self.v_max_mm_s[1], self.a_max_mm_s2[1]))


Metric = str | TransitionTime | Callable


def metric_matrix(metric: Metric, pts) -> np.ndarray:
    """(n, n) costs between the rows of ``pts : (n, 2)``."""
    p = np.asarray(pts, dtype=float)
    if isinstance(metric, str) and metric in METRIC_NAMES[:3]:
        return METRICS[metric](p[:, None, :], p[None, :, :])     # the tsp stage's one metric table
    if metric == "time":
        metric = TransitionTime()
    if isinstance(metric, TransitionTime):
        return metric(p[:, None, :], p[None, :, :])
    if callable(metric):
        n = len(p)
        return np.array([[0.0 if i == j else float(metric(p[i], p[j])) for j in range(n)]
                         for i in range(n)])
    raise InvalidProblem(f"unknown metric {metric!r}; known: {list(METRIC_NAMES)} or a callable")


def check_metric(metric: Metric) -> None:
    if isinstance(metric, str) and metric not in METRIC_NAMES:
        raise InvalidProblem(f"unknown metric {metric!r}; known: {list(METRIC_NAMES)} or a callable")
    if not isinstance(metric, str) and not callable(metric):
        raise InvalidProblem(f"a metric must be a name or a callable, got {type(metric).__name__}")


def metric_name(metric: Metric) -> str:
    if isinstance(metric, str):
        return metric
    return getattr(metric, "__name__", type(metric).__name__)


@dataclass(frozen=True)
class TourCost:
    """Length (or time) of the shortest closed tour over the rectangle centres."""

    metric: Metric = "euclidean"
    closed: bool = True

    def __post_init__(self):
        check_metric(self.metric)

    @property
    def __name__(self) -> str:
        return f"tour[{metric_name(self.metric)}]"

    def matrix(self, centres) -> np.ndarray:
        return metric_matrix(self.metric, centres)

    def tour(self, centres) -> tuple[np.ndarray, float]:
        """(order of the centres, its length) -- the tour the objective prices."""
        c = np.asarray(centres, dtype=float)
        if len(c) < 2:
            return np.arange(len(c)), 0.0
        return shortest_tour(self.matrix(c), closed=self.closed)

    def __call__(self, problem, centres) -> float:
        return float(self.tour(centres)[1])

    def separation_cost(self, lb_linf_mm: np.ndarray) -> np.ndarray | None:
        """Least cost of an arc between centres at least ``lb`` apart in L-infinity, or None when
        the metric gives no such bound (callables)."""
        if self.metric in ("euclidean", "manhattan", "chebyshev"):
            return lb_linf_mm   # all three dominate L-infinity
        if self.metric == "time":
            return TransitionTime().of_linf(lb_linf_mm)
        if isinstance(self.metric, TransitionTime):
            return self.metric.of_linf(lb_linf_mm)
        return None


def tour_lower_bound(L: np.ndarray, closed: bool = True) -> float:
    """A proven lower bound of every tour's length under arc costs ``>= L`` (symmetric).

    n <= 12: the optimal tour over ``L`` (Held-Karp). Beyond: the best 1-tree bound (a spanning
    tree of the other nodes plus the two cheapest arcs of the removed one), for an open path the
    spanning tree itself.
    """
    from scipy.sparse.csgraph import minimum_spanning_tree

    L = np.asarray(L, dtype=float)
    n = len(L)
    if n < 2:
        return 0.0
    if n <= EXACT_MAX_N:
        return float(shortest_tour(L, closed=closed)[1])
    # scipy treats zeros as missing edges: lift by a tiny epsilon and take it back
    eps = 1e-12
    if not closed:
        return float(minimum_spanning_tree(L + eps).sum()) - eps * (n - 1)
    best = 0.0
    for r in range(n):
        keep = np.r_[0:r, r + 1:n]
        mst = float(minimum_spanning_tree(L[np.ix_(keep, keep)] + eps).sum()) - eps * (n - 2)
        two = np.sort(L[r, keep])[:2].sum()
        best = max(best, mst + float(two))
    return best

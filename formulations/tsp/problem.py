"""The TSP stage: visit points once (thesis eq. 3-8..3-14), and order two-ended items.

Two formulations share the stage name ``tsp``:

:class:`TourProblem`
    points (2D or 3D) or an explicit distance matrix; a closed tour or an open path with an
    optional fixed start and/or end; metric ``euclidean``, ``manhattan``, ``chebyshev``, a
    TSPLIB metric (``euc_2d``, ``ceil_2d``, ``att``, ``geo``) or any callable
    ``cost(a, b) -> float`` between two points.
    Solution: ``tour : (n,) int`` -- every node index once, in visiting order, the first not
    repeated at the end.

:class:`OrderProblem`
    items with a start and an end point (polylines, print blocks), each optionally reversible;
    minimise the connecting (pen-up) travel, optionally from an ``origin`` and back to a
    ``finish`` point. Solution: :class:`ItemOrder`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np

from formulations.base import frozen_array
from formulations.errors import InvalidProblem
from formulations.tsp.metrics import INTEGER_METRICS, METRICS

Metric = str | Callable[[np.ndarray, np.ndarray], float]

#: beyond this many nodes a full distance matrix is refused (memory n^2 * 8 bytes)
MAX_MATRIX_NODES = 6000


def _check_metric(metric: Metric) -> None:
    if callable(metric):
        return
    if metric not in METRICS:
        raise InvalidProblem(f"unknown metric {metric!r}; known: {sorted(METRICS)} or a callable")


def _pair_costs(points: np.ndarray, metric: Metric, i, j) -> np.ndarray:
    i = np.asarray(i, dtype=np.int64)
    j = np.asarray(j, dtype=np.int64)
    if callable(metric):
        flat_i, flat_j = i.ravel(), j.ravel()
        out = np.fromiter((metric(points[a], points[b]) for a, b in zip(flat_i, flat_j)),
                          dtype=float, count=flat_i.size)
        return out.reshape(i.shape)
    return METRICS[metric](points[i], points[j])


@dataclass(frozen=True)
class TourProblem:
    """Visit every node once.

    points : (n, d) float, d in {2, 3} -- coordinates (mm or the instance's unit); or None
    matrix : (n, n) float -- explicit costs (need not be symmetric); or None
    metric : str or callable(a, b) -> float -- used with ``points``
    closed : bool -- True: a tour back to the first node; False: an open path
    start, end : int or None -- fixed first / last node (an open path's ends; for a closed
        tour ``start`` only fixes where the listing begins)
    """

    stage: ClassVar[str] = "tsp"

    points: np.ndarray | None = None
    matrix: np.ndarray | None = None
    metric: Metric = "euclidean"
    closed: bool = True
    start: int | None = None
    end: int | None = None
    name: str = ""
    optimum: float | None = field(default=None, compare=False)  # known optimum, for reports

    def __post_init__(self):
        if (self.points is None) == (self.matrix is None):
            raise InvalidProblem("give either points or a distance matrix (exactly one)")
        if self.points is not None:
            pts = frozen_array(self.points, float, 2, "points")
            if pts.shape[1] not in (2, 3):
                raise InvalidProblem(f"points must be 2D or 3D, got {pts.shape[1]} columns")
            object.__setattr__(self, "points", pts)
            _check_metric(self.metric)
        else:
            m = frozen_array(self.matrix, float, 2, "distance matrix")
            if m.shape[0] != m.shape[1]:
                raise InvalidProblem(f"distance matrix must be square, got shape {m.shape}")
            object.__setattr__(self, "matrix", m)
        n = self.n
        if n < 2:
            raise InvalidProblem(f"a TSP instance needs at least 2 nodes, got {n}")
        for label in ("start", "end"):
            v = getattr(self, label)
            if v is not None and not (0 <= int(v) < n):
                raise InvalidProblem(f"{label} node {v} is outside 0..{n - 1}")
        if self.closed and self.end is not None:
            raise InvalidProblem("a closed tour has no fixed end; use closed=False for a path")
        if self.start is not None and self.end is not None and self.start == self.end:
            raise InvalidProblem("an open path cannot start and end at the same node")

    # -- data -------------------------------------------------------------------------------
    @property
    def n(self) -> int:
        return int(self.points.shape[0] if self.points is not None else self.matrix.shape[0])

    @property
    def integer_costs(self) -> bool:
        if self.matrix is not None:
            return bool(np.all(self.matrix == np.round(self.matrix)))
        return isinstance(self.metric, str) and self.metric in INTEGER_METRICS

    @property
    def metric_name(self) -> str:
        if self.matrix is not None:
            return "matrix"
        return self.metric if isinstance(self.metric, str) else getattr(
            self.metric, "__name__", "callable")

    @property
    def cost(self):
        """The tour's cost: the explicit ``matrix``, else the ``metric`` (a name or a callable),
        as every problem's ``cost``; :meth:`pair_cost` evaluates it between nodes."""
        return self.matrix if self.matrix is not None else self.metric

    def cost_kind(self) -> str:
        """The metric's name (``"matrix"`` for explicit costs), or ``"callable"`` for a function."""
        if self.matrix is not None:
            return "matrix"
        return self.metric if isinstance(self.metric, str) else "callable"

    def pair_cost(self, i, j) -> np.ndarray:
        """Costs of the arcs i -> j (arrays of node indices, broadcast together)."""
        if self.matrix is not None:
            return self.matrix[np.asarray(i), np.asarray(j)]
        return _pair_costs(self.points, self.metric, *np.broadcast_arrays(i, j))

    def dist_matrix(self) -> np.ndarray:
        """The full (n, n) cost matrix; refused beyond ``MAX_MATRIX_NODES`` nodes."""
        if self.matrix is not None:
            return self.matrix
        n = self.n
        if n > MAX_MATRIX_NODES:
            raise InvalidProblem(f"{n} nodes is too many for a full distance matrix "
                                 f"(limit {MAX_MATRIX_NODES}); use a neighbour-list solver")
        idx = np.arange(n)
        return self.pair_cost(idx[:, None], idx[None, :])

    # -- evaluation ---------------------------------------------------------------------------
    def arcs(self, tour) -> tuple[np.ndarray, np.ndarray]:
        t = np.asarray(tour, dtype=np.int64)
        if self.closed:
            return t, np.roll(t, -1)
        return t[:-1], t[1:]

    def objective(self, tour) -> float:
        """Tour (or path) length in the instance's own metric."""
        i, j = self.arcs(tour)
        return float(np.sum(self.pair_cost(i, j)))

    def violations(self, tour) -> list[str]:
        try:
            t = np.asarray(tour)
        except Exception:
            return ["the tour is not an array of node indices"]
        out = []
        if t.ndim != 1:
            return [f"the tour must be 1-D, got shape {t.shape}"]
        if t.dtype.kind not in "iu":
            if t.size and not np.all(t == np.round(t)):
                return ["the tour holds non-integer node indices"]
            t = t.astype(np.int64)
        n = self.n
        if t.size != n:
            out.append(f"the tour has {t.size} entries for {n} nodes")
        if t.size and (t.min() < 0 or t.max() >= n):
            out.append("the tour names a node outside 0..n-1")
            return out
        seen = np.bincount(t, minlength=n)
        if np.any(seen == 0):
            out.append(f"{int(np.sum(seen == 0))} node(s) never visited, e.g. {int(np.argmin(seen))}")
        if np.any(seen > 1):
            out.append(f"{int(np.sum(seen > 1))} node(s) visited twice, e.g. {int(np.argmax(seen))}")
        if self.start is not None and t.size and t[0] != self.start:
            out.append(f"the tour must start at node {self.start}, starts at {int(t[0])}")
        if self.end is not None and t.size and t[-1] != self.end:
            out.append(f"the path must end at node {self.end}, ends at {int(t[-1])}")
        return out


@dataclass(frozen=True)
class ItemOrder:
    """An order of two-ended items: ``order[k]`` is the k-th item visited, entered at its end
    when ``reversed[k]`` is True (it is then traversed end -> start)."""

    order: np.ndarray
    reversed: np.ndarray

    def to_dict(self) -> dict:
        return {"order": np.asarray(self.order).tolist(),
                "reversed": np.asarray(self.reversed, dtype=bool).tolist()}


@dataclass(frozen=True)
class OrderProblem:
    """Order items with two ends to minimise connecting travel.

    starts, ends : (n, d) float -- each item's start and end point (equal for a closed loop)
    reversible : bool or (n,) bool -- which items may be traversed backwards
    metric : str or callable -- as in :class:`TourProblem`
    origin : (d,) float or None -- where the tool is before the first item
    finish : (d,) float or None -- where it must go after the last item
    """

    stage: ClassVar[str] = "tsp"

    starts: np.ndarray
    ends: np.ndarray
    reversible: bool | np.ndarray = True
    metric: Metric = "euclidean"
    origin: np.ndarray | None = None
    finish: np.ndarray | None = None
    name: str = ""

    def __post_init__(self):
        s = frozen_array(self.starts, float, 2, "item starts")
        e = frozen_array(self.ends, float, 2, "item ends")
        if s.shape != e.shape:
            raise InvalidProblem(f"starts {s.shape} and ends {e.shape} differ in shape")
        if s.shape[0] < 1:
            raise InvalidProblem("an ordering needs at least one item")
        if s.shape[1] not in (2, 3):
            raise InvalidProblem(f"item points must be 2D or 3D, got {s.shape[1]} columns")
        object.__setattr__(self, "starts", s)
        object.__setattr__(self, "ends", e)
        rev = np.broadcast_to(np.asarray(self.reversible, dtype=bool), (s.shape[0],)).copy()
        rev.setflags(write=False)
        object.__setattr__(self, "reversible", rev)
        for label in ("origin", "finish"):
            v = getattr(self, label)
            if v is not None:
                a = frozen_array(v, float, 1, label)
                if a.shape[0] != s.shape[1]:
                    raise InvalidProblem(f"{label} has {a.shape[0]} coordinates, items have {s.shape[1]}")
                object.__setattr__(self, label, a)
        _check_metric(self.metric)

    @property
    def n(self) -> int:
        return int(self.starts.shape[0])

    @property
    def cost(self):
        """The cost between two points: the metric (a name or a callable)."""
        return self.metric

    def cost_kind(self) -> str:
        """The metric's name, or ``"callable"`` for a function."""
        return self.metric if isinstance(self.metric, str) else "callable"

    def dist(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        a = np.asarray(a, float)
        b = np.asarray(b, float)
        if callable(self.metric):
            a2, b2 = np.broadcast_arrays(np.atleast_2d(a), np.atleast_2d(b))
            out = np.array([self.metric(x, y) for x, y in zip(a2, b2)], dtype=float)
            return out.reshape(np.broadcast_shapes(a.shape, b.shape)[:-1])
        return METRICS[self.metric](a, b)

    def entry_exit(self, sol: ItemOrder) -> tuple[np.ndarray, np.ndarray]:
        """Entry and exit points of the items in visiting order, each (n, d)."""
        o = np.asarray(sol.order, dtype=np.int64)
        r = np.asarray(sol.reversed, dtype=bool)[:, None]
        entry = np.where(r, self.ends[o], self.starts[o])
        exit_ = np.where(r, self.starts[o], self.ends[o])
        return entry, exit_

    def objective(self, sol: ItemOrder) -> float:
        """Connecting travel: origin -> first entry, each exit -> next entry, last exit -> finish."""
        entry, exit_ = self.entry_exit(sol)
        total = float(np.sum(self.dist(exit_[:-1], entry[1:]))) if self.n > 1 else 0.0
        if self.origin is not None:
            total += float(self.dist(self.origin, entry[0]))
        if self.finish is not None:
            total += float(self.dist(exit_[-1], self.finish))
        return total

    def violations(self, sol) -> list[str]:
        if not isinstance(sol, ItemOrder):
            return [f"the solution must be an ItemOrder, got {type(sol).__name__}"]
        o = np.asarray(sol.order)
        r = np.asarray(sol.reversed)
        out = []
        if o.shape != (self.n,) or r.shape != (self.n,):
            return [f"order and reversed must both have shape ({self.n},)"]
        if o.dtype.kind not in "iu" or o.min() < 0 or o.max() >= self.n:
            return ["the order names an item outside 0..n-1"]
        if len(np.unique(o)) != self.n:
            out.append("an item is visited twice or never")
        bad = r.astype(bool) & ~self.reversible[o]
        if np.any(bad):
            out.append(f"{int(bad.sum())} non-reversible item(s) traversed backwards")
        return out

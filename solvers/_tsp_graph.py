"""Turn a TSP-stage problem into the cycle model of :mod:`solvers._tsp_ls` and read it back.

TourProblem: R = n real nodes; an open path gets a dummy node (cost 0 to every node) closing
it, a fixed start/end becomes a forced edge (dummy-start, dummy-end, or start-end).
OrderProblem: node 2i is item i's start, 2i+1 its end (a forced pair); a depot pair F-O closes
the cycle (F's costs: to ``finish``, O's: from ``origin``, 0 when absent), read from O away
from F. Non-reversible items (and then the depot) are flagged ``nonrev``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from formulations.errors import Unsupported
from formulations.tsp import ItemOrder, OrderProblem, TourProblem
from formulations.tsp.metrics import _geo_radians
from solvers import _tsp_ls as ls

#: a callable metric is evaluated into a full matrix, so it is limited to this many nodes
MAX_CALLABLE_NODES = 2000


@dataclass
class CycleModel:
    X: np.ndarray            # (R, d) float coordinates (GEO: radians), or (0, 2) for a matrix
    mcode: int
    M: np.ndarray            # (R, R) float matrix, or (0, 0)
    R: int                   # real nodes
    dcost: np.ndarray        # (n_dummy, N) float costs of the dummy nodes
    partner: np.ndarray      # (N,) int64, -1 when free
    nonrev: np.ndarray       # (N,) bool
    neigh: np.ndarray        # (N, K) int64 candidate lists, sorted by cost
    max_seg: int
    first: int               # where the nearest-neighbour construction starts
    entry_ok: np.ndarray     # (N,) bool: the construction may enter a pair at this node

    @property
    def N(self) -> int:
        return self.partner.size

    def args(self):
        return self.X, self.mcode, self.M, self.R, self.dcost

    def cost(self, t) -> float:
        return float(ls.tour_cost(t, *self.args()))


def _metric_data(points: np.ndarray, metric):
    """(X, mcode, M, kd_points, kd_p) for coordinates under ``metric``."""
    if callable(metric):
        n = points.shape[0]
        if n > MAX_CALLABLE_NODES:
            raise Unsupported(f"a callable metric needs the full cost matrix; {n} nodes is above the "
                              f"limit of {MAX_CALLABLE_NODES} for this solver")
        M = np.array([[metric(points[a], points[b]) if a != b else 0.0 for b in range(n)]
                      for a in range(n)], dtype=float)
        M = (M + M.T) / 2  # the kernel's deltas assume symmetry (else moves could cycle)
        return np.zeros((0, 2)), ls.MATRIX, M, None, None
    code = ls.METRIC_CODES[metric]
    X = np.array(points, dtype=float)  # a writable copy: numba types read-only arrays apart
    kd, p = X, 2.0
    if code == ls.GEO:
        X = np.array(_geo_radians(points[:, :2]), dtype=float)
        lat, lon = X[:, 0], X[:, 1]
        kd = np.c_[np.cos(lat) * np.cos(lon), np.cos(lat) * np.sin(lon), np.sin(lat)]
    elif code == ls.MANHATTAN:
        p = 1.0
    elif code == ls.CHEBYSHEV:
        p = np.inf
    return X, code, np.zeros((0, 0)), kd, p


def _knn(R: int, k: int, kd_points, kd_p, M) -> np.ndarray:
    """(R, k) nearest real nodes of every real node (self excluded)."""
    k = max(1, min(k, R - 1))
    if kd_points is not None:
        _, idx = cKDTree(kd_points).query(kd_points, k=k + 1, p=kd_p)
        idx = np.asarray(idx).reshape(R, k + 1)
        out = np.empty((R, k), dtype=np.int64)
        for a in range(R):  # drop self (duplicates may put it anywhere in the row)
            row = idx[a][idx[a] != a][:k]
            out[a, :row.size] = row
            out[a, row.size:] = -1
        return out
    S = M + M.T
    np.fill_diagonal(S, np.inf)
    return np.argpartition(S, k - 1, axis=1)[:, :k].astype(np.int64)


def _finish(X, code, M, R, dcost, partner, nonrev, knn, max_seg, first, entry_ok=None) -> CycleModel:
    N = partner.size
    n_dummy = N - R
    K = knn.shape[1] + n_dummy
    neigh = np.full((N, K), -1, dtype=np.int64)
    neigh[:R, :knn.shape[1]] = knn
    for j in range(n_dummy):
        neigh[:R, knn.shape[1] + j] = R + j
    for j in range(n_dummy):  # a dummy's candidates: the real nodes it is cheapest to reach
        kk = min(K, R)
        neigh[R + j, :kk] = np.argpartition(dcost[j, :R], kk - 1)[:kk]
    for a in range(N):  # never propose a node's forced partner (the edge is already there)
        p = partner[a]
        if p >= 0:
            neigh[a][neigh[a] == p] = -1
    neigh = np.ascontiguousarray(neigh)
    ls.sort_neighbours(neigh, X, code, M, R, dcost)
    if entry_ok is None:
        entry_ok = np.ones(N, dtype=bool)
    return CycleModel(X, code, M, R, dcost, partner, nonrev, neigh, max_seg, first, entry_ok)


_WARM = False


def warm_up() -> None:
    """Compile (or load from numba's disk cache) every kernel once per process, on a toy
    instance, so that JIT time is not charged to the first solve's time limit."""
    global _WARM
    if _WARM:
        return
    pts = np.random.default_rng(0).random((12, 2))
    for m in (tour_model(TourProblem(points=pts, closed=False)),
              order_model(OrderProblem(pts[:6], pts[6:], reversible=np.arange(6) % 2 == 0))):
        t = ls.nearest_neighbour(m.first, m.neigh, m.partner, m.entry_ok, *m.args())
        ls.local_search(t, m.neigh, m.partner, m.nonrev, m.max_seg, *m.args())
        ls.ils(t, 5, 3, np.array([7], dtype=np.uint64), m.neigh, m.partner, m.nonrev, m.max_seg,
               *m.args())
        ls.tour_cost(t, *m.args())
    _WARM = True


def tour_model(problem: TourProblem, k: int = 10) -> CycleModel:
    n = problem.n
    if problem.points is not None:
        X, code, M, kd, p = _metric_data(problem.points, problem.metric)
    else:
        M = np.asarray(problem.matrix, dtype=float)
        M = (M + M.T) / 2  # the kernel's deltas assume symmetry (else moves could cycle)
        X, code, kd, p = np.zeros((0, 2)), ls.MATRIX, None, None
    s, e = problem.start, problem.end
    knn = _knn(n, k, kd, p, M)
    if problem.closed:
        partner = np.full(n, -1, dtype=np.int64)
        return _finish(X, code, M, n, np.zeros((0, n)), partner, np.zeros(n, bool), knn, 3, 0)
    if s is not None and e is not None:
        partner = np.full(n, -1, dtype=np.int64)
        partner[s], partner[e] = e, s
        return _finish(X, code, M, n, np.zeros((0, n)), partner, np.zeros(n, bool), knn, 3, s)
    N = n + 1
    partner = np.full(N, -1, dtype=np.int64)
    fixed = s if s is not None else e
    if fixed is not None:
        partner[n], partner[fixed] = fixed, n
    return _finish(X, code, M, n, np.zeros((1, N)), partner, np.zeros(N, bool), knn, 3, n)


def read_tour(problem: TourProblem, m: CycleModel, t: np.ndarray) -> np.ndarray:
    n = problem.n
    t = np.asarray(t, dtype=np.int64)
    pos = np.empty(t.size, dtype=np.int64)
    pos[t] = np.arange(t.size)
    if problem.closed:
        anchor = 0 if problem.start is None else problem.start
        return np.roll(t, -pos[anchor])
    s, e = problem.start, problem.end
    if s is not None and e is not None:  # from s, away from e
        r = np.roll(t, -pos[s])
        return r if r[-1] == e else np.r_[r[0], r[1:][::-1]]
    r = np.roll(t, -pos[n])[1:]  # the dummy first, dropped
    if s is not None and r[0] != s:
        r = r[::-1]
    if e is not None and r[-1] != e:
        r = r[::-1]
    return r


def order_model(problem: OrderProblem, k: int = 8) -> CycleModel:
    n = problem.n
    R = 2 * n
    pts = np.empty((R, problem.starts.shape[1]))
    pts[0::2], pts[1::2] = problem.starts, problem.ends
    X, code, M, kd, p = _metric_data(pts, problem.metric)
    N = R + 2
    partner = np.full(N, -1, dtype=np.int64)
    partner[0:R:2], partner[1:R:2] = np.arange(1, R, 2), np.arange(0, R, 2)
    partner[R], partner[R + 1] = R + 1, R
    dcost = np.zeros((2, N))
    if problem.finish is not None:
        dcost[0, :R] = problem.dist(pts, problem.finish[None, :])
    if problem.origin is not None:
        dcost[1, :R] = problem.dist(problem.origin[None, :], pts)
    nonrev = np.zeros(N, dtype=bool)
    entry_ok = np.ones(N, dtype=bool)
    fixed = ~problem.reversible
    if fixed.any():
        nonrev[0:R:2], nonrev[1:R:2] = fixed, fixed
        nonrev[R:] = True
        # the construction runs F, O, items...: enter non-reversible items at their start
        entry_ok[1:R:2] = ~fixed
        entry_ok[R + 1] = False
    knn = _knn(R, k + 1, kd, p, M)  # one more: the partner is dropped from the list
    return _finish(X, code, M, R, dcost, partner, nonrev, knn, 6, R, entry_ok)


def read_order(problem: OrderProblem, m: CycleModel, t: np.ndarray) -> ItemOrder:
    R = m.R
    t = np.asarray(t, dtype=np.int64)
    pos = np.empty(t.size, dtype=np.int64)
    pos[t] = np.arange(t.size)
    r = np.roll(t, -pos[R + 1])  # O first
    if r[1] == R:  # F follows O: read the other way
        r = np.r_[r[0], r[1:][::-1]]
    nodes = r[1:-1]
    first = nodes[0::2]
    return ItemOrder(order=first // 2, reversed=(first % 2 == 1))


def identity_order(problem: OrderProblem) -> ItemOrder:
    return ItemOrder(order=np.arange(problem.n), reversed=np.zeros(problem.n, dtype=bool))

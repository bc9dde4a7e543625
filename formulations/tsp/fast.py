"""Fast, deterministic shortest tours over a small dense cost matrix.

This is the path used *inside objective functions* (the packing stage prices a placement by the
tour over the part centres, thousands of times on 5-24 points), so it lives in ``formulations``
(problem objectives must not import ``solvers``) and it is deterministic (same matrix, same tour).

Stable API
----------
``shortest_tour(D, closed=True, start=None, end=None) -> (tour, length)``
    D : (n, n) float -- arc costs ``D[i, j]`` from node i to node j (need not be symmetric).
    closed : bool -- True: a tour back to its first node; False: an open path.
    start, end : int or None -- fixed first / last node (``end`` only for an open path; for a
        closed tour ``start`` only fixes where the listing begins).
    tour : (n,) int64 -- every node once, in visiting order, first not repeated.
    length : float -- ``tour_length(D, tour, closed)``.

    n <= ``EXACT_MAX_N`` (12): exact Held-Karp dynamic programme (optimal, asymmetric costs fine).
    Beyond: multi-start nearest neighbour + 2-opt + Or-opt (segment insertion, both
    orientations) + a fixed number of double-bridge kicks (iterated local search with a fixed
    internal seed). Move deltas are exact for asymmetric matrices too. Work per call grows like
    n^3 (meant for n up to a few hundred; the ``tsp/two_opt`` solver handles large instances).

``tour_length(D, tour, closed=True) -> float``
    Sum of ``D[tour[k], tour[k+1]]`` (plus the closing arc when ``closed``).

Measured on this machine (bench/bench_tsp_heuristics.py): 16 random points take well under
1 ms with a mean gap far below 0.5 % to the Held-Karp optimum.
"""

from __future__ import annotations

import numpy as np

from formulations._jit import njit
from formulations.errors import InvalidProblem

#: Held-Karp (exact) up to this many nodes; heuristic beyond
EXACT_MAX_N = 12

_SEED = 0x9E3779B97F4A7C15  # fixed: shortest_tour is a pure function of its input


_WARM = []


def warm_up() -> None:
    """Compile (or load from numba's disk cache) the kernels now rather than on first use."""
    if _WARM:
        return
    D = np.random.default_rng(0).random((14, 14))
    shortest_tour(D[:5, :5])
    shortest_tour(D, closed=True)
    shortest_tour(D, closed=False)
    _WARM.append(True)


def tour_length(D, tour, closed: bool = True) -> float:
    """Length of ``tour`` under the cost matrix ``D`` (closing arc included when ``closed``)."""
    D = np.asarray(D, dtype=float)
    t = np.asarray(tour, dtype=np.int64)
    if t.size < 2:
        return 0.0
    total = float(D[t[:-1], t[1:]].sum())
    if closed:
        total += float(D[t[-1], t[0]])
    return total


def shortest_tour(D, closed: bool = True, start: int | None = None,
                  end: int | None = None) -> tuple[np.ndarray, float]:
    """A shortest (n <= 12: optimal) tour or path over the cost matrix ``D``; see the module doc."""
    D = np.ascontiguousarray(D, dtype=np.float64)
    if D.ndim != 2 or D.shape[0] != D.shape[1]:
        raise InvalidProblem(f"the cost matrix must be square, got shape {D.shape}")
    n = D.shape[0]
    if not np.all(np.isfinite(D)):
        raise InvalidProblem("the cost matrix holds NaN or infinite values")
    for label, v in (("start", start), ("end", end)):
        if v is not None and not (0 <= int(v) < n):
            raise InvalidProblem(f"{label} node {v} is outside 0..{n - 1}")
    if closed and end is not None:
        raise InvalidProblem("a closed tour has no fixed end; use closed=False for a path")
    if start is not None and end is not None and start == end and n > 1:
        raise InvalidProblem("an open path cannot start and end at the same node")
    if n == 0:
        return np.zeros(0, np.int64), 0.0
    if n == 1:
        return np.zeros(1, np.int64), 0.0 if not closed else float(D[0, 0])
    s = -1 if start is None else int(start)
    e = -1 if end is None else int(end)
    if closed and s < 0:
        s = 0
    if n <= EXACT_MAX_N:
        tour = _exact(D, closed, s, e)
    else:
        tour = _heuristic(D, closed, s, e)
    return tour, tour_length(D, tour, closed)


# -- exact: Held-Karp over the free nodes ----------------------------------------------------
def _exact(D, closed, s, e):
    n = D.shape[0]
    fixed = [v for v in (s, e) if v >= 0]
    free = np.array([v for v in range(n) if v not in fixed], dtype=np.int64)
    m = free.size
    if m == 0:
        return np.array(fixed, dtype=np.int64)
    src = D[s, free] if s >= 0 else np.zeros(m)
    if closed:
        snk = D[free, s]
    elif e >= 0:
        snk = D[free, e]
    else:
        snk = np.zeros(m)
    order = _held_karp(np.ascontiguousarray(D[np.ix_(free, free)]), np.ascontiguousarray(src),
                       np.ascontiguousarray(snk))
    path = list(free[order])
    return np.array(([s] if s >= 0 else []) + path + ([e] if e >= 0 else []), dtype=np.int64)


@njit
def _held_karp(C, src, snk):
    """Order of m free nodes minimising src[first] + sum C[a, b] + snk[last]."""
    m = C.shape[0]
    full = 1 << m
    cost = np.full((full, m), np.inf)
    parent = np.full((full, m), -1, dtype=np.int8)
    for j in range(m):
        cost[1 << j, j] = src[j]
    for mask in range(1, full):
        for j in range(m):
            if not (mask >> j) & 1:
                continue
            cj = cost[mask, j]
            if cj == np.inf:
                continue
            for k in range(m):
                if (mask >> k) & 1:
                    continue
                nm = mask | (1 << k)
                v = cj + C[j, k]
                if v < cost[nm, k]:
                    cost[nm, k] = v
                    parent[nm, k] = j
    best, last = np.inf, 0
    for j in range(m):
        v = cost[full - 1, j] + snk[j]
        if v < best:
            best, last = v, j
    order = np.empty(m, dtype=np.int64)
    mask = full - 1
    for pos in range(m - 1, -1, -1):
        order[pos] = last
        prev = parent[mask, last]
        mask ^= 1 << last
        last = prev
    return order


# -- heuristic: a dummy node turns every case into a closed tour with node 0 of it fixed -------
def _heuristic(D, closed, s, e):
    n = D.shape[0]
    if closed:
        order = np.r_[s, np.delete(np.arange(n), s)]
        C = D[np.ix_(order, order)]
        t = _dense_search(np.ascontiguousarray(C), 1, _SEED)
        return order[t]
    # open path: node 0 of C is a dummy; arcs dummy->j cost 0 for the allowed first node(s),
    # big otherwise (every tour pays the same number of big arcs, so they never decide)
    big = float(np.abs(D).max()) * (n + 1) + 1.0
    C = np.zeros((n + 1, n + 1))
    C[1:, 1:] = D
    if s >= 0:
        C[0, 1:] = big
        C[0, 1 + s] = 0.0
    if e >= 0:
        C[1:, 0] = big
        C[1 + e, 0] = 0.0
    n_starts = 1 if s >= 0 else min(n, 10)
    t = _dense_search(np.ascontiguousarray(C), n_starts, _SEED)
    return t[1:] - 1


@njit
def _nn_tour(C, first):
    """Nearest neighbour from node 0 through ``first`` (node 0 stays at position 0).

    Kept apart from ``solvers._tsp_ls.nearest_neighbour`` (the tsp/two_opt walk): this one is
    inside objectives, so it may not import solvers, and it reads a small dense matrix."""
    N = C.shape[0]
    t = np.empty(N, dtype=np.int64)
    used = np.zeros(N, dtype=np.bool_)
    t[0] = 0
    used[0] = True
    cur = 0
    for p in range(1, N):
        if p == 1 and first > 0:
            nxt = first
        else:
            nxt, bd = -1, np.inf
            for j in range(N):
                if not used[j] and C[cur, j] < bd:
                    bd, nxt = C[cur, j], j
        t[p] = nxt
        used[nxt] = True
        cur = nxt
    return t


@njit
def _length(C, t):
    N = t.size
    s = 0.0
    for k in range(N):
        s += C[t[k], t[(k + 1) % N]]
    return s


@njit
def _successors(t, succ):
    N = t.size
    for k in range(N - 1):
        succ[t[k]] = t[k + 1]
    succ[t[N - 1]] = t[0]


@njit
def _note_changes(t, succ, stamp, now, log_node, log_time, n_log):
    """Successors read again from ``t``: each node whose successor changed gets stamp ``now``
    and an entry in the log. Returns the log's new length, -1 when it is full."""
    N = t.size
    for k in range(N):
        u = t[k]
        v = t[(k + 1) % N]
        if succ[u] != v:
            succ[u] = v
            stamp[u] = now
            if n_log >= 0:
                if n_log < log_node.size:
                    log_node[n_log] = u
                    log_time[n_log] = now
                    n_log += 1
                else:
                    n_log = -1
    return n_log


@njit
def _search(C, t, row_t, seg_t, stamp, succ, now, log_node, log_time, n_log):
    """2-opt + Or-opt (segments of 1-3, both orientations) to a local optimum, t[0] fixed.

    First improvement in a fixed scan order, the whole scan again after every move. Deltas are
    exact for asymmetric C (the reversed segment's inner arcs are summed). Kept apart from
    ``solvers._tsp_ls.local_search`` (the tsp/two_opt search), which assumes a symmetric
    metric, works on neighbour lists and forced pairs, and may not be imported from here.

    What is known is not evaluated again, so the moves (and the tour) are those of the full
    scans: ``stamp[u]`` is the time (move count) node u's successor last changed;
    ``row_t[a]`` the time every 2-opt pair of the row after node a was last seen not to
    improve (-1: never); ``seg_t[a, L - 1]`` the same for the Or-opt segment of L nodes from a.
    A pair (a segment with its neighbours) whose arcs all have stamps up to that time is the
    same as then, its delta the same number, and it is skipped; a known segment is only tried
    at the insertion arcs changed since (the log's later entries: ``log_node``/``log_time``,
    ``n_log`` long), and scanned in full when one of them improves, for the same best place.
    """
    N = t.size
    eps = 1e-10
    sufmax = np.empty(N + 1, dtype=np.int64)
    fw = np.empty(N)        # fw[k] = C[t[k], t[k + 1]] and bw[k] = C[t[k + 1], t[k]] (k + 1 mod N):
    bw = np.empty(N)        # the arcs along the tour read once per scan, in order
    CT = np.ascontiguousarray(C.T)   # CT[x, u] = C[u, x]: the arcs into x, one row
    improved = True
    while improved:
        improved = False
        for k in range(N):
            fw[k] = C[t[k], t[(k + 1) % N]]
            bw[k] = C[t[(k + 1) % N], t[k]]
        # 2-opt: reverse t[i..j], 1 <= i < j <= N-1
        sufmax[N] = -1
        for k in range(N - 1, -1, -1):
            s = stamp[t[k]]
            sufmax[k] = s if s > sufmax[k + 1] else sufmax[k + 1]
        for i in range(1, N - 1):
            a, b = t[i - 1], t[i]
            known = row_t[a]
            if known >= 0 and sufmax[i - 1] <= known:
                row_t[a] = now          # the whole row is unchanged
                continue
            changed = known < 0 or stamp[a] > known or stamp[b] > known
            inner = 0.0  # reversed-minus-forward cost of the arcs inside t[i..j]
            Ca, Cb, ab = C[a], C[b], C[a, b]
            for j in range(i + 1, N):
                c = t[j]
                inner += bw[j - 1] - fw[j - 1]          # C[c, t[j - 1]] - C[t[j - 1], c]
                if not changed:
                    if stamp[c] <= known:
                        continue
                    changed = True
                d = t[(j + 1) % N]
                delta = Ca[c] + Cb[d] - ab - fw[j] + inner
                if delta < -eps:
                    lo, hi = i, j
                    while lo < hi:
                        t[lo], t[hi] = t[hi], t[lo]
                        lo += 1
                        hi -= 1
                    improved = True
                    break
            if improved:
                break
            row_t[a] = now
        if not improved:
            # Or-opt: move t[i..i+L-1] between t[k] and t[k+1], optionally reversed
            for L in range(1, 4):
                for i in range(1, N - L + 1):
                    j = i + L - 1
                    p, a, z, q = t[i - 1], t[i], t[j], t[(j + 1) % N]
                    fwd = 0.0
                    rev = 0.0
                    for k in range(i, j):
                        fwd += fw[k]
                        rev += bw[k]
                    removal = C[p, a] + C[z, q] - C[p, q]
                    known = seg_t[a, L - 1]
                    full = known < 0
                    for k in range(i - 1, j + 1):
                        if full:
                            break
                        full = stamp[t[k]] > known
                    if not full:
                        # only the arcs changed since: the log entries after ``known``
                        lo, hi = 0, n_log
                        while lo < hi:
                            mid = (lo + hi) // 2
                            if log_time[mid] <= known:
                                lo = mid + 1
                            else:
                                hi = mid
                        full = n_log - lo > N
                        for e in range(lo, n_log if not full else lo):
                            u = log_node[e]
                            v = succ[u]
                            if (C[u, a] + C[z, v] - C[u, v] - removal < -eps
                                    or C[u, z] + C[a, v] - C[u, v] - removal + rev - fwd < -eps):
                                full = True
                                break
                    if not full:
                        seg_t[a, L - 1] = now
                        continue
                    best, bk, brev = -eps, -1, False
                    Ia, Iz, Oz, Oa = CT[a], CT[z], C[z], C[a]
                    for k in range(N):
                        if k >= i - 1 and k <= j:
                            continue
                        u, v = t[k], t[(k + 1) % N]
                        d1 = Ia[u] + Oz[v] - fw[k] - removal
                        d2 = Iz[u] + Oa[v] - fw[k] - removal + rev - fwd
                        if d1 < best:
                            best, bk, brev = d1, k, False
                        if d2 < best:
                            best, bk, brev = d2, k, True
                    if bk >= 0:
                        seg = t[i:j + 1].copy()
                        if brev:
                            seg = seg[::-1].copy()
                        rest = np.concatenate((t[:i], t[j + 1:]))
                        kk = bk if bk < i else bk - L  # position of u in ``rest``
                        t[:] = np.concatenate((rest[:kk + 1], seg, rest[kk + 1:]))
                        improved = True
                        break
                    seg_t[a, L - 1] = now
                if improved:
                    break
        if improved:
            now += 1
            n_log = _note_changes(t, succ, stamp, now, log_node, log_time, n_log)
            if n_log < 0:       # the log is full: forget what is known, from here on
                row_t[:] = -1
                seg_t[:, :] = -1
                n_log = 0
    return t


@njit
def _local_search(C, t, ref):
    """:func:`_search` from ``t``; ``ref``: a local optimum that ``t`` was made from (a kick
    of it: every pair and segment of ``ref`` known not to improve), or an empty array."""
    N = t.size
    row_t = np.full(N, -1, dtype=np.int64)
    seg_t = np.full((N, 3), -1, dtype=np.int64)
    stamp = np.zeros(N, dtype=np.int64)
    succ = np.empty(N, dtype=np.int64)
    log_node = np.empty(64 * N, dtype=np.int64)
    log_time = np.empty(64 * N, dtype=np.int64)
    if ref.size != N:
        _successors(t, succ)
        return _search(C, t, row_t, seg_t, stamp, succ, 0, log_node, log_time, 0)
    for k in range(N - 2):          # the rows i = 1..N-2 start after ref[i - 1]
        row_t[ref[k]] = 0
    for L in range(1, 4):
        for i in range(1, N - L + 1):
            seg_t[ref[i], L - 1] = 0
    _successors(ref, succ)
    n_log = _note_changes(t, succ, stamp, 1, log_node, log_time, 0)
    return _search(C, t, row_t, seg_t, stamp, succ, 1, log_node, log_time, n_log)


@njit
def _dense_search(C, n_starts, seed):
    """Best of ``n_starts`` NN+local-search runs, then double-bridge ILS; t[0] == 0 always."""
    N = C.shape[0]
    none = np.zeros(0, dtype=np.int64)
    best = _local_search(C, _nn_tour(C, 0), none)
    best_len = _length(C, best)
    for k in range(1, n_starts):
        t = _local_search(C, _nn_tour(C, k), none)
        ln = _length(C, t)
        if ln < best_len - 1e-12:
            best, best_len = t, ln
    if N < 8:
        return best
    n_kicks = max(0, min(4 * N, 400000 // (N * N)))
    x = np.uint64(seed)
    cur = best.copy()
    for _ in range(n_kicks):
        # three cut points 1 <= p1 < p2 < p3 <= N-1: A B C D -> A C B D, t[0] stays first
        cuts = np.empty(3, dtype=np.int64)
        for c in range(3):
            x ^= x << np.uint64(13)
            x ^= x >> np.uint64(7)
            x ^= x << np.uint64(17)
            cuts[c] = 1 + np.int64(x % np.uint64(N - 1))
        cuts.sort()
        p1, p2, p3 = cuts[0], cuts[1], cuts[2]
        if p1 == p2 or p2 == p3:
            continue
        t = np.concatenate((cur[:p1], cur[p2:p3], cur[p1:p2], cur[p3:]))
        t = _local_search(C, t, cur)     # cur: a local optimum, t: three arcs changed
        ln = _length(C, t)
        if ln < best_len - 1e-12:
            best, best_len = t.copy(), ln
            cur = t
    return best

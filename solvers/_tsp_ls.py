"""Numba kernels of the ``tsp/two_opt`` solver: 2-opt + Or-opt with neighbour lists and a
don't-look-bit queue, plus iterated local search with segment-swap (double-bridge) kicks.

The search works on a *closed* cycle of N nodes: R real nodes (points, or item endpoints) and
up to two dummy nodes (index >= R) whose costs to every node are given by ``dcost``. A node may
have a ``partner``: the edge between partners is forced (never removed); this models fixed path
ends and two-ended items. Nodes flagged ``nonrev`` belong to pairs whose direction matters;
moves keep every such pair oriented like the others (see :func:`_flip_ok`).

Costs are computed on the fly from coordinates (memory linear in N), or read from a matrix
(``mcode == MATRIX``). The metric is assumed symmetric.
"""

from __future__ import annotations

import numpy as np

from formulations._jit import njit

EUCLIDEAN, MANHATTAN, CHEBYSHEV, EUC_2D, CEIL_2D, ATT, GEO, MATRIX = range(8)
METRIC_CODES = {"euclidean": EUCLIDEAN, "manhattan": MANHATTAN, "chebyshev": CHEBYSHEV,
                "euc_2d": EUC_2D, "ceil_2d": CEIL_2D, "att": ATT, "geo": GEO}
EPS = 1e-9


@njit
def _dist(a, b, X, mcode, M, R, dcost):
    if a >= R:
        return dcost[a - R, b]
    if b >= R:
        return dcost[b - R, a]
    if mcode == MATRIX:
        return M[a, b]
    if mcode == GEO:  # X holds (lat, lon) in radians, TSPLIB's formula
        q1 = np.cos(X[a, 1] - X[b, 1])
        q2 = np.cos(X[a, 0] - X[b, 0])
        q3 = np.cos(X[a, 0] + X[b, 0])
        v = 0.5 * ((1.0 + q1) * q2 - (1.0 - q1) * q3)
        v = min(1.0, max(-1.0, v))
        return np.trunc(6378.388 * np.arccos(v) + 1.0)
    s = 0.0
    for k in range(X.shape[1]):
        d = X[a, k] - X[b, k]
        if mcode == MANHATTAN:
            s += abs(d)
        elif mcode == CHEBYSHEV:
            s = max(s, abs(d))
        else:
            s += d * d
    if mcode == MANHATTAN or mcode == CHEBYSHEV:
        return s
    if mcode == EUC_2D:
        return np.floor(np.sqrt(s) + 0.5)
    if mcode == CEIL_2D:
        return np.ceil(np.sqrt(s))
    if mcode == ATT:
        r = np.sqrt(s / 10.0)
        t = np.floor(r + 0.5)
        return t + 1.0 if t < r else t
    return np.sqrt(s)


@njit
def sort_neighbours(neigh, X, mcode, M, R, dcost):
    """Sort every candidate row by cost (the gain criterion breaks on the first bad one)."""
    N, K = neigh.shape
    key = np.empty(K)
    for a in range(N):
        for k in range(K):
            c = neigh[a, k]
            key[k] = np.inf if c < 0 else _dist(a, c, X, mcode, M, R, dcost)
        order = np.argsort(key)
        row = neigh[a].copy()
        for k in range(K):
            neigh[a, k] = row[order[k]]


@njit
def nearest_neighbour(first, neigh, partner, entry_ok, X, mcode, M, R, dcost):
    """Nearest-neighbour cycle from ``first``; a node's partner always follows it, and a pair
    is only entered at a node with ``entry_ok`` (the start of a non-reversible item).

    The fast walk of tsp/two_opt (neighbour lists, costs on the fly, forced pairs); the dense
    walk inside objectives is ``formulations.tsp.fast._nn_tour``, the pure-Python one of
    tsp/nearest_neighbour and the exact solvers' start tour ``solvers.tsp_nearest_neighbour.nearest_walk``."""
    N = neigh.shape[0]
    tour = np.empty(N, dtype=np.int64)
    unvisited = np.arange(N)  # compact list with swap-remove, so fallback scans shrink
    where = np.arange(N)
    n_left = N

    def _take(v, n_left):
        i = where[v]
        last = unvisited[n_left - 1]
        unvisited[i] = last
        where[last] = i
        unvisited[n_left - 1] = v
        where[v] = n_left - 1
        return n_left - 1

    cur = first
    n_left = _take(cur, n_left)
    tour[0] = cur
    for p in range(1, N):
        nxt = -1
        pc = partner[cur]
        if pc >= 0 and where[pc] < n_left:
            nxt = pc
        else:
            for k in range(neigh.shape[1]):
                c = neigh[cur, k]
                if c >= 0 and where[c] < n_left and entry_ok[c]:
                    nxt = c
                    break
            if nxt < 0:
                bd = np.inf
                for i in range(n_left):
                    c = unvisited[i]
                    if not entry_ok[c]:
                        continue
                    dc = _dist(cur, c, X, mcode, M, R, dcost)
                    if dc < bd:
                        bd, nxt = dc, c
        n_left = _take(nxt, n_left)
        tour[p] = nxt
        cur = nxt
    return tour


@njit
def tour_cost(tour, X, mcode, M, R, dcost):
    N = tour.size
    s = 0.0
    for k in range(N):
        s += _dist(tour[k], tour[(k + 1) % N], X, mcode, M, R, dcost)
    return s


@njit
def _forced(a, b, partner):
    return partner[a] == b


@njit
def _rev_range(t, pos, i, j):
    """Positions actually reversed for the cyclic segment i..j: itself or its complement."""
    N = t.size
    L = (j - i) % N + 1
    if 2 * L > N:
        return (j + 1) % N, (i - 1) % N
    return i, j


@njit
def _reverse(t, pos, i, j):
    N = t.size
    L = (j - i) % N + 1
    for _ in range(L // 2):
        a, b = t[i], t[j]
        t[i], t[j] = b, a
        pos[b], pos[a] = i, j
        i = (i + 1) % N
        j = (j - 1) % N


@njit
def _flip_ok(t, i, j, nonrev, n_nonrev):
    """A reversal of positions i..j keeps the non-reversible pairs consistently oriented."""
    if n_nonrev == 0:
        return True
    N = t.size
    L = (j - i) % N + 1
    cnt = 0
    for k in range(L):
        if nonrev[t[(i + k) % N]]:
            cnt += 1
    return cnt == 0 or cnt == n_nonrev


@njit
def _move_segment(t, pos, i, L, k, rev, buf):
    """Move the L nodes at positions i.. to just after position k (outside them), reversed
    when ``rev``; shifts the shorter side of the cycle."""
    N = t.size
    for m in range(L):
        buf[m] = t[(i + m) % N]
    if rev:
        for m in range(L // 2):
            buf[m], buf[L - 1 - m] = buf[L - 1 - m], buf[m]
    nt = (k - (i + L)) % N + 1  # nodes between the segment and position k (inclusive)
    nw = N - L - nt
    if nt <= nw:
        for m in range(nt):
            v = t[(i + L + m) % N]
            t[(i + m) % N] = v
            pos[v] = (i + m) % N
        base = i + nt
    else:
        for m in range(nw - 1, -1, -1):
            v = t[(k + 1 + m) % N]
            t[(k + 1 + m + L) % N] = v
            pos[v] = (k + 1 + m + L) % N
        base = k + 1
    for m in range(L):
        p = (base + m) % N
        t[p] = buf[m]
        pos[buf[m]] = p


@njit
def _push(v, queue, inq, qhead, qlen):
    if not inq[v]:
        N = queue.size
        queue[(qhead + qlen) % N] = v
        inq[v] = True
        qlen += 1
    return qlen


@njit
def _log(journal, jlen, kind, x1, x2, x3, x4):
    if jlen < journal.shape[0]:
        journal[jlen, 0] = kind
        journal[jlen, 1] = x1
        journal[jlen, 2] = x2
        journal[jlen, 3] = x3
        journal[jlen, 4] = x4
    return jlen + 1


@njit
def _improve_node(a, t, pos, neigh, partner, nonrev, n_nonrev, max_seg, X, mcode, M, R, dcost,
                  queue, inq, qhead, qlen, buf, journal, jlen):
    """Try one improving 2-opt or Or-opt move around node a.

    Returns (delta, qlen, jlen); delta == 0 when none was found."""
    N = t.size
    K = neigh.shape[1]
    # --- 2-opt, both directions -------------------------------------------------------------
    for direction in range(2):
        pa = pos[a]
        b = t[(pa + 1) % N] if direction == 0 else t[(pa - 1) % N]
        if _forced(a, b, partner):
            continue
        d_ab = _dist(a, b, X, mcode, M, R, dcost)
        for kk in range(K):
            c = neigh[a, kk]
            if c < 0:
                break
            d_ac = _dist(a, c, X, mcode, M, R, dcost)
            if d_ab - d_ac <= EPS:
                break
            pc = pos[c]
            d = t[(pc + 1) % N] if direction == 0 else t[(pc - 1) % N]
            if c == b or d == a or _forced(c, d, partner):
                continue
            delta = d_ac + _dist(b, d, X, mcode, M, R, dcost) - d_ab - _dist(c, d, X, mcode, M, R, dcost)
            if delta < -EPS:
                if direction == 0:
                    i, j = _rev_range(t, pos, pos[b], pc)
                else:
                    i, j = _rev_range(t, pos, pa, pos[d])
                if not _flip_ok(t, i, j, nonrev, n_nonrev):
                    continue
                _reverse(t, pos, i, j)
                # undo record by node (positions may rotate under segment moves)
                jlen = _log(journal, jlen, 0, t[i], t[j], 0, 0)
                qlen = _push(a, queue, inq, qhead, qlen)
                qlen = _push(b, queue, inq, qhead, qlen)
                qlen = _push(c, queue, inq, qhead, qlen)
                qlen = _push(d, queue, inq, qhead, qlen)
                return delta, qlen, jlen
    # --- Or-opt: a segment of 1..max_seg nodes with a at one end, moved elsewhere ------------
    for L in range(1, max_seg + 1):
        if L > N - 3:
            break
        for direction in range(2):
            pa = pos[a]
            i = pa if direction == 0 else (pa - L + 1) % N  # first position of the segment
            f1, f2 = t[i], t[(i + L - 1) % N]
            pf, nf = t[(i - 1) % N], t[(i + L) % N]
            if _forced(pf, f1, partner) or _forced(f2, nf, partner):
                continue
            gain = (_dist(pf, f1, X, mcode, M, R, dcost) + _dist(f2, nf, X, mcode, M, R, dcost)
                    - _dist(pf, nf, X, mcode, M, R, dcost))
            if gain <= EPS:
                continue
            seg_nonrev = False
            if n_nonrev > 0:
                for m in range(L):
                    if nonrev[t[(i + m) % N]]:
                        seg_nonrev = True
            for end in range(2):
                e = f1 if end == 0 else f2
                for kk in range(K):
                    c = neigh[e, kk]
                    if c < 0:
                        break
                    d_ec = _dist(e, c, X, mcode, M, R, dcost)
                    if d_ec >= gain - EPS:
                        break
                    if (pos[c] - i) % N < L:
                        continue  # inside the segment
                    for side in range(2):
                        # side 0: c before the segment (u = c), side 1: after it (v = c)
                        if side == 0:
                            u, v = c, t[(pos[c] + 1) % N]
                        else:
                            u, v = t[(pos[c] - 1) % N], c
                        if (pos[u] - i) % N < L or (pos[v] - i) % N < L or _forced(u, v, partner):
                            continue
                        # e sits next to c; the other end next to the other of u, v
                        o = f2 if e == f1 else f1
                        rev = (side == 0 and e == f2) or (side == 1 and e == f1)
                        if rev and seg_nonrev:
                            continue
                        far = v if side == 0 else u
                        delta = (d_ec + _dist(o, far, X, mcode, M, R, dcost)
                                 - _dist(u, v, X, mcode, M, R, dcost) - gain)
                        if delta < -EPS:
                            _move_segment(t, pos, i, L, pos[u], rev, buf)
                            # undo record: the segment (now starting at node t[pos[u]+1]) goes
                            # back after pf, re-reversed when rev
                            jlen = _log(journal, jlen, 1, t[(pos[u] + 1) % N], L, pf, 1 if rev else 0)
                            for w in (pf, nf, u, v, f1, f2):
                                qlen = _push(w, queue, inq, qhead, qlen)
                            return delta, qlen, jlen
    return 0.0, qlen, jlen


@njit
def _run_queue(t, pos, neigh, partner, nonrev, n_nonrev, max_seg, X, mcode, M, R, dcost,
               queue, inq, qhead, qlen, buf, journal, jlen):
    """Process the don't-look-bit queue until it is empty; returns (total delta, jlen)."""
    N = t.size
    total = 0.0
    while qlen > 0:
        a = queue[qhead]
        qhead = (qhead + 1) % N
        qlen -= 1
        inq[a] = False
        while True:
            delta, qlen, jlen = _improve_node(a, t, pos, neigh, partner, nonrev, n_nonrev, max_seg,
                                              X, mcode, M, R, dcost, queue, inq, qhead, qlen, buf,
                                              journal, jlen)
            if delta == 0.0:
                break
            total += delta
    return total, jlen, qhead


@njit
def local_search(t, neigh, partner, nonrev, max_seg, X, mcode, M, R, dcost):
    """2-opt + Or-opt from the cycle ``t`` (modified in place) to a local optimum.

    The search of tsp/two_opt (neighbour lists, don't-look bits, symmetric metric, large n);
    the evaluator inside objectives has its own, ``formulations.tsp.fast._local_search``
    (dense, exact asymmetric deltas, and formulations may not import solvers)."""
    N = t.size
    pos = np.empty(N, dtype=np.int64)
    for k in range(N):
        pos[t[k]] = k
    n_nonrev = int(nonrev.sum())
    queue = t.copy()
    inq = np.ones(N, dtype=np.bool_)
    buf = np.empty(N, dtype=np.int64)
    journal = np.empty((0, 5), dtype=np.int64)
    total, _, _ = _run_queue(t, pos, neigh, partner, nonrev, n_nonrev, max_seg, X, mcode, M, R, dcost,
                             queue, inq, 0, N, buf, journal, 0)
    return total


@njit
def _xorshift(state):
    x = state[0]
    x ^= x << np.uint64(13)
    x ^= x >> np.uint64(7)
    x ^= x << np.uint64(17)
    state[0] = x
    return x


@njit
def ils(t, n_kicks, max_kick_seg, state, neigh, partner, nonrev, max_seg, X, mcode, M, R, dcost):
    """``n_kicks`` rounds of: segment-swap kick near a random node, local search, keep when not
    worse, else undo through the journal. ``t`` is a local optimum, modified in place.
    Returns the total length change (<= 0)."""
    N = t.size
    pos = np.empty(N, dtype=np.int64)
    for k in range(N):
        pos[t[k]] = k
    n_nonrev = int(nonrev.sum())
    queue = np.empty(N, dtype=np.int64)
    inq = np.zeros(N, dtype=np.bool_)
    buf = np.empty(N, dtype=np.int64)
    journal = np.empty((4096, 5), dtype=np.int64)
    lmax = max(1, min(max_kick_seg, (N - 2) // 3))
    total = 0.0
    if N < 8:
        return total
    for _ in range(n_kicks):
        # A | B | C | rest  ->  A | C | B | rest, B and C short and next to each other
        p0 = np.int64(_xorshift(state) % np.uint64(N))
        l1 = 1 + np.int64(_xorshift(state) % np.uint64(lmax))
        l2 = 1 + np.int64(_xorshift(state) % np.uint64(lmax))
        a0, b0 = t[p0], t[(p0 + 1) % N]
        b1, c0 = t[(p0 + l1) % N], t[(p0 + l1 + 1) % N]
        c1, d0 = t[(p0 + l1 + l2) % N], t[(p0 + l1 + l2 + 1) % N]
        if _forced(a0, b0, partner) or _forced(b1, c0, partner) or _forced(c1, d0, partner):
            continue
        delta = (_dist(a0, c0, X, mcode, M, R, dcost) + _dist(c1, b0, X, mcode, M, R, dcost)
                 + _dist(b1, d0, X, mcode, M, R, dcost) - _dist(a0, b0, X, mcode, M, R, dcost)
                 - _dist(b1, c0, X, mcode, M, R, dcost) - _dist(c1, d0, X, mcode, M, R, dcost))
        _move_segment(t, pos, (p0 + 1) % N, l1, pos[c1], False, buf)
        jlen = _log(journal, 0, 1, b0, l1, a0, 0)
        qlen = 0
        qhead = 0
        for w in (a0, b0, b1, c0, c1, d0):
            qlen = _push(w, queue, inq, qhead, qlen)
        ls, jlen, qhead = _run_queue(t, pos, neigh, partner, nonrev, n_nonrev, max_seg, X, mcode, M, R,
                                     dcost, queue, inq, qhead, qlen, buf, journal, jlen)
        delta += ls
        if delta <= 1e-12 or jlen > journal.shape[0]:
            total += delta
            continue
        for r in range(jlen - 1, -1, -1):  # undo, newest first
            if journal[r, 0] == 0:
                _reverse(t, pos, pos[journal[r, 1]], pos[journal[r, 2]])
            else:
                first, L, after, rev = journal[r, 1], journal[r, 2], journal[r, 3], journal[r, 4]
                _move_segment(t, pos, pos[first], L, pos[after], rev == 1, buf)
    return total

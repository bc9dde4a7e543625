"""Compiled kernels of the verifier's collision check (:mod:`hybridfab.gcode.checks`, imported
lazily: numba is heavy).

Each kernel does, point by point, what the numpy code it replaces does on whole arrays, with
the same floating-point operations in the same order (no fast-math: no fused multiply-add, no
reassociation), so that the points, cells and comparisons are bit for bit those of the
reference: :func:`hybridfab.gcode.heightmap._samples` cuts a move into points, ``_Grid.cells``
finds their cells.
"""

from __future__ import annotations

import math

import numpy as np

from formulations._jit import njit

_jit = njit(nogil=True)

#: the smallest float that numpy's float -> int64 conversion cannot represent (x86 then gives
#: INT64_MIN, which the callers' clipping turns into their lower bound)
_I64_LIMIT = 9223372036854775808.0


@_jit
def _cell(v, origin, cell, n):
    """``clip(floor((v - origin) / cell).astype(int64), 0, n - 1)`` of one value."""
    f = math.floor((v - origin) / cell)
    if not (-_I64_LIMIT <= f < _I64_LIMIT):     # NaN, +-inf, out of int64: numpy gives INT64_MIN
        return 0
    i = int(f)
    return 0 if i < 0 else (n - 1 if i > n - 1 else i)


@_jit
def _count(dx, dy, step, max_per_move):
    """Points of a move of XY extent (dx, dy) every ``step``, both ends: ``_samples``' k."""
    c = math.ceil(math.sqrt(dx * dx + dy * dy) / step)
    if not (c < _I64_LIMIT):
        return 2
    k = int(c) + 1
    return 2 if k < 2 else (max_per_move if k > max_per_move else k)


@_jit
def first_hits(start, end, rows, step, max_per_move, dmap, spans_x, x0, y0, cell, z_off, tol,
               out_pos, out_pts):
    """For each move ``rows[i]``, its first point (``_samples`` order) where ``dmap`` (the height
    map, or a head box's dilated map; one column when ``spans_x``) exceeds ``z + z_off + tol``.
    Writes the position i of every row with a hit into ``out_pos`` and (x, y, z, height) of its
    first hit point into ``out_pts``; returns how many."""
    ny, nx = dmap.shape
    nh = 0
    for i in range(len(rows)):
        r = rows[i]
        sx, sy, sz = start[r, 0], start[r, 1], start[r, 2]
        dx, dy, dz = end[r, 0] - sx, end[r, 1] - sy, end[r, 2] - sz
        k = _count(dx, dy, step, max_per_move)
        den = float(k - 1)
        for o in range(k):
            t = o / den
            x, y, z = sx + dx * t, sy + dy * t, sz + dz * t
            iy = _cell(y, y0, cell, ny)
            ix = 0 if spans_x else _cell(x, x0, cell, nx)
            under = dmap[iy, ix]
            if under > z + z_off + tol:
                out_pos[nh] = i
                out_pts[nh, 0], out_pts[nh, 1], out_pts[nh, 2], out_pts[nh, 3] = x, y, z, under
                nh += 1
                break
    return nh


@_jit
def raise_moves(start, end, rows, step, max_per_move, h, owner, part, x0, y0, cell, box):
    """Raise the height map to every point of the moves ``rows`` (``_samples``' points), as
    ``_Grid.raise_to`` does: a cell takes the highest point over it when that is higher than
    the cell, and the part of the move (every move of one call belongs to one part). Writes
    the raised cells' bounding box (y0, y1, x0, x1; ends exclusive) into ``box``; returns the
    highest raised value, or -inf when no cell was raised."""
    ny, nx = h.shape
    top = -np.inf
    by0, by1, bx0, bx1 = ny, -1, nx, -1
    for i in range(len(rows)):
        r = rows[i]
        sx, sy, sz = start[r, 0], start[r, 1], start[r, 2]
        dx, dy, dz = end[r, 0] - sx, end[r, 1] - sy, end[r, 2] - sz
        k = _count(dx, dy, step, max_per_move)
        den = float(k - 1)
        p = part[r]
        for o in range(k):
            t = o / den
            z = sz + dz * t
            iy = _cell(sy + dy * t, y0, cell, ny)
            ix = _cell(sx + dx * t, x0, cell, nx)
            if z > h[iy, ix]:
                h[iy, ix] = z
                owner[iy, ix] = p
                top = max(top, z)
                by0, by1, bx0, bx1 = min(by0, iy), max(by1, iy), min(bx0, ix), max(bx1, ix)
    box[0], box[1], box[2], box[3] = by0, by1 + 1, bx0, bx1 + 1
    return top


@_jit
def raise_mask(h, owner, sub, y0, x0, z, part, box):
    """``_Grid.raise_window``: the cells of the mask ``sub`` (its corner at cell (y0, x0)) lower
    than z go up to z, owned by ``part``; their bounding box into ``box``. Whether any did."""
    by0, by1, bx0, bx1 = h.shape[0], -1, h.shape[1], -1
    for i in range(sub.shape[0]):
        for j in range(sub.shape[1]):
            if sub[i, j] and h[y0 + i, x0 + j] < z:
                h[y0 + i, x0 + j] = z
                owner[y0 + i, x0 + j] = part
                by0, by1, bx0, bx1 = min(by0, y0 + i), max(by1, y0 + i), min(bx0, x0 + j), max(bx1, x0 + j)
    box[0], box[1], box[2], box[3] = by0, by1 + 1, bx0, bx1 + 1
    return by1 >= 0


@_jit
def _window_max_line(src, L, lo_off, w, n_out, out, pre, suf, fwd, bwd):
    """out[j] = max of src[k] over k in [j + lo_off, j + lo_off + w - 1] and [0, L), for
    j < n_out (-inf where they do not meet). A window clipped at an end of ``src`` is a prefix
    or a suffix (running maxima); a whole one, inside, spans at most two blocks of w
    (van Herk / Gil-Werman). ``pre``, ``suf``, ``fwd``, ``bwd``: work space of length >= L."""
    m = -np.inf
    for k in range(L):
        m = max(m, src[k])
        pre[k] = m
    m = -np.inf
    for k in range(L - 1, -1, -1):
        m = max(m, src[k])
        suf[k] = m
    inner = w < L - 1                  # a window strictly inside src is possible
    if inner:
        c = 0
        for k in range(L):
            fwd[k] = src[k] if c == 0 else max(fwd[k - 1], src[k])
            c += 1
            if c == w:
                c = 0
        c = (L - 1) % w
        for k in range(L - 1, -1, -1):
            bwd[k] = src[k] if (k == L - 1 or c == w - 1) else max(bwd[k + 1], src[k])
            c -= 1
            if c < 0:
                c = w - 1
    for j in range(n_out):
        lo = j + lo_off
        hi = lo + w - 1
        if hi < 0 or lo > L - 1:
            out[j] = -np.inf
        elif lo <= 0:
            out[j] = pre[min(hi, L - 1)]
        elif hi >= L - 1:
            out[j] = suf[lo]
        else:
            out[j] = max(bwd[lo], fwd[hi])


@_jit
def dilate_raised(h, dmap, y0, y1, x0, x1, ya, yb, xa, xb):
    """``dmap[q] = max(h[q + (ya..yb, xa..xb)])`` again wherever the window of q meets the
    rectangle y0..y1, x0..x1 (ends exclusive), the only cells of ``h`` raised since ``dmap`` was
    exact. Heights only go up, so the new value is the old one or the highest raised cell in
    the window: ``max(dmap[q], max over the window and the rectangle)``, exact."""
    ny, nx = h.shape
    wy, wx = yb - ya + 1, xb - xa + 1
    if wy <= 0 or wx <= 0:
        return
    qy0, qy1 = max(0, y0 - yb), min(ny, y1 - ya)      # outputs whose window meets the rectangle
    qx0, qx1 = max(0, x0 - xb), min(nx, x1 - xa)
    if qy0 >= qy1 or qx0 >= qx1:
        return
    ly, lx = y1 - y0, x1 - x0
    ry, rx = qy1 - qy0, qx1 - qx0
    m = max(ly, lx, ry, rx)
    pre, suf, fwd, bwd, src, line = (np.empty(m), np.empty(m), np.empty(m), np.empty(m),
                                     np.empty(m), np.empty(m))
    # along X over the rectangle's rows: rows[y - y0, qx - qx0] = max of h[y, qx + xa .. qx + xb]
    rows = np.empty((ly, rx))
    for y in range(y0, y1):
        _window_max_line(h[y, x0:x1], lx, qx0 + xa - x0, wx, rx, rows[y - y0], pre, suf, fwd, bwd)
    # along Y, then into the map
    for i in range(rx):
        for k in range(ly):
            src[k] = rows[k, i]
        _window_max_line(src, ly, qy0 + ya - y0, wy, ry, line, pre, suf, fwd, bwd)
        for j in range(ry):
            if line[j] > dmap[qy0 + j, qx0 + i]:
                dmap[qy0 + j, qx0 + i] = line[j]


# -- the overhang check (:func:`hybridfab.gcode.overhang._supported_fast`) ---------------------

#: a distance this close to its limit (relative) is judged by the reference code (cKDTree, numpy)
BAND = 1e-12


@_jit
def piece_point(a, b, r, k, n_r):
    """Midpoint of piece k of the n_r pieces of move r: ``overhang._pieces``' point."""
    t = (k + 0.5) / n_r
    return a[r, 0] + (b[r, 0] - a[r, 0]) * t, a[r, 1] + (b[r, 1] - a[r, 1]) * t


@_jit
def pieces_min(a, b, n_p):
    """Lowest x and y of every piece midpoint."""
    mx, my = np.inf, np.inf
    for r in range(len(n_p)):
        for k in range(n_p[r]):
            x, y = piece_point(a, b, r, k, n_p[r])
            mx, my = min(mx, x), min(my, y)
    return mx, my


@_jit
def level_samples(a, b, d_row, rows, step, ox, oy, c, bucket):
    """``overhang._samples(a[rows], b[rows], step)`` of one printed height, with what the
    checks of the heights above need of them: (points (k, 2), their move, their raster cell
    (k, 2) of side ``c`` from (ox, oy), and :func:`bucket_points`)."""
    cnt = np.empty(len(rows), dtype=np.int64)
    tot = 0
    for i in range(len(rows)):
        cnt[i] = max(1, math.ceil(d_row[rows[i]] / step)) + 1
        tot += cnt[i]
    pts = np.empty((tot, 2))
    srow = np.empty(tot, dtype=np.int64)
    cells = np.empty((tot, 2), dtype=np.int64)
    s = 0
    for i in range(len(rows)):
        r = rows[i]
        n = cnt[i]
        ax, ay = a[r, 0], a[r, 1]
        dx, dy = b[r, 0] - ax, b[r, 1] - ay
        for k in range(n):
            t = k / (n - 1)
            x, y = ax + dx * t, ay + dy * t
            pts[s, 0], pts[s, 1] = x, y
            cells[s, 0], cells[s, 1] = _fcell(x, ox, c), _fcell(y, oy, c)
            srow[s] = r
            s += 1
    grid, head, order = bucket_points(pts, bucket)
    return pts, srow, cells, grid, head, order


@_jit
def bucket_points(pts, bucket):
    """Points in buckets of side ``bucket`` (larger on a sparse plate): (the grid's corner,
    bucket side and shape, the first point of every bucket, the points in bucket order)."""
    tot = len(pts)
    mnx, mny, mxx, mxy = np.inf, np.inf, -np.inf, -np.inf
    for s in range(tot):
        mnx, mny = min(mnx, pts[s, 0]), min(mny, pts[s, 1])
        mxx, mxy = max(mxx, pts[s, 0]), max(mxy, pts[s, 1])
    B = bucket
    bx, by = int((mxx - mnx) / B) + 1, int((mxy - mny) / B) + 1
    while bx * by > 4 * tot + 4096:          # a sparse plate: fewer, larger buckets
        B *= 2.0
        bx, by = int((mxx - mnx) / B) + 1, int((mxy - mny) / B) + 1
    head = np.zeros(bx * by + 1, dtype=np.int64)
    key = np.empty(tot, dtype=np.int64)
    for s in range(tot):
        key[s] = min(int((pts[s, 1] - mny) / B), by - 1) * bx + min(int((pts[s, 0] - mnx) / B), bx - 1)
        head[key[s] + 1] += 1
    for u in range(bx * by):
        head[u + 1] += head[u]
    fill = head[:-1].copy()
    order = np.empty(tot, dtype=np.int64)
    for s in range(tot):
        order[fill[key[s]]] = s
        fill[key[s]] += 1
    return np.array([mnx, mny, B, bx, by]), head, order


@_jit
def _fcell(v, origin, c):
    return int(math.floor((v - origin) / c))


@_jit
def _segment_distance(px, py, ax, ay, bx, by):
    """``overhang._segment_distance`` of one point."""
    dx, dy = bx - ax, by - ay
    L2 = dx * dx + dy * dy
    t = ((px - ax) * dx + (py - ay) * dy) / max(L2, 1e-18)
    t = min(max(t, 0.0), 1.0)
    return math.hypot(ax + dx * t - px, ay + dy * t - py)


@_jit
def _near(x, y, lim, r, a, b, band):
    """1 when move r passes within ``lim`` of (x, y), 0 when not, -1 when too close to tell."""
    e = _segment_distance(x, y, a[r, 0], a[r, 1], b[r, 0], b[r, 1])
    if abs(e - lim) <= band * max(1.0, lim):
        return -1
    return 1 if e <= lim else 0


@_jit
def mark_raster(raster, cells, r_i0, r_j0):
    """Mark the raster cells of samples (``raster``'s cell (0, 0) is (r_i0, r_j0))."""
    ri, rj = raster.shape
    for s in range(len(cells)):
        i, j = cells[s, 0] - r_i0, cells[s, 1] - r_j0
        if 0 <= i < ri and 0 <= j < rj:
            raster[i, j] = True


@_jit
def settle_level(a, b, n_p, p_off, rows, limit, ox, oy, c, raster, r_i0, r_j0, ok):
    """The raster step of ``overhang._supported`` for the points of one printed height: the
    piece midpoints and both ends of the moves ``rows`` (their index in ``ok``: piece k of move
    r at ``p_off[r] + k``, its ends at ``nq + r`` and ``nq + n + r``). A point whose raster
    cell (side ``c`` from (ox, oy)) holds a sample of a height below (marked by
    :func:`mark_raster`; ``raster`` covers every point's cell, its cell (0, 0) at
    ``(r_i0, r_j0)``) is supported. Returns the other points: (their index in ``ok``, (x, y),
    limit)."""
    n = len(n_p)
    nq = p_off[n - 1] + n_p[n - 1]
    ri, rj = raster.shape
    m_pts = 0
    for r in rows:
        m_pts += n_p[r] + 2
    rest_id = np.empty(m_pts, dtype=np.int64)
    rest_xy = np.empty((m_pts, 2))
    rest_lim = np.empty(m_pts)
    nr = 0
    for r in rows:
        for k in range(n_p[r] + 2):
            if k < n_p[r]:
                x, y = piece_point(a, b, r, k, n_p[r])
                q = p_off[r] + k
            elif k == n_p[r]:
                x, y, q = a[r, 0], a[r, 1], nq + r
            else:
                x, y, q = b[r, 0], b[r, 1], nq + n + r
            i, j = _fcell(x, ox, c) - r_i0, _fcell(y, oy, c) - r_j0
            if 0 <= i < ri and 0 <= j < rj and raster[i, j]:
                ok[q] = True
                continue
            rest_id[nr], rest_xy[nr, 0], rest_xy[nr, 1], rest_lim[nr] = q, x, y, limit[r]
            nr += 1
    return rest_id[:nr], rest_xy[:nr], rest_lim[:nr]


@_jit
def _buckets(x, y, G, grid):
    """Range of buckets (u0, u1, v0, v1) covering the square (x, y) +- G (widened by far more
    than round-off)."""
    mnx, mny, B, bx, by = grid[0], grid[1], grid[2], int(grid[3]), int(grid[4])
    gx = G + 1e-9 * (1.0 + abs(x) + G)
    gy = G + 1e-9 * (1.0 + abs(y) + G)
    u0 = max(int((x - gx - mnx) / B), 0) if x - gx > mnx else 0
    u1 = min(int((x + gx - mnx) / B), bx - 1) if x + gx >= mnx else -1
    v0 = max(int((y - gy - mny) / B), 0) if y - gy > mny else 0
    v1 = min(int((y + gy - mny) / B), by - 1) if y + gy >= mny else -1
    return u0, u1, v0, v1, bx


@_jit
def nearest_level(rest_xy, rest_lim, state, G, step, band, a, b, pts, srow, grid, head, order):
    """The tree step of ``overhang._supported`` against the samples of one height below, for
    the points whose ``state`` is 0 (not settled): what ``cKDTree.query(k=4,
    distance_upper_bound=G)`` gives, the 4 samples nearest to the point among those at a
    squared distance below G², then those within ``limit + step/2`` of it, and the exact
    distance to their moves (the search spans the point's own bound, not G: a large limit
    somewhere costs only its own points). ``state`` becomes 1 for a supported point; -1 for one whose answer
    is the tree's choice among samples tied with the 5th nearest that do not all give the same
    answer, or has a distance within ``band`` (relative) of its limit."""
    G2 = G * G
    top_d = np.empty(5)
    top_s = np.empty(5, dtype=np.int64)
    for t in range(len(rest_xy)):
        if state[t] != 0:
            continue
        x, y, lim = rest_xy[t, 0], rest_xy[t, 1], rest_lim[t]
        # only samples within the point's own bound count (a 5th nearest beyond it cannot tie
        # with a 4th within it): search that square, not G's
        bound = lim + step / 2
        u0, u1, v0, v1, bx = _buckets(x, y, bound, grid)
        cnt = 0
        for v in range(v0, v1 + 1):
            for u in range(u0, u1 + 1):
                kb = v * bx + u
                for w in range(head[kb], head[kb + 1]):
                    s = order[w]
                    ddx, ddy = pts[s, 0] - x, pts[s, 1] - y
                    d2 = ddx * ddx + ddy * ddy
                    if not d2 < G2 or (cnt == 5 and d2 >= top_d[4]) or not math.sqrt(d2) <= bound:
                        continue
                    pos = cnt if cnt < 5 else 4
                    while pos > 0 and top_d[pos - 1] > d2:
                        top_d[pos], top_s[pos] = top_d[pos - 1], top_s[pos - 1]
                        pos -= 1
                    top_d[pos], top_s[pos] = d2, s
                    cnt = min(cnt + 1, 5)
        for col in range(min(4, cnt)):
            if cnt == 5 and top_d[col] == top_d[4]:
                # tied with the 5th: the tree keeps some of the tied samples; the answer is
                # theirs when they all agree
                res = -2
                for v in range(v0, v1 + 1):
                    for u in range(u0, u1 + 1):
                        kb = v * bx + u
                        for w in range(head[kb], head[kb + 1]):
                            s = order[w]
                            ddx, ddy = pts[s, 0] - x, pts[s, 1] - y
                            if ddx * ddx + ddy * ddy == top_d[col] and res != -1:
                                k = _near(x, y, lim, srow[s], a, b, band)
                                res = k if res == -2 or k == res else -1
            else:
                res = _near(x, y, lim, srow[top_s[col]], a, b, band)
            if res != 0:
                state[t] = res
                break


@_jit
def set_level(ok, n_p, p_off, rows, value):
    """``ok`` of every point (pieces, then ends) of the moves ``rows``."""
    n = len(n_p)
    nq = p_off[n - 1] + n_p[n - 1]
    for r in rows:
        for k in range(n_p[r]):
            ok[p_off[r] + k] = value
        ok[nq + r] = value
        ok[nq + n + r] = value

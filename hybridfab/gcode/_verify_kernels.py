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

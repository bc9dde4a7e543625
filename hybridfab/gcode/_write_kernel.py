"""The compiled writer of a path's G1 lines for :mod:`hybridfab.gcode.writer` (imported lazily:
numba is heavy).

:func:`path_text` writes what ``GCodeEmitter._segments_py`` writes for one path (its G1 lines
and ``;WIDTH:`` comments), as ASCII bytes, and the emitter state after them. Numbers are
written as :func:`hybridfab.gcode.writer.fmt` writes them, to the character: ``fmt(v, d)`` is
Python's ``format(v, ".df")`` (the binary value rounded to ``d`` decimals, half to even) with
its trailing zeros and a trailing point removed and ``-0`` written ``0``. The rounding is done
exactly: ``v * 10**d`` as an unevaluated sum ``p + err`` of two doubles (Dekker's exact
product, ``10**d`` having few bits), so that the comparison of its fraction with 1/2, ties
included, is exact. A value that is not finite or whose magnitude is 1e9 or more is not
written here: the path is then written by the Python code.
"""

from __future__ import annotations

import math

import numpy as np

from formulations._jit import njit

#: bytes a segment may take at most (a ;WIDTH: line and a G1 line with four words and F)
BYTES_PER_SEGMENT = 128
_LIMIT = 1e9
_SPLIT = 134217729.0          # 2**27 + 1: Veltkamp's splitting constant for doubles


@njit(nogil=True)
def scaled(v, t):
    """(round half to even of v * t, exactly, as an integer; True) for t = 10**d (d <= 5), or
    (0, False) when v is not finite or |v| >= 1e9."""
    a = abs(v)                           # rounding half to even is symmetric
    if not (a < _LIMIT):
        return 0, False
    if a < 1e-30:
        return 0, True
    p = a * t
    c = _SPLIT * a
    hi = c - (c - a)
    lo = a - hi
    err = (hi * t - p) + lo * t          # a * t == p + err exactly (t has < 26 bits)
    q = math.floor(p)
    # p - q is exact (p >= 0), and so is (p - q) - 1/2 when the fraction is near 1/2: the
    # sign of s is that of (exact fraction - 1/2), and s is 0 on an exact tie only
    s = ((p - q) - 0.5) + err
    if s > 0.0 or s == 0.0 and q % 2.0 != 0.0:
        q += 1.0
    r = np.int64(q)
    return (-r if v < 0 else r), True


@njit(nogil=True)
def put_scaled(out, k, neg, r, t):
    """Write ``fmt`` of the value whose rounded scaled integer is ``r`` (``neg``: the value is
    negative) at ``out[k]``; the index after it."""
    if r == 0:
        out[k] = 48
        return k + 1
    if neg:
        out[k] = 45
        k += 1
    a = -r if r < 0 else r
    ip = a // t
    fp = a % t
    # integer part
    n = 1
    x = ip
    while x >= 10:
        x //= 10
        n += 1
    for j in range(n - 1, -1, -1):
        out[k + j] = 48 + ip % 10
        ip //= 10
    k += n
    if fp:
        out[k] = 46
        k += 1
        d = 0
        x = t
        while x > 1:
            x //= 10
            d += 1
        while fp % 10 == 0:
            fp //= 10
            d -= 1
        for j in range(d - 1, -1, -1):
            out[k + j] = 48 + fp % 10
            fp //= 10
        k += d
    return k


@njit(nogil=True)
def put_text(out, k, text):
    for j in range(len(text)):
        out[k + j] = text[j]
    return k + len(text)


_G1 = np.frombuffer(b"G1", np.uint8)
_WIDTH = np.frombuffer(b";WIDTH:", np.uint8)


@njit(nogil=True)
def path_text(xyz, e, f, w, pos, check_width, relative_e, e_reg, feed, has_feed, width, has_width, retracted,
              out):
    """The G1 lines of one path (``_segments_py``), as bytes in ``out``.

    xyz : (n, 3) the segments' end points; e, f, w : (n,) filament, feed, width; pos : (3,)
    the emitter's position (nan: unknown), set to the last value written on each axis; then
    the emitter's state: E register, feed rate (``has_feed``: one was written), width
    (``has_width``: one was written), filament retracted; out : uint8, at least
    ``BYTES_PER_SEGMENT * n`` long.

    Returns (length written: the lines joined by newlines, no newline at the end; the state
    after them: E register, feed, has_feed, width, has_width, retracted), or a length of -1
    when a value cannot be written here (and nothing changed).
    """
    n = len(e)
    q = np.empty((n, 3), np.int64)
    for k in range(n):
        for a in range(3):
            r, ok = scaled(xyz[k, a], 1000.0)
            if not ok:
                return -1, e_reg, feed, has_feed, width, has_width, retracted
            q[k, a] = r
    prev = np.zeros(3, np.int64)
    known = np.zeros(3, np.bool_)
    for a in range(3):
        r, ok = scaled(pos[a], 1000.0)
        prev[a] = r
        known[a] = ok and math.isfinite(pos[a])
    last = np.full(3, -1, np.int64)
    m = 0
    for k in range(n):
        wk = w[k]
        if check_width and wk > 0 and (not has_width or abs(wk - width) > 1e-6):
            r, ok = scaled(wk, 10000.0)
            if not ok:
                return -1, e_reg, feed, has_feed, width, has_width, retracted
            m = put_text(out, m, _WIDTH)
            m = put_scaled(out, m, wk < 0, r, 10000)
            out[m] = 10
            m += 1
            width, has_width = wk, True
        de = e[k]
        if relative_e:
            ev = de
        else:
            e_reg = e_reg + de
            ev = e_reg
        start = m
        m = put_text(out, m, _G1)
        words = False
        for a in range(3):
            if not known[a] or q[k, a] != prev[a]:
                out[m] = 32
                out[m + 1] = 88 + a
                m = put_scaled(out, m + 2, xyz[k, a] < 0, q[k, a], 1000)
                last[a] = k
                words = True
            prev[a] = q[k, a]
            known[a] = True
        if de != 0.0:
            if de < 0:
                retracted += -de
            else:
                x = retracted - de
                retracted = x if x > 0.0 else 0.0
            r, ok = scaled(ev, 100000.0)
            if not ok:
                return -1, e_reg, feed, has_feed, width, has_width, retracted
            out[m] = 32
            out[m + 1] = 69
            m = put_scaled(out, m + 2, ev < 0, r, 100000)
        elif not words:
            m = start                   # nothing moves: no line, the feed waits
            continue
        fk = f[k]
        if not has_feed or abs(fk - feed) > 1e-9:
            v = fk * 60.0
            r, ok = scaled(v, 1000.0)
            if not ok:
                return -1, e_reg, feed, has_feed, width, has_width, retracted
            out[m] = 32
            out[m + 1] = 70
            m = put_scaled(out, m + 2, v < 0, r, 1000)
            feed, has_feed = fk, True
        out[m] = 10
        m += 1
    for a in range(3):
        if last[a] >= 0:
            pos[a] = xyz[last[a], a]
    return m - 1 if m > 0 else 0, e_reg, feed, has_feed, width, has_width, retracted


@njit(nogil=True)
def format_fixed(values, d, out):
    """``fmt(v, d)`` of every value, joined by newlines, in ``out`` (at least 20 bytes a value):
    the length, or -1 if a value cannot be written here. For tests and :func:`warm_up`."""
    t = 1
    for _ in range(d):
        t *= 10
    m = 0
    for v in values:
        r, ok = scaled(v, float(t))
        if not ok:
            return -1
        m = put_scaled(out, m, v < 0, r, t)
        out[m] = 10
        m += 1
    return m


def warm_up() -> None:
    """Compile the kernels with the argument types of the emitter's calls."""
    xyz = np.array([[1.0, 2.0, 0.2], [1.5, 2.0, 0.2]])
    e, f, w = np.array([0.1, 0.0]), np.array([30.0, 30.0]), np.array([0.45, 0.45])
    out = np.empty(2 * BYTES_PER_SEGMENT, np.uint8)
    for relative_e in (True, False):
        path_text(xyz, e, f, w, np.full(3, np.nan), True, relative_e, 0.0, 0.0, False, 0.0, False, 0.0, out)
    format_fixed(np.array([1.25]), 3, np.empty(20, np.uint8))

"""The compiled reader of plain G0/G1 lines for :mod:`hybridfab.gcode.parser` (imported lazily:
numba is heavy).

:func:`scan_moves` reads the lines of a G-code text (its UTF-8 bytes, one ``\\n`` after each
line) from a given line on and applies every *plain* G0/G1 line to the parser's modal state
exactly as ``_Parser.move`` does, writing its move-table row. A plain line is, after spaces
and tabs: ``G0``/``G00``/``G1``/``G01`` (any case), then words made of one ASCII letter and a
decimal number ``[+-]digits[.digits]`` (or ``.digits``) separated by spaces or tabs, then
nothing or a ``;`` comment. It stops at the first line that is not plain (a comment line, any
other command, an A/B/C word, an exponent, a number too long to convert exactly, a byte
outside printable ASCII in the command...): the parser reads that line in Python and calls
the kernel again after it. Blank lines are skipped as the parser skips them.

Numbers are converted exactly as Python's ``float()`` converts them: a decimal with at most
2**53 as its digits (an integer ``m``) and at most 22 decimals (``k``) is ``m / 10**k`` in one
IEEE division of two exact doubles, which is the correctly rounded value (Clinger's fast
path); any longer number makes the line not plain. The arithmetic on the state is the
parser's, operation for operation (numba keeps IEEE semantics: no fast-math, no fused
multiply-add).
"""

from __future__ import annotations

import numpy as np

from formulations._jit import njit

#: state vectors shared with the parser (indices)
F_POS, F_OFF, F_E, F_UNIT, F_FEED, F_FEED_FACTOR, F_FLOW, F_WIDTH, F_HEIGHT = 0, 3, 6, 7, 8, 9, 10, 11, 12
N_F = 13
I_REL_XYZ, I_REL_E, I_REL_E_FIRST, I_PART, I_LAYER, I_FEAT = 0, 1, 2, 3, 4, 5
N_I = 6
#: float row columns: de, e_register, feed, width, height (start and end: their own buffer)
R_DE, R_EREG, R_FEED, R_WIDTH, R_HEIGHT = 0, 1, 2, 3, 4
N_RF = 5
#: int row columns: line, kind, part, layer, feature, code (0: G0, 1: G1)
R_LINE, R_KIND, R_PART, R_LAYER, R_FEAT, R_CODE = 0, 1, 2, 3, 4, 5
N_RI = 6

# Kind values (hybridfab.gcode.moves.Kind), as plain ints for the kernel
_PRINT, _TRAVEL, _RETRACT, _UNRETRACT, _Z_MOVE = 0, 1, 2, 3, 4
_P10 = np.array([float(10 ** k) for k in range(23)])     # every one an exact double
_MAX_M = 2 ** 53


@njit(nogil=True)
def _classify(s0, s1, s2, e0, e1, e2, de):
    """``parser._classify``."""
    if de > 1e-9:
        if e0 != s0 or e1 != s1 or e2 != s2:
            return _PRINT
        return _UNRETRACT
    if de < -1e-9:
        return _RETRACT
    if e0 != s0 or e1 != s1:
        return _TRAVEL
    if e2 != s2:
        return _Z_MOVE
    return _TRAVEL


@njit(nogil=True)
def scan_moves(buf, starts, i, n, fst, ist, pts, rf, ri, r):
    """Apply the plain G0/G1 lines from line index ``i`` on (module docstring).

    buf : uint8, the text's bytes with a ``\\n`` after every line; starts : int64 (n + 1,),
    the offset of every line and the end; fst / ist : the float / int modal state (``F_*`` /
    ``I_*``), read and updated; pts : (2, rows, 3) the start and end points of the rows;
    rf / ri : the float / int row buffers, one row per ``R_*`` column (``rf[R_DE, r]``); the
    rows are written from row ``r`` on. Returns (index of the first line not
    read, rows written so far).
    """
    p10 = _P10
    vals = np.zeros(5)              # X Y Z E F
    has = np.zeros(5, np.bool_)
    while i < n:
        a = starts[i]
        b = starts[i + 1] - 1           # the '\n'
        while a < b and (buf[a] == 32 or buf[a] == 9):
            a += 1
        if a == b:
            i += 1                      # blank line
            continue
        if buf[a] == 59:                # ';': a comment line
            return i, r
        e = a
        while e < b and buf[e] != 59:
            e += 1
        while e > a and (buf[e - 1] == 32 or buf[e - 1] == 9):
            e -= 1
        # the command word: G0, G00, G1 or G01
        if buf[a] != 71 and buf[a] != 103:
            return i, r
        p = a + 1
        if p < e and buf[p] == 48 and p + 1 < e and (buf[p + 1] == 48 or buf[p + 1] == 49):
            p += 1                      # G00 / G01
        if p >= e or (buf[p] != 48 and buf[p] != 49):
            return i, r
        g = np.int64(buf[p]) - 48
        p += 1
        if p < e and buf[p] != 32 and buf[p] != 9:
            return i, r
        for k in range(5):
            has[k] = False
        plain = True
        while plain:
            while p < e and (buf[p] == 32 or buf[p] == 9):
                p += 1
            if p >= e:
                break
            c = np.int64(buf[p])
            if 97 <= c <= 122:
                c -= 32
            if c < 65 or c > 90 or c == 65 or c == 66 or c == 67:     # not a letter, or A/B/C
                plain = False
                break
            p += 1
            neg = False
            if p < e and (buf[p] == 45 or buf[p] == 43):
                neg = buf[p] == 45
                p += 1
            m = 0
            nd = 0
            fd = 0
            while p < e and 48 <= buf[p] <= 57:
                m = m * 10 + (np.int64(buf[p]) - 48)
                nd += 1
                p += 1
                if m > _MAX_M:
                    plain = False
                    break
            if plain and p < e and buf[p] == 46:
                p += 1
                while p < e and 48 <= buf[p] <= 57:
                    m = m * 10 + (np.int64(buf[p]) - 48)
                    nd += 1
                    fd += 1
                    p += 1
                    if m > _MAX_M or fd > 22:
                        plain = False
                        break
            if not plain or nd == 0 or (p < e and buf[p] != 32 and buf[p] != 9):
                plain = False
                break
            v = m / p10[fd]
            if neg:
                v = -v
            k = -1
            if c == 88:
                k = 0
            elif c == 89:
                k = 1
            elif c == 90:
                k = 2
            elif c == 69:
                k = 3
            elif c == 70:
                k = 4
            if k >= 0:                  # other letters: read, not used (as the parser)
                vals[k] = v
                has[k] = True
        if not plain:
            return i, r
        # _Parser.move, operation for operation
        unit = fst[F_UNIT]
        if has[4]:
            fst[F_FEED] = vals[4] * unit / 60.0
        s0, s1, s2 = fst[F_POS], fst[F_POS + 1], fst[F_POS + 2]
        moved = False
        rel = ist[I_REL_XYZ] != 0
        for ax in range(3):
            if has[ax]:
                moved = True
                if rel:
                    fst[F_POS + ax] = fst[F_POS + ax] + vals[ax] * unit
                else:
                    fst[F_POS + ax] = vals[ax] * unit + fst[F_OFF + ax]
        de = 0.0
        if has[3]:
            rel_e = rel or ist[I_REL_E] != 0
            e_mm = vals[3] * unit
            if rel_e:
                de = e_mm
                fst[F_E] = fst[F_E] + e_mm
            else:
                de = e_mm - fst[F_E]
                fst[F_E] = e_mm
            de = de * fst[F_FLOW]
            if ist[I_REL_E_FIRST] < 0 and de > 0:
                ist[I_REL_E_FIRST] = 1 if rel_e else 0
        elif not moved:
            i += 1                      # feed rate only
            continue
        e0, e1, e2 = fst[F_POS], fst[F_POS + 1], fst[F_POS + 2]
        pts[0, r, 0] = s0
        pts[0, r, 1] = s1
        pts[0, r, 2] = s2
        pts[1, r, 0] = e0
        pts[1, r, 1] = e1
        pts[1, r, 2] = e2
        rf[R_DE, r] = de
        rf[R_EREG, r] = fst[F_E]
        rf[R_FEED, r] = fst[F_FEED] * fst[F_FEED_FACTOR]
        rf[R_WIDTH, r] = fst[F_WIDTH]
        rf[R_HEIGHT, r] = fst[F_HEIGHT]
        ri[R_LINE, r] = i + 1
        ri[R_KIND, r] = _classify(s0, s1, s2, e0, e1, e2, de)
        ri[R_PART, r] = ist[I_PART]
        ri[R_LAYER, r] = ist[I_LAYER]
        ri[R_FEAT, r] = ist[I_FEAT]
        ri[R_CODE, r] = g
        r += 1
        i += 1
    return i, r


def warm_up() -> None:
    """Compile :func:`scan_moves` with the argument types of the parser's calls."""
    text = b"G1 X1.5 Y-2 E.5 F600\nG0 Z1\n"
    buf = np.frombuffer(text, np.uint8)
    starts = np.array([0, 21, len(text)], np.int64)
    fst = np.zeros(N_F)
    fst[F_UNIT] = fst[F_FEED_FACTOR] = fst[F_FLOW] = 1.0
    ist = np.zeros(N_I, np.int64)
    scan_moves(buf, starts, 0, 2, fst, ist, np.zeros((2, 2, 3)), np.zeros((N_RF, 2)), np.zeros((N_RI, 2), np.int32),
               0)

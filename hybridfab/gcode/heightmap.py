"""The verifier's height map of the bed: what has been printed where, and how high.

``_Grid`` holds the height map (cells of ``cell_mm``) and which part raised each cell;
``_Dilations`` keeps, per head box, the maximum height under the box for every nozzle cell, updated
only where the grid was raised. ``_samples`` cuts moves into points every ``step`` mm and
``_blocks`` cuts a file into blocks at every change of labelled part, layer or printing height.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.ndimage import maximum_filter1d

from hybridfab.gcode.moves import Kind, ParsedGCode
from hybridfab.machine import HeadBox, Machine


class _Grid:
    """The height map and which part raised each cell."""

    def __init__(self, machine: Machine, cell_mm: float):
        (x0, x1), (y0, y1), _ = machine.limits
        self.cell = float(cell_mm)
        self.x0 = min(x0, 0.0) - 1.0
        self.y0 = min(y0, 0.0) - 1.0
        self.nx = int(math.ceil((max(x1, machine.bed.x_mm) + 1.0 - self.x0) / self.cell)) + 1
        self.ny = int(math.ceil((max(y1, machine.bed.y_mm) + 1.0 - self.y0) / self.cell)) + 1
        self.h = np.zeros((self.ny, self.nx))
        self.hmax = 0.0       # == h.max(), kept as cells are raised (h never goes down)
        self.owner = np.full((self.ny, self.nx), -1, dtype=np.int32)
        self.version = 0
        self._dirty: list[tuple[int, int, int, int, int]] = []   # (version, y0, y1, x0, x1), end exclusive
        self._mask_boxes: dict[int, tuple] = {}                  # id(mask) -> (mask, its bounding box)

    def _touched(self, iy: np.ndarray, ix: np.ndarray) -> None:
        self.version += 1
        self._dirty.append((self.version, int(iy.min()), int(iy.max()) + 1, int(ix.min()), int(ix.max()) + 1))

    def dirty_since(self, version: int) -> tuple[int, int, int, int] | None:
        """Bounding box (y0, y1, x0, x1; ends exclusive) of the cells raised after ``version``."""
        import bisect

        k = bisect.bisect_right(self._dirty, (version, math.inf))
        if k >= len(self._dirty):
            return None
        tail = self._dirty[k:]
        return (min(d[1] for d in tail), max(d[2] for d in tail), min(d[3] for d in tail),
                max(d[4] for d in tail))

    def cells(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        ix = np.clip(np.floor((xy[:, 0] - self.x0) / self.cell).astype(np.int64), 0, self.nx - 1)
        iy = np.clip(np.floor((xy[:, 1] - self.y0) / self.cell).astype(np.int64), 0, self.ny - 1)
        return iy, ix

    def raise_to(self, xy: np.ndarray, z: np.ndarray, part: np.ndarray) -> None:
        if not len(xy):
            return
        iy, ix = self.cells(xy)
        order = np.argsort(z, kind="stable")  # the highest write wins in fancy assignment
        iy, ix, z, part = iy[order], ix[order], z[order], part[order]
        higher = z > self.h[iy, ix]
        if not np.any(higher):
            return
        self.h[iy[higher], ix[higher]] = z[higher]
        self.owner[iy[higher], ix[higher]] = part[higher]
        self.hmax = max(self.hmax, float(z[higher].max()))
        self._touched(iy[higher], ix[higher])

    def raise_moves(self, start: np.ndarray, end: np.ndarray, rows: np.ndarray, step: float,
                    part: np.ndarray) -> None:
        """:meth:`raise_to` the points of :func:`_samples` (every ``step`` mm) of the moves
        ``rows`` (all of one part, ``part[rows]``), compiled: the same cells get the same values."""
        from hybridfab.gcode import _verify_kernels as kern

        if not len(rows):
            return
        box = np.empty(4, dtype=np.int64)
        top = kern.raise_moves(start, end, rows, step, MAX_PER_MOVE, self.h, self.owner, part,
                               self.x0, self.y0, self.cell, box)
        if top > -math.inf:
            self.hmax = max(self.hmax, float(top))
            self.version += 1
            self._dirty.append((self.version, int(box[0]), int(box[1]), int(box[2]), int(box[3])))

    def raise_mask(self, mask: np.ndarray, z: float, part: int) -> None:
        """Raise to ``z`` the cells of a boolean mask of the whole grid."""
        bb = self._mask_boxes.get(id(mask))
        if bb is None:
            iy, ix = np.nonzero(mask)
            bb = self._mask_boxes[id(mask)] = (mask, (int(iy.min()), int(iy.max()) + 1, int(ix.min()),
                                                      int(ix.max()) + 1) if len(iy) else None)
        if bb[1] is None:
            return
        y0, y1, x0, x1 = bb[1]
        self.raise_window(mask[y0:y1, x0:x1], y0, x0, z, part)

    def raise_window(self, sub: np.ndarray, y0: int, x0: int, z: float, part: int) -> None:
        """Raise to ``z`` the cells of the boolean mask ``sub`` whose corner cell is (y0, x0)."""
        y1, x1 = y0 + sub.shape[0], x0 + sub.shape[1]
        h = self.h[y0:y1, x0:x1]
        higher = sub & (h < z)
        if np.any(higher):
            h[higher] = z
            self.owner[y0:y1, x0:x1][higher] = part
            self.hmax = max(self.hmax, float(z))
            iy, ix = np.nonzero(higher)
            self._touched(iy + y0, ix + x0)

    def raise_footprint(self, sub: np.ndarray, y0: int, x0: int, z: float, part: int) -> None:
        """:meth:`raise_window`, compiled."""
        from hybridfab.gcode import _verify_kernels as kern

        box = np.empty(4, dtype=np.int64)
        if kern.raise_mask(self.h, self.owner, sub, y0, x0, z, part, box):
            self.hmax = max(self.hmax, float(z))
            self.version += 1
            self._dirty.append((self.version, int(box[0]), int(box[1]), int(box[2]), int(box[3])))

    def window(self, lo_mm: float, hi_mm: float) -> tuple[int, int]:
        """Cell offsets [a, b] whose centres lie within [lo, hi] mm of a point's cell centre."""
        a = int(math.ceil(lo_mm / self.cell - 1e-9))
        b = int(math.floor(hi_mm / self.cell + 1e-9))
        return a, b


def _window_max(arr: np.ndarray, a: int, b: int, axis: int) -> np.ndarray:
    """out[i] = max(arr[i + a .. i + b]) along ``axis``; cells beyond the grid count as 0."""
    size = b - a + 1
    if size <= 0:
        return np.zeros_like(arr)
    pad = abs(a) + abs(b) + size
    widths = [(0, 0)] * arr.ndim
    widths[axis] = (pad, pad)
    padded = np.pad(arr, widths)
    # with origin 0, maximum_filter1d's window at j is [j - size//2, j - size//2 + size - 1]
    full = maximum_filter1d(padded, size=size, axis=axis, mode="constant", cval=0.0)
    c = pad + a + size // 2
    idx = [slice(None)] * arr.ndim
    idx[axis] = slice(c, c + arr.shape[axis])
    return full[tuple(idx)]


def _dilate(grid: _Grid, box: HeadBox) -> np.ndarray:
    """D[q] = max height under the box when the nozzle is over cell q (1-D over Y for spans_x)."""
    ya, yb = grid.window(box.y_min_mm, box.y_max_mm)
    if box.spans_x:
        rows = grid.h.max(axis=1)
        return _window_max(rows, ya, yb, axis=0)
    xa, xb = grid.window(box.x_min_mm, box.x_max_mm)
    return _window_max(_window_max(grid.h, ya, yb, axis=0), xa, xb, axis=1)


class _Dilations:
    """:func:`_dilate` of every head box, kept up to date where the grid was raised since.

    Heights only go up, so a map is brought up to date from the cells raised since it was last
    exact: a box's 2-D map takes, where a raised rectangle meets its window, the max of its old
    value and the rectangle's highest cell in the window (:func:`dilate_raised`); the row
    maxima that the maps of boxes spanning X are made of take the max with the raised rows.
    Both are exact (a max has no round-off)."""

    def __init__(self, grid: _Grid):
        self.grid = grid
        self.maps: dict[str, list] = {}
        self._rows: list | None = None     # [version, h.max(axis=1)]

    def get(self, box: HeadBox) -> np.ndarray:
        g = self.grid
        ent = self.maps.get(box.name)
        if box.spans_x:                     # a spanning box's map is 1-D: cheap to redo from the rows
            if ent is None or ent[0] != g.version:
                ya, yb = g.window(box.y_min_mm, box.y_max_mm)
                ent = self.maps[box.name] = [g.version, _window_max(self._row_max(), ya, yb, axis=0)]
            return ent[1]
        if ent is None:     # the map of an empty grid, brought up to date below
            ent = self.maps[box.name] = [0, np.zeros_like(g.h)]
        if ent[0] != g.version:
            for r in self._raised_since(ent[0]):
                self._update(box, ent[1], r)
            ent[0] = g.version
        return ent[1]

    def _row_max(self) -> np.ndarray:
        g = self.grid
        if self._rows is None:
            self._rows = [0, np.zeros(g.ny)]
        if self._rows[0] != g.version:
            rows = self._rows[1]
            for y0, y1, x0, x1 in self._raised_since(self._rows[0]):
                np.maximum(rows[y0:y1], g.h[y0:y1, x0:x1].max(axis=1), out=rows[y0:y1])
            self._rows[0] = g.version
        return self._rows[1]

    def _raised_since(self, version: int) -> list[tuple[int, int, int, int]]:
        """Rectangles covering the cells raised after ``version``: each one raised, or their
        bounding box when that is no bigger than their sum."""
        import bisect

        d = self.grid._dirty
        tail = [r[1:] for r in d[bisect.bisect_right(d, (version, math.inf)):]]
        if len(tail) < 2:
            return tail
        union = self.grid.dirty_since(version)
        area = sum((y1 - y0) * (x1 - x0) for y0, y1, x0, x1 in tail)
        return [union] if (union[1] - union[0]) * (union[3] - union[2]) <= area else tail

    def _update(self, box: HeadBox, dmap: np.ndarray, r) -> None:
        """Bring ``dmap`` up to date for the cells of the raised rectangle ``r``."""
        from hybridfab.gcode import _verify_kernels as kern

        g = self.grid
        ya, yb = g.window(box.y_min_mm, box.y_max_mm)
        xa, xb = g.window(box.x_min_mm, box.x_max_mm)
        kern.dilate_raised(g.h, dmap, r[0], r[1], r[2], r[3], ya, yb, xa, xb)


#: most points one move is cut into by :func:`_samples`
MAX_PER_MOVE = 20000


def _samples(start: np.ndarray, end: np.ndarray, step: float, max_per_move: int = MAX_PER_MOVE):
    """Points along each segment every ``step`` mm: (row index, xy (k, 2), z (k,))."""
    d = np.linalg.norm(end[:, :2] - start[:, :2], axis=1)
    k = np.clip(np.ceil(d / step).astype(np.int64) + 1, 2, max_per_move)  # both ends always
    rows = np.repeat(np.arange(len(start)), k)
    offs = np.arange(k.sum()) - np.repeat(np.cumsum(k) - k, k)
    t = offs / np.maximum(np.repeat(k, k) - 1, 1)
    p = start[rows] + (end[rows] - start[rows]) * t[:, None]
    return rows, p[:, :2], p[:, 2]


def _blocks(parsed: ParsedGCode) -> np.ndarray:
    """Block index of every row: a new block at each change of part, layer or print height."""
    m = parsed.moves
    n = len(m)
    if n == 0:
        return np.zeros(0, dtype=np.int64)
    pz = np.where(m.kind == Kind.PRINT, np.round(m.end[:, 2], 4), np.nan)
    # carry the last print height forward so travels stay in the block of the print before
    idx = np.where(~np.isnan(pz), np.arange(n), 0)
    np.maximum.accumulate(idx, out=idx)
    zcarry = pz[idx]
    zcarry[np.isnan(zcarry)] = -1.0
    change = np.zeros(n, dtype=bool)
    change[1:] = (m.part[1:] != m.part[:-1]) | (m.layer[1:] != m.layer[:-1]) | \
                 (zcarry[1:] != zcarry[:-1])
    return np.cumsum(change)

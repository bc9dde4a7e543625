"""Shared pieces of the one-by-one pack solvers: a greedy placement in print order on a grid."""

from __future__ import annotations

import numpy as np

from formulations.pack.sequential import TOL_MM, SequentialLayout, SequentialPackProblem


def height_orders(problem: SequentialPackProblem) -> list[np.ndarray]:
    """Print orders to try: shortest first (the tallest last: nothing is printed after it), ties
    broken by the larger footprint first, then by the deeper one first."""
    H, s = problem.heights, problem.sizes
    area = np.prod(s, axis=1)
    a = np.lexsort((-area, H))
    b = np.lexsort((-s[:, 1], H))
    return [a] if np.array_equal(a, b) else [a, b]


def _free_mask(problem: SequentialPackProblem, rects_placed, placed, j: int, CX, CY) -> np.ndarray:
    """Where part j may go (centres CX, CY, arrays) with every placed part printed before it."""
    w, h = problem.sizes[j]
    x0, y0, x1, y1 = CX - w / 2, CY - h / 2, CX + w / 2, CY + h / 2
    g, m = problem.gap_mm, problem.margin_mm
    ok = np.ones(CX.shape, dtype=bool)
    for k, r in zip(placed, rects_placed):
        ok &= ~((r[0] < x1 + g - TOL_MM) & (x0 - g < r[2] - TOL_MM)
                & (r[1] < y1 + g - TOL_MM) & (y0 - g < r[3] - TOL_MM))
        for b in problem.boxes:
            if not problem.active(b, k):
                continue
            hit = (r[1] < y1 + b.y_max_mm + m - TOL_MM) & (y0 + b.y_min_mm - m < r[3] - TOL_MM)
            if not b.spans_x:
                hit &= (r[0] < x1 + b.x_max_mm + m - TOL_MM) & (x0 + b.x_min_mm - m < r[2] - TOL_MM)
            ok &= ~hit
    return ok


def greedy_place(problem: SequentialPackProblem, order, mode: str = "bottom_left",
                 step_mm: float = 1.0) -> SequentialLayout | None:
    """Each part in print ``order`` at a free grid position given the parts printed before it:
    ``bottom_left`` (least Y, then least X: tall parts stack along Y) or ``nearest`` (closest to
    the previous part in the problem's metric, the first one bottom-left). None when one does
    not fit."""
    lo, hi = problem.centre_bounds()
    centres = np.zeros((problem.n, 2))
    placed: list[int] = []
    rects: list[tuple] = []
    for j in order:
        j = int(j)
        if np.any(hi[j] < lo[j] - TOL_MM):
            return None
        xs = np.arange(lo[j, 0], hi[j, 0] + TOL_MM, step_mm)
        ys = np.arange(lo[j, 1], hi[j, 1] + TOL_MM, step_mm)
        xs = np.unique(np.r_[xs, hi[j, 0]])
        ys = np.unique(np.r_[ys, hi[j, 1]])
        CX, CY = np.meshgrid(xs, ys, indexing="xy")      # rows: y, columns: x
        ok = _free_mask(problem, rects, placed, j, CX, CY)
        if not ok.any():
            return None
        if mode == "nearest" and placed:
            p = centres[placed[-1]]
            dx, dy = np.abs(CX - p[0]), np.abs(CY - p[1])
            d = {"manhattan": dx + dy, "chebyshev": np.maximum(dx, dy)}.get(problem.cost, np.hypot(dx, dy))
            d = np.where(ok, d + 1e-9 * CY, np.inf)
            r, c = np.unravel_index(int(np.argmin(d)), d.shape)
        else:
            r = int(np.argmax(ok.any(axis=1)))           # least Y with a free cell
            c = int(np.argmax(ok[r]))                    # least X on that row
        centres[j] = (CX[r, c], CY[r, c])
        placed.append(j)
        w, h = problem.sizes[j]
        rects.append((centres[j, 0] - w / 2, centres[j, 1] - h / 2, centres[j, 0] + w / 2, centres[j, 1] + h / 2))
    return SequentialLayout(centres, tuple(int(k) for k in order))


def column_place(problem: SequentialPackProblem, order) -> SequentialLayout | None:
    """The parts in a column along Y in print ``order``, centred on the bed in X and Y, each
    behind the one printed before it by the gap the boxes reaching that one need (the earlier
    part in front of the later one). None when the column does not fit."""
    s = problem.sizes
    order = [int(k) for k in order]
    gaps = []
    for i in order[:-1]:
        g = problem.gap_mm
        for b in problem.boxes:
            if problem.active(b, i):
                g = max(g, b.gaps(problem.margin_mm)[2])
        gaps.append(g)
    depth = float(s[order, 1].sum() + sum(gaps))
    usable = np.asarray(problem.bed_mm) - 2 * problem.edge_mm
    if depth > usable[1] + TOL_MM or s[:, 0].max() > usable[0] + TOL_MM:
        return None
    c = np.zeros((problem.n, 2))
    c[:, 0] = problem.bed_mm[0] / 2
    y = (problem.bed_mm[1] - depth) / 2
    for k, i in enumerate(order):
        c[i, 1] = y + s[i, 1] / 2
        y += s[i, 1] + (gaps[k] if k < len(gaps) else 0.0)
    return SequentialLayout(c, tuple(order))


def best_greedy(problem: SequentialPackProblem, step_mm: float = 1.0) -> SequentialLayout | None:
    """The cheapest feasible placement over the height orders: the greedy placements in both
    modes and the plain column."""
    best, best_v = None, np.inf
    for o in height_orders(problem):
        for mode in ("bottom_left", "nearest", "column"):
            s = column_place(problem, o) if mode == "column" else greedy_place(problem, o, mode, step_mm)
            if s is not None and not problem.violations(s):
                v = problem.objective(s)
                if v < best_v:
                    best, best_v = s, v
    return best

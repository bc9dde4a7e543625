"""Shared pieces of the pack solvers: a bottom-left start and a repair of overlapping placements."""

from __future__ import annotations

import numpy as np

from formulations.pack.problem import TOL_MM, PackProblem


def bottom_left(problem: PackProblem, order) -> np.ndarray | None:
    """Bottom-left placement in ``order``: each rectangle at the lowest, then leftmost, free
    position among the corners of those already placed. Returns centres (n, 2) or None."""
    lo, hi = problem.centre_bounds()
    sizes = problem.sizes
    placed: list[int] = []
    centres = np.zeros((problem.n, 2))
    m = problem.margin_mm
    for i in order:
        w, h = sizes[i]
        xs = {m} | {centres[j, 0] + sizes[j, 0] / 2 for j in placed}
        ys = {m} | {centres[j, 1] + sizes[j, 1] / 2 for j in placed}
        best = None
        for y in sorted(ys):
            cy = y + h / 2
            if cy > hi[i, 1] + TOL_MM:
                break
            for x in sorted(xs):
                cx = x + w / 2
                if cx > hi[i, 0] + TOL_MM:
                    break
                if _free(problem, centres, placed, i, cx, cy):
                    best = (cx, cy)
                    break
            if best:
                break
        if best is None:
            return None
        centres[i] = best
        placed.append(int(i))
    return centres


def _free(problem, centres, placed, i, cx, cy) -> bool:
    if not placed:
        return True
    p = np.asarray(placed)
    s = problem.sizes
    dx = np.abs(centres[p, 0] - cx) < (s[p, 0] + s[i, 0]) / 2 - TOL_MM
    dy = np.abs(centres[p, 1] - cy) < (s[p, 1] + s[i, 1]) / 2 - TOL_MM
    return not np.any(dx & dy)


def greedy_start(problem: PackProblem, rng=None, tries: int = 4,
                 fixed_orders: bool = True) -> np.ndarray | None:
    """The cheapest feasible bottom-left placement over a few orders (largest first, deepest
    first, then ``tries`` random orders from ``rng``), or None when none fits."""
    area = np.prod(problem.sizes, axis=1)
    orders = [np.argsort(-area, kind="stable"), np.argsort(-problem.sizes[:, 1], kind="stable")]
    if not fixed_orders:
        orders = []
    if rng is not None:
        orders += [rng.permutation(problem.n) for _ in range(tries)]
    best, best_v = None, np.inf
    for o in orders:
        c = bottom_left(problem, o)
        if c is not None and not problem.violations(c):
            v = problem.objective(c)
            if v < best_v:
                best, best_v = c, v
    return best


def repair(problem: PackProblem, centres: np.ndarray, sweeps: int = 40) -> np.ndarray:
    """Clip into the bed and push overlapping pairs apart along their shallower axis (all pairs
    at once per sweep, half the penetration each)."""
    lo, hi = problem.centre_bounds()
    hi = np.maximum(lo, hi)
    c = np.clip(np.array(centres, dtype=float), lo, hi)
    s = problem.sizes
    n = problem.n
    need = (s[:, None, :] + s[None, :, :]) / 2
    tie = np.where(np.arange(n)[:, None] < np.arange(n)[None, :], -1.0, 1.0)
    eye = np.eye(n, dtype=bool)
    for _ in range(sweeps):
        d = c[:, None, :] - c[None, :, :]
        pen = need - np.abs(d)
        over = (pen[..., 0] > TOL_MM) & (pen[..., 1] > TOL_MM) & ~eye
        if not over.any():
            break
        ax_y = pen[..., 1] < pen[..., 0]                       # push along the shallower axis
        amount = np.where(ax_y, pen[..., 1], pen[..., 0]) / 2 + TOL_MM
        dist = np.where(ax_y, d[..., 1], d[..., 0])
        sign = np.where(dist > 0, 1.0, np.where(dist < 0, -1.0, tie))
        push = np.where(over, amount * sign, 0.0)
        c[:, 0] += np.sum(np.where(~ax_y, push, 0.0), axis=1)
        c[:, 1] += np.sum(np.where(ax_y, push, 0.0), axis=1)
        c = np.clip(c, lo, hi)
    return c


def penalty(problem: PackProblem, centres: np.ndarray) -> float:
    """Overlap area plus area outside the bed (mm^2): 0 for a feasible placement."""
    c = np.asarray(centres, dtype=float)
    s = problem.sizes
    pen = (s[:, None, :] + s[None, :, :]) / 2 - np.abs(c[:, None, :] - c[None, :, :])
    pen = np.clip(pen, 0, None)
    ov = np.triu(pen[..., 0] * pen[..., 1], 1).sum()
    lo, hi = problem.centre_bounds()
    out = np.clip(lo - c, 0, None) + np.clip(c - hi, 0, None)
    return float(ov + np.sum(out * s[:, ::-1]))

"""From a :class:`TransitionProblem` to the pieces a path parametrisation works on.

Each piece is a :class:`LineArcPath` (corners rounded by arcs of deviation at most δ) with its
graded grid; pieces meet at corners that are not rounded, where the head stops. Both the TOPPRA
instance and the SOCP are built from the same pieces, so they solve the same discretised problem.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from formulations.tolerances import TOL
from formulations.transition.path import LineArcPath, graded_grid, split_pieces
from formulations.transition.problem import TransitionProblem
from formulations.transition.profiles import segment_limits


@dataclass(frozen=True)
class Piece:
    """path : the rounded sub-path;  grid : (N+1,) float, mm -- gridpoints from 0 to its length."""

    path: LineArcPath
    grid: np.ndarray

    def derivatives(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """q'(s_i) (N+1, 3) and the curvature vectors q''(s_i) on both sides of every gridpoint,
        (N+1, 3) each (they differ at line/arc joints; the limits must hold with both)."""
        g = self.grid
        return self.path(g, 1), self.path(g, 2, side="left"), self.path(g, 2, side="right")


def _tangent_caps(problem: TransitionProblem, w: np.ndarray) -> np.ndarray:
    """Keep arcs that touch a lift/lower column within ``lift_radius_mm`` of it (horizontally),
    so that a rounded corner never cuts below the safe height away from the start and end."""
    n_corner = w.shape[0] - 2
    caps = np.full(n_corner, np.inf)
    if problem.z_safe_mm is None:
        return caps
    ends = problem.waypoints[[0, -1], :2]
    for i in range(n_corner):
        z_adj = w[i:i + 3, 2]
        if np.min(z_adj) < problem.z_safe_mm - TOL.position_mm:
            r = float(np.min(np.linalg.norm(ends - w[i + 1, :2], axis=1)))
            caps[i] = max(0.0, 0.999 * (problem.lift_radius_mm - r))
    return caps


def rounded_pieces(problem: TransitionProblem, h0_mm: float = 0.005, ratio: float = 1.4,
                   h_max_mm: float = 2.0, arc_step_deg: float = 2.5) -> list[Piece]:
    """The problem's polyline as rounded pieces with graded grids (see :func:`graded_grid`).

    A piece that is a single straight line also gets its trapezoid's switch points as
    gridpoints, so that its discretised optimum equals the exact rest-to-rest profile.
    """
    pieces = []
    for sub in split_pieces(problem.waypoints, problem.deviation_mm):
        path = LineArcPath(sub, problem.deviation_mm, _tangent_caps(problem, sub))
        extra = None
        if sub.shape[0] == 2:
            L, v, a = segment_limits(sub[1] - sub[0], problem.vmax_mm_s[:3], problem.amax_mm_s2[:3],
                                     problem.path_vmax_mm_s, problem.path_amax_mm_s2)
            d_acc = min(float(v * v / (2 * a)), float(L) / 2)
            extra = np.array([d_acc, float(L) - d_acc])
        pieces.append(Piece(path, graded_grid(path, h0_mm, ratio, h_max_mm, arc_step_deg, extra)))
    return pieces


def path_caps(problem: TransitionProblem) -> tuple[float, float] | None:
    """(speed, acceleration) caps along the path, or None when neither is set; a missing one is
    replaced by a value no move can reach (the norm of the per-axis limits)."""
    if problem.path_vmax_mm_s is None and problem.path_amax_mm_s2 is None:
        return None
    v = problem.path_vmax_mm_s or 1.01 * float(np.linalg.norm(problem.vmax_mm_s[:3]))
    a = problem.path_amax_mm_s2 or 1.01 * float(np.linalg.norm(problem.amax_mm_s2[:3]))
    return float(v), float(a)

"""The TOPPRA instance for one rounded piece (builds; does not solve).

Joints are X, Y, Z of the arc-length parametrised :class:`LineArcPath`; when the problem caps
the speed or acceleration along the path, a fourth virtual joint ``q4(s) = s`` carries them
(``|q4'| = 1``, ``q4'' = 0``, so its limits bound ``ṡ`` and ``s̈`` directly). Every TOPPRA choice
is explicit (STYLE.md: its auto-selection crashes and a misspelt parametrizer is ignored):
solver wrapper ``seidel``, interpolation discretisation, our own gridpoints; the acceleration
constraint sees both sides of each line/arc joint.
"""

from __future__ import annotations

import numpy as np

from formulations.transition.problem import TransitionProblem
from formulations.transition.rounded import Piece, path_caps


def _two_sided_acceleration(alim: np.ndarray):
    """Joint acceleration limits with the path's curvature on both sides of every gridpoint.

    toppra's ``JointAccelerationConstraint`` evaluates ``q''`` once per gridpoint, so at a
    line/arc joint it sees one side only and the other goes unchecked; this one stacks both
    (``a = [q', q']``, ``b = [q''(s-), q''(s+)]``), in the interpolation discretisation.
    """
    from toppra.constraint.linear_constraint import LinearConstraint, canlinear_colloc_to_interpolate

    class TwoSidedAcceleration(LinearConstraint):
        def __init__(self):
            super().__init__()
            self.alim = np.asarray(alim, dtype=float)
            self.dof = self.alim.shape[0]
            self.identical = True

        def compute_constraint_params(self, path, gridpoints, *args, **kwargs):
            dof = self.dof
            ps = path(gridpoints, 1)
            pss_l = path.second_left(gridpoints)
            pss_r = path(gridpoints, 2)
            a = np.hstack([ps, ps])
            b = np.hstack([pss_l, pss_r])
            F = np.vstack([np.eye(2 * dof), -np.eye(2 * dof)])
            g = np.r_[self.alim[:, 1], self.alim[:, 1], -self.alim[:, 0], -self.alim[:, 0]]
            return canlinear_colloc_to_interpolate(a, b, np.zeros_like(a), F, g, None, None, gridpoints,
                                                   identical=True)

    return TwoSidedAcceleration()


def _path_class():
    from toppra.interpolator import AbstractGeometricPath

    class ToppraLineArcPath(AbstractGeometricPath):
        def __init__(self, piece_path, caps: bool):
            self._p = piece_path
            self._caps = caps

        def __call__(self, path_positions, order=0):
            s = np.asarray(path_positions, dtype=float)
            q = self._p(s, order)
            if not self._caps:
                return q
            extra = {0: s, 1: np.ones_like(s), 2: np.zeros_like(s)}[order]
            if q.ndim == 1:
                return np.r_[q, extra]
            return np.c_[q, np.atleast_1d(extra)]

        def second_left(self, path_positions):
            s = np.asarray(path_positions, dtype=float)
            q = self._p(s, 2, side="left")
            return np.c_[q, np.zeros_like(s)] if self._caps else q

        @property
        def dof(self):
            return 4 if self._caps else 3

        @property
        def path_interval(self):
            return np.array([0.0, self._p.length])

    return ToppraLineArcPath


def build_toppra(problem: TransitionProblem, piece: Piece):
    """A ``toppra.algorithm.TOPPRA`` instance for ``piece``: call
    ``compute_parameterization(0, 0)`` and read ``problem_data.return_code`` / ``sd_vec``."""
    import toppra.algorithm as algo
    import toppra.constraint as constraint

    caps = path_caps(problem)
    vmax = list(problem.vmax_mm_s[:3])
    amax = list(problem.amax_mm_s2[:3])
    if caps is not None:
        vmax.append(caps[0])
        amax.append(caps[1])
    vlim = np.array([[-v, v] for v in vmax])
    alim = np.array([[-a, a] for a in amax])
    path = _path_class()(piece.path, caps is not None)
    pc_vel = constraint.JointVelocityConstraint(vlim)
    pc_acc = _two_sided_acceleration(alim)
    return algo.TOPPRA([pc_vel, pc_acc], path, gridpoints=np.asarray(piece.grid, dtype=float),
                       solver_wrapper="seidel", parametrizer="ParametrizeConstAccel")

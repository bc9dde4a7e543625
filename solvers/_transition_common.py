"""Shared by the transition solvers: wrap a motion in its retract and unretract."""

from __future__ import annotations

import numpy as np

from formulations.transition import TimedPath, TransitionProblem
from formulations.transition.timed import Samples, assemble, e_block


def with_retract(problem: TransitionProblem, motion: list[Samples]) -> TimedPath:
    """Retract at the start point, the motion blocks (E held at ``-retract_mm``), unretract."""
    r = problem.retract_mm
    blocks = []
    if r > 0:
        blocks.append(e_block(problem.waypoints[0], 0.0, -r, problem.e_speed_mm_s, problem.e_accel_mm_s2))
    for b in motion:
        q = b.q.copy()
        q[:, 3] = -r
        blocks.append(Samples(b.t, q, b.v))
    if r > 0:
        blocks.append(e_block(problem.waypoints[-1], -r, r, problem.e_speed_mm_s, problem.e_accel_mm_s2))
    if not blocks:
        z = np.zeros((1, 4))
        z[0, :3] = problem.waypoints[0]
        blocks = [Samples(np.zeros(1), z, np.zeros((1, 4)))]
    return assemble(blocks)

"""``transition/closed_form``: the thesis' eq. 3-15..3-20 on the polyline length.

One triangular/trapezoidal profile between ``v_motion`` and ``v_max`` over the whole path length,
as if the path were straight. Kept for comparison: with corners (a velocity jump) or with
``v_motion > 0`` (a retract always starts from rest) the profile is not feasible, and the
problem's checker says so (the Result is then NO_SOLUTION; ``extra["claimed_duration_s"]``
keeps the formula's number). ``options.backend["v_motion_mm_s"]`` (default 0) sets v_motion.
"""

from __future__ import annotations

import numpy as np

from formulations.transition import TransitionProblem, closed_form_time, retract_time, segment_limits
from formulations.transition.path import dedupe
from formulations.transition.timed import Samples, line_block
from solvers._transition_common import with_retract
from solvers.base import Raw, Solver
from solvers.registry import register
from solvers.result import Status, StopReason

#: the corner is entered and left this far apart in time (a velocity jump shows as huge accel)
CORNER_DT_S = 1e-9


def _profile(L: float, vm: float, v: float, a: float):
    """Breakpoints (t, s, speed) of the profile vm -> (peak) -> vm over length L."""
    C = (v * v - vm * vm) / a
    if L <= C:
        vp = float(np.sqrt(vm * vm + a * L))
        tp = (vp - vm) / a
        return np.array([0, tp, 2 * tp]), np.array([0, L / 2, L]), np.array([vm, vp, vm])
    ta = (v - vm) / a
    da = (v * v - vm * vm) / (2 * a)
    tc = (L - 2 * da) / v
    return (np.array([0, ta, ta + tc, 2 * ta + tc]), np.array([0, da, L - da, L]),
            np.array([vm, v, v, vm]))


def _t_of_s(s, tb, sb, vb, a):
    """Time and speed at arc length s on the piecewise constant-acceleration profile."""
    k = min(int(np.searchsorted(sb, s, side="right")) - 1, len(sb) - 2)
    v0, v1 = vb[k], vb[k + 1]
    acc = 0.0 if v0 == v1 else (a if v1 > v0 else -a)
    ds = s - sb[k]
    if acc == 0.0:
        return tb[k] + ds / v0, v0
    vs = float(np.sqrt(max(v0 * v0 + 2 * acc * ds, 0.0)))
    return tb[k] + (vs - v0) / acc, vs


@register("transition", "closed_form")
class ClosedFormTransition(Solver):
    """thesis eq. 3-15..3-20: one trapezoid over the path length (for comparison)"""

    exact = False
    problems = (TransitionProblem,)
    supports_costs = ("duration",)
    requires = ()
    backend_options = {"v_motion_mm_s": 0.0}

    @classmethod
    def promises_solution(cls, problem) -> bool:
        """Only a straight move (no corner, no retract) has a feasible single trapezoid."""
        if not isinstance(problem, TransitionProblem) or problem.retract_mm > 0:
            return False
        d = np.diff(dedupe(problem.waypoints), axis=0)
        if len(d) <= 1:
            return True
        u = d / np.linalg.norm(d, axis=1, keepdims=True)
        return bool(np.all(np.einsum("ij,ij->i", u[1:], u[:-1]) > 1 - 1e-12))
    deterministic = True

    def _solve(self, problem: TransitionProblem, options, ctx) -> Raw:
        vm0 = float(options.backend.get("v_motion_mm_s", 0.0))
        w = dedupe(problem.waypoints)
        seg = w[1:] - w[:-1]
        Ls, vs, as_ = segment_limits(seg, problem.vmax_mm_s[:3], problem.amax_mm_s2[:3],
                                     problem.path_vmax_mm_s, problem.path_amax_mm_s2)
        vertical = np.linalg.norm(seg[:, :2], axis=1) <= 1e-9
        blocks, claimed, k = [], 0.0, 0
        while k < len(Ls):
            if vertical[k]:   # the lift and the lowering: rest-to-rest moves of their own
                blocks.append(line_block(w[k], w[k + 1], 0.0, float(vs[k]), float(as_[k])))
                claimed += blocks[-1].t[-1]
                k += 1
                continue
            j = k
            while j < len(Ls) and not vertical[j]:
                j += 1
            v, a = float(vs[k:j].min()), float(as_[k:j].min())
            vm = min(vm0, v)
            claimed += float(closed_form_time(Ls[k:j].sum(), vm, v, a))
            blocks.append(self._travel(w[k:j + 1], Ls[k:j], vm, v, a))
            k = j
        sol = with_retract(problem, blocks)
        claimed += 2 * retract_time(problem.retract_mm, problem.e_speed_mm_s, problem.e_accel_mm_s2) \
            if problem.retract_mm > 0 else 0.0
        return Raw(Status.FEASIBLE, sol, stop_reason=StopReason.CONVERGED,
                   extra={"claimed_duration_s": claimed, "v_motion_mm_s": vm0})

    @staticmethod
    def _travel(w, Ls, vm, v, a) -> Samples:
        """The XY travel as one profile vm -> v -> vm over the polyline's length (corners
        included: there the velocity vector jumps, which the problem's checker reports)."""
        L = float(Ls.sum())
        tb, sb, vb = _profile(L, vm, v, a)
        units = (w[1:] - w[:-1]) / Ls[:, None]
        s_corner = np.cumsum(Ls)[:-1]
        events = sorted(set(sb.tolist()) | set(s_corner.tolist()))
        t_out, q_out, v_out = [], [], []
        cum = np.r_[0.0, np.cumsum(Ls)]
        for s in events:
            t, sp = _t_of_s(s, tb, sb, vb, a)
            k = min(int(np.searchsorted(cum, s, side="right")) - 1, len(Ls) - 1)
            pos = w[k] + (s - cum[k]) * units[k]
            if s in s_corner and sp > 0:
                t_out += [t, t + CORNER_DT_S]
                q_out += [pos, pos]
                v_out += [sp * units[k - 1], sp * units[k]]
                continue
            t_out.append(t)
            q_out.append(pos)
            v_out.append(sp * units[k])
        q = np.zeros((len(t_out), 4))
        q[:, :3] = q_out
        vel = np.zeros((len(t_out), 4))
        vel[:, :3] = v_out
        return Samples(np.array(t_out), q, vel)

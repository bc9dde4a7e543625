"""Transitions between print blocks from a machine profile: the ``transition`` stage's problem
and the vectorised ``stop`` cost, with the machine's limits filled in.

``transition_problem(machine, start, end, z_safe_mm, ...)`` builds a
:class:`~formulations.transition.TransitionProblem` for one move (solve it with any
``transition`` solver); ``stop_times(machine, starts, ends, z_safe_mm)`` times many
lift-travel-lower transitions at once (rest to rest per segment, the planner's inner-loop cost).
"""

from __future__ import annotations

import numpy as np

from formulations.transition import (
    TransitionProblem,
    lift_travel_time_batch,
    retract_time,
    stop_time_batch,
    transition_waypoints,
)


def motion_limits(machine) -> dict:
    """Per-axis limits (X, Y, Z, E) and the travel caps of a machine profile."""
    m = machine.motion
    return {"vmax_mm_s": np.array(m.max_feed_mm_s.as_tuple(), dtype=float),
            "amax_mm_s2": np.array(m.max_accel_mm_s2.as_tuple(), dtype=float),
            "path_vmax_mm_s": float(m.travel_speed_mm_s),
            "path_amax_mm_s2": float(m.accel_travel_mm_s2)}


def transition_problem(machine, start, end, z_safe_mm: float | None, *, via=None, deviation_mm: float = 0.0,
                       retract_mm: float = 0.8, retract_speed_mm_s: float | None = 35.0,
                       lift_radius_mm: float = 5.0, name: str = "") -> TransitionProblem:
    """The transition ``start -> (lift) -> via... -> (lower) -> end`` on ``machine``.

    start, end : (3,) float, mm;  z_safe_mm : travel height (None: no lift)
    via : (k, 2) XY or (k, 3) XYZ corners;  deviation_mm : δ for rounded solvers (toppra, socp)
    """
    lim = motion_limits(machine)
    return TransitionProblem(
        transition_waypoints(start, end, z_safe_mm, via), lim["vmax_mm_s"], lim["amax_mm_s2"],
        path_vmax_mm_s=lim["path_vmax_mm_s"], path_amax_mm_s2=lim["path_amax_mm_s2"],
        deviation_mm=deviation_mm, z_safe_mm=z_safe_mm, lift_radius_mm=lift_radius_mm,
        retract_mm=retract_mm, retract_speed_mm_s=retract_speed_mm_s,
        retract_accel_mm_s2=machine.motion.accel_retract_mm_s2, name=name)


def retract_pair_s(machine, retract_mm: float = 0.8, retract_speed_mm_s: float = 35.0) -> float:
    """Time of one retract plus one unretract at rest, s."""
    m = machine.motion
    if retract_mm <= 0:
        return 0.0
    v = min(m.max_feed_mm_s.e, retract_speed_mm_s)
    a = min(m.max_accel_mm_s2.e, m.accel_retract_mm_s2)
    return 2.0 * retract_time(retract_mm, v, a)


def stop_times(machine, starts, ends, z_safe_mm, *, retract_mm: float = 0.8,
               retract_speed_mm_s: float = 35.0) -> np.ndarray:
    """``stop`` times of many lift-travel-lower transitions, s.

    starts, ends : (B, 3) float, mm;  z_safe_mm : float or (B,)  ->  (B,) float, s
    """
    lim = motion_limits(machine)
    return lift_travel_time_batch(starts, ends, z_safe_mm, lim["vmax_mm_s"][:3], lim["amax_mm_s2"][:3],
                                  lim["path_vmax_mm_s"], lim["path_amax_mm_s2"],
                                  extra_s=retract_pair_s(machine, retract_mm, retract_speed_mm_s))


def stop_times_polylines(machine, waypoints, *, retract_mm: float = 0.8,
                         retract_speed_mm_s: float = 35.0) -> np.ndarray:
    """``stop`` times of (B, n, 3) padded polylines (see ``stop_time_batch``), s."""
    lim = motion_limits(machine)
    return stop_time_batch(waypoints, lim["vmax_mm_s"][:3], lim["amax_mm_s2"][:3], lim["path_vmax_mm_s"],
                           lim["path_amax_mm_s2"], extra_s=retract_pair_s(machine, retract_mm, retract_speed_mm_s))

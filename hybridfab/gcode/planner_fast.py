"""The look-ahead planner of :mod:`hybridfab.gcode.planner`, compiled with numba.

Same blocks, same junction models, same passes, same refresh rule and the same floating-point
operations in the same order as the reference :class:`~hybridfab.gcode.planner.TimeMachine`
(``tests/test_gcode_planner_fast.py`` checks them equal to 1e-9 relative on the fixtures), but
one compiled loop over the whole move stream instead of a Python object per block: about
100x faster. The reference class stays the readable specification.

Input is columnar: per row an XYZE delta, a feed rate, an action (skip, synchronise, move), a
travel flag and the index of the limit set in effect (a row of :func:`limits_row` in a table).
"""

from __future__ import annotations

import numpy as np

from hybridfab.gcode.planner import (
    PlannerLimits,
)

SKIP, SYNC, MOVE = 0, 1, 2
MODELS = {"jerk": 0, "junction_deviation": 1, "klipper": 2}
LOOKAHEADS = {"prusaslicer25": 0, "marlin": 1}
N_LIMIT_COLUMNS = 21


def limits_row(lim: PlannerLimits) -> np.ndarray:
    """(21,) float: a limit set as the kernel reads it (the column order of ``_planner_kernel.plan``)."""
    if lim.corner_model not in MODELS:
        raise ValueError(f"unknown corner model {lim.corner_model!r}; known: {', '.join(MODELS)}")
    return np.array([*lim.max_feed_mm_s, *lim.max_accel_mm_s2, *lim.jerk_mm_s, lim.accel_print_mm_s2,
                     lim.accel_travel_mm_s2, lim.accel_retract_mm_s2, lim.min_travel_rate_mm_s,
                     lim.min_extruding_rate_mm_s, MODELS[lim.corner_model], lim.junction_deviation_mm,
                     lim.square_corner_velocity_mm_s, lim.minimum_cruise_ratio], dtype=np.float64)


def plan_times(delta: np.ndarray, feed_mm_s: np.ndarray, action: np.ndarray, travel: np.ndarray,
               lim_id: np.ndarray, table: np.ndarray, lookahead: str = "prusaslicer25") -> np.ndarray:
    """(n,) s: the planned time of every row.

    delta : (n, 4) float, mm;  feed_mm_s : (n,) float;  action : (n,) int (SKIP, SYNC, MOVE)
    travel : (n,) bool (PrusaSlicer's travel acceleration);  lim_id : (n,) int into ``table``
    table : (L, 21) float, rows of :func:`limits_row`;  lookahead : "prusaslicer25" | "marlin"
    """
    if lookahead not in LOOKAHEADS:
        raise ValueError(f"unknown lookahead {lookahead!r}; known: {', '.join(LOOKAHEADS)}")
    from hybridfab.gcode._planner_kernel import plan as kernel

    n = len(feed_mm_s)
    return kernel(np.ascontiguousarray(delta, dtype=np.float64).reshape(n, 4),
                  np.ascontiguousarray(feed_mm_s, dtype=np.float64), np.ascontiguousarray(action, dtype=np.int64),
                  np.ascontiguousarray(travel, dtype=np.bool_), np.ascontiguousarray(lim_id, dtype=np.int64),
                  np.ascontiguousarray(table, dtype=np.float64).reshape(-1, N_LIMIT_COLUMNS),
                  LOOKAHEADS[lookahead], np.zeros(n))

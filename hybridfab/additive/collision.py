"""Collision regions: each part's rectangle grown by the head boxes that can reach a neighbour.

A head box (``hybridfab.machine.HeadBox``) is an xy rectangle relative to the nozzle tip whose
lowest point is ``z_min_mm`` above the tip. While the nozzle prints part j at height z, the
box sweeps ``rect_j (+) box`` at heights above ``z + z_min``; it hits part i when the two
overlap in xy and part i's top is above ``z + z_min``. Which boxes matter depends on how tall
the neighbours can be at that moment, i.e. on the strategy (:mod:`hybridfab.additive.strategy`).

Growing both rectangles by half of the box's larger extent on each axis keeps every pair apart
by the whole extent, whichever of the two is printed first, so collision regions stay
symmetric (the thesis' eq. 3-1..3-3 per box). Boxes spanning the whole X axis (the gantry beam)
cannot be avoided by distance; the strategy turns them into height limits instead.
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np

from hybridfab.machine import HeadBox


def reaching_boxes(boxes: Iterable[HeadBox], neighbour_top_above_tip_mm: float,
                   z_clearance_mm: float = 0.0) -> list[HeadBox]:
    """Boxes (not spanning X) whose lowest point is below a neighbour top that is
    ``neighbour_top_above_tip_mm`` above the nozzle tip, with a vertical safety margin."""
    return [b for b in boxes if not b.spans_x
            and b.z_min_mm < neighbour_top_above_tip_mm + z_clearance_mm]


def head_growth_mm(boxes: Iterable[HeadBox]) -> np.ndarray:
    """(2,) growth per side in x and y: half the largest reach of the given boxes."""
    g = np.zeros(2)
    for b in boxes:
        if b.spans_x:
            continue
        g[0] = max(g[0], max(abs(b.x_min_mm), abs(b.x_max_mm)) / 2)
        g[1] = max(g[1], max(abs(b.y_min_mm), abs(b.y_max_mm)) / 2)
    return g


def collision_rect(rect_min, rect_max, growth_mm, spacing_mm: float) -> tuple[np.ndarray, np.ndarray]:
    """The rectangle grown by the head growth and half the spacing on every side.

    rect_min, rect_max : (2,) float, mm. Two parts whose collision rectangles do not overlap are
    at least ``2 * growth + spacing`` apart on some axis.
    """
    grow = np.asarray(growth_mm, dtype=float) + spacing_mm / 2
    return np.asarray(rect_min, float) - grow, np.asarray(rect_max, float) + grow

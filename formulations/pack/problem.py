"""The pack stage: place rectangles (collision regions) on the bed (thesis §3.5).

Rectangle i has size ``(w_i, h_i)`` and centre ``(x_i, y_i)``. Constraints:

- inside the bed, ``margin_mm`` from its edges: ``m + w_i/2 <= x_i <= W - m - w_i/2`` and the
  same in y;
- no overlap (eq. 3-4, 3-5): for every pair, ``|x_i - x_j| >= (w_i + w_j)/2`` or
  ``|y_i - y_j| >= (h_i + h_j)/2``.

Objective: ``cost(problem, centres)``, by default the shortest closed tour over the centres
(:class:`~formulations.pack.costs.TourCost`, thesis eq. 3-8..3-14); any callable plugs in.

Solution: ``centres : (n, 2) float, mm`` in the bed frame (origin at the front-left corner).

Valid bound used by exact models: two non-overlapping rectangles' centres are at least
``min((w_i + w_j)/2, (h_i + h_j)/2)`` apart in L-infinity (:meth:`PackProblem.linf_separation`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from formulations.base import frozen_array
from formulations.errors import InvalidProblem
from formulations.pack.costs import TourCost, TransitionTime

#: overlaps and bed excursions smaller than this (mm) do not count (floating point)
TOL_MM = 1e-6


def as_cost(cost: Any) -> Callable:
    """A metric name / TransitionTime -> TourCost; a TourCost or callable(problem, xy) as is."""
    if isinstance(cost, str) or isinstance(cost, TransitionTime):
        return TourCost(cost)
    if callable(cost):
        return cost
    raise InvalidProblem(f"a pack cost must be a metric name, a TourCost or a callable, got {cost!r}")


@dataclass(frozen=True)
class PackProblem:
    """Rectangles inside the bed, no overlap, minimising ``cost``.

    sizes : (n, 2) float, mm -- width (x) and depth (y) of each collision region
    bed_mm : (2,) float, mm -- bed size (x, y)
    margin_mm : float, mm -- least distance from a rectangle to the bed edge
    cost : metric name (``"euclidean"``, ``"manhattan"``, ``"chebyshev"``, ``"time"``), a
        :class:`TourCost`, or any ``callable(problem, centres) -> float``
    names : labels of the rectangles, for reports
    """

    stage: ClassVar[str] = "pack"

    sizes: np.ndarray
    bed_mm: tuple[float, float] = (250.0, 210.0)
    margin_mm: float = 0.0
    cost: Any = "euclidean"
    names: tuple[str, ...] = ()
    cost_fn: Callable = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        s = frozen_array(self.sizes, float, 2, "rectangle sizes")
        if s.shape[1] != 2:
            raise InvalidProblem(f"rectangle sizes must be (n, 2), got shape {s.shape}")
        if len(s) == 0:
            raise InvalidProblem("nothing to pack: no rectangles")
        if np.any(s < 0):
            raise InvalidProblem(f"rectangle {int(np.argwhere(s < 0)[0, 0])} has a negative size")
        bed = tuple(float(v) for v in self.bed_mm)
        if len(bed) != 2 or not all(np.isfinite(v) and v > 0 for v in bed):
            raise InvalidProblem(f"the bed must be two positive sizes, got {self.bed_mm}")
        if not (np.isfinite(self.margin_mm) and self.margin_mm >= 0):
            raise InvalidProblem(f"the margin must be >= 0, got {self.margin_mm}")
        if self.names and len(self.names) != len(s):
            raise InvalidProblem(f"{len(self.names)} names for {len(s)} rectangles")
        object.__setattr__(self, "sizes", s)
        object.__setattr__(self, "bed_mm", bed)
        object.__setattr__(self, "names", tuple(self.names))
        object.__setattr__(self, "cost_fn", as_cost(self.cost))

    # -- data ---------------------------------------------------------------------------------
    @property
    def n(self) -> int:
        return int(self.sizes.shape[0])

    def name(self, i: int) -> str:
        return self.names[i] if self.names else f"#{i}"

    @property
    def usable_mm(self) -> np.ndarray:
        return np.asarray(self.bed_mm) - 2 * self.margin_mm

    def centre_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """(lo, hi), each (n, 2): where each centre may lie."""
        lo = self.margin_mm + self.sizes / 2
        hi = np.asarray(self.bed_mm) - self.margin_mm - self.sizes / 2
        return lo, hi

    def obviously_infeasible(self) -> str | None:
        """A reason no placement exists (a part larger than the bed, area), or None."""
        lo, hi = self.centre_bounds()
        bad = np.argwhere(np.any(hi < lo - TOL_MM, axis=1)).ravel()
        if len(bad):
            i = int(bad[0])
            w, h = self.sizes[i]
            ux, uy = self.usable_mm
            return (f"{self.name(i)} ({w:.1f} x {h:.1f} mm) does not fit in the usable bed "
                    f"({ux:.1f} x {uy:.1f} mm)")
        area = float(np.prod(self.sizes, axis=1).sum())
        if area > float(np.prod(self.usable_mm)) + TOL_MM:
            return (f"the rectangles' total area {area:.0f} mm^2 exceeds the usable bed area "
                    f"{float(np.prod(self.usable_mm)):.0f} mm^2")
        return None

    def linf_separation(self) -> np.ndarray:
        """(n, n) least L-infinity distance between centres of non-overlapping rectangles."""
        w, h = self.sizes[:, 0], self.sizes[:, 1]
        L = np.minimum((w[:, None] + w[None, :]) / 2, (h[:, None] + h[None, :]) / 2)
        np.fill_diagonal(L, 0.0)
        return L

    # -- evaluation -------------------------------------------------------------------------------
    def objective(self, centres) -> float:
        return float(self.cost_fn(self, np.asarray(centres, dtype=float)))

    def cost_kind(self) -> str:
        """What the cost is, for the solvers' capability check: the tour's metric name
        (``"chebyshev"``, ``"time"``, ...; ``"<metric> path"`` for an open tour), or ``"callable"``."""
        c = self.cost_fn
        if not isinstance(c, TourCost):
            return "callable"
        m = c.metric
        name = m if isinstance(m, str) else ("time" if isinstance(m, TransitionTime) else "callable")
        if name == "callable":
            return name
        return name if c.closed else f"{name} path"

    def overlaps(self, centres) -> list[tuple[int, int]]:
        c = np.asarray(centres, dtype=float)
        dx = np.abs(c[:, None, 0] - c[None, :, 0])
        dy = np.abs(c[:, None, 1] - c[None, :, 1])
        sw = (self.sizes[:, None, 0] + self.sizes[None, :, 0]) / 2
        sh = (self.sizes[:, None, 1] + self.sizes[None, :, 1]) / 2
        ov = (dx < sw - TOL_MM) & (dy < sh - TOL_MM)
        i, j = np.nonzero(np.triu(ov, 1))
        return list(zip(i.tolist(), j.tolist()))

    def violations(self, centres) -> list[str]:
        try:
            c = np.asarray(centres, dtype=float)
        except (TypeError, ValueError):
            return ["the placement is not numeric"]
        if c.shape != (self.n, 2):
            return [f"the placement must be ({self.n}, 2) centres, got shape {c.shape}"]
        if not np.all(np.isfinite(c)):
            return ["the placement has a NaN or infinite coordinate"]
        out = []
        lo, hi = self.centre_bounds()
        outside = np.nonzero(np.any((c < lo - TOL_MM) | (c > hi + TOL_MM), axis=1))[0]
        for i in outside[:5]:
            out.append(f"{self.name(int(i))} leaves the bed (centre {c[i].round(3).tolist()}, "
                       f"allowed {lo[i].round(3).tolist()}..{hi[i].round(3).tolist()})")
        for i, j in self.overlaps(c)[:5]:
            out.append(f"{self.name(i)} and {self.name(j)} overlap")
        return out

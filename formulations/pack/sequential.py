"""The one-by-one pack stage: positions and print order chosen together.

Parts are printed one after another to full height. While part j is printed, every earlier part
i stands finished; a head box (an axis-aligned box above the nozzle tip, ``z_min_mm`` above it)
covers, from ``z + z_min`` up, the region swept while the nozzle is anywhere over j: j's
rectangle grown by the box's extent (the whole X for a box spanning X, a gantry beam). So i is
safe from the box when it is lower than ``z_min - z_clearance`` (the lowest nozzle height binds)
or when its rectangle lies outside that region, grown by ``margin_mm``.

Data: rectangles ``sizes`` (n, 2) mm (each part's footprint), ``heights`` (n,) mm, the head
``boxes`` (:class:`ClearanceBox`), the bed and its edge margin, the least gap between any two
footprints ``spacing_mm``.

Decisions: the centres (n, 2) and the print order (a permutation).

Constraints:

- inside the bed, ``edge_mm`` from its edges;
- no overlap: for every pair, an X or Y gap of at least ``max(spacing_mm, margin_mm)`` (the nozzle
  tip itself sweeps j's rectangle grown by the margin);
- clearance, for every ordered pair (i printed before j) and every box b with
  ``heights[i] > b.z_min - z_clearance``: i outside ``sweep(b, rect_j)``. For a box spanning X
  that is a Y separation (i in front of j by ``-b.y_min + margin`` or behind it by
  ``b.y_max + margin``); for a finite box an X or Y separation by its extent.

Objective: the inter-part travel in print order, an open path over the centres (n - 1 moves),
in the ``manhattan``, ``chebyshev`` or ``euclidean`` metric.

Solution: :class:`SequentialLayout` (centres, order). :meth:`SequentialPackProblem.violations`
checks a candidate independently of any solver, :meth:`SequentialPackProblem.objective` scores it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from formulations.base import frozen_array
from formulations.errors import InvalidProblem

#: overlaps and bed excursions smaller than this (mm) do not count (floating point)
TOL_MM = 1e-6
SEQ_METRICS = ("manhattan", "chebyshev", "euclidean")


@dataclass(frozen=True)
class ClearanceBox:
    """A head box relative to the nozzle tip: x/y extents (mm), ``z_min_mm`` its lowest point
    above the tip, ``spans_x`` for a beam over the whole X axis (x extents unused)."""

    name: str
    z_min_mm: float
    x_min_mm: float = 0.0
    x_max_mm: float = 0.0
    y_min_mm: float = 0.0
    y_max_mm: float = 0.0
    spans_x: bool = False

    def __post_init__(self):
        vals = (self.z_min_mm, self.x_min_mm, self.x_max_mm, self.y_min_mm, self.y_max_mm)
        if not all(math.isfinite(float(v)) for v in vals):
            raise InvalidProblem(f"head box {self.name!r} has a non-finite coordinate")
        if self.y_max_mm < self.y_min_mm or (not self.spans_x and self.x_max_mm < self.x_min_mm):
            raise InvalidProblem(f"head box {self.name!r} has max below min")

    def sweep(self, rect, margin_mm: float) -> tuple[float, float, float, float]:
        """xy region (x0, y0, x1, y1) the box covers while the nozzle is anywhere over ``rect``."""
        x0, y0, x1, y1 = rect
        if self.spans_x:
            return -math.inf, y0 + self.y_min_mm - margin_mm, math.inf, y1 + self.y_max_mm + margin_mm
        return (x0 + self.x_min_mm - margin_mm, y0 + self.y_min_mm - margin_mm,
                x1 + self.x_max_mm + margin_mm, y1 + self.y_max_mm + margin_mm)

    def gaps(self, margin_mm: float) -> tuple[float, float, float, float]:
        """Least gaps (mm) of an earlier part from the later one's rectangle that keep it outside
        the sweep: (to the left, to the right, in front, behind); inf where the box spans."""
        left = -self.x_min_mm + margin_mm if not self.spans_x else math.inf
        right = self.x_max_mm + margin_mm if not self.spans_x else math.inf
        return left, right, -self.y_min_mm + margin_mm, self.y_max_mm + margin_mm


@dataclass(frozen=True)
class SequentialLayout:
    """A candidate: ``centres`` (n, 2) mm in the bed frame and the print ``order``."""

    centres: np.ndarray
    order: tuple[int, ...]

    def rects(self, sizes) -> np.ndarray:
        c = np.asarray(self.centres, dtype=float)
        s = np.asarray(sizes, dtype=float)
        return np.c_[c - s / 2, c + s / 2]


def _overlap(a, b, tol: float = TOL_MM) -> bool:
    """Rectangles (x0, y0, x1, y1) share more than a boundary."""
    return a[0] < b[2] - tol and b[0] < a[2] - tol and a[1] < b[3] - tol and b[1] < a[3] - tol


@dataclass(frozen=True)
class SequentialPackProblem:
    """Positions and print order of parts printed one by one; see the module doc.

    sizes : (n, 2) float, mm -- footprint (x, y) of each part
    heights : (n,) float, mm -- each part's height
    boxes : head boxes (:class:`ClearanceBox`); the nozzle tip is implied (no overlap + margin)
    bed_mm : (x, y) mm; edge_mm : least distance from a footprint to the bed edge
    spacing_mm : least gap between two footprints; margin_mm : the boxes' xy safety margin
    z_clearance_mm : vertical clearance under a box's lowest point
    cost : "manhattan", "chebyshev" or "euclidean" (the open path over the centres in order)
    """

    stage: ClassVar[str] = "sequential"

    sizes: np.ndarray
    heights: np.ndarray
    boxes: tuple[ClearanceBox, ...] = ()
    bed_mm: tuple[float, float] = (250.0, 210.0)
    edge_mm: float = 0.0
    spacing_mm: float = 0.0
    margin_mm: float = 1.0
    z_clearance_mm: float = 1.0
    cost: str = "manhattan"
    names: tuple[str, ...] = ()

    def __post_init__(self):
        s = frozen_array(self.sizes, float, 2, "footprint sizes")
        if s.shape[1] != 2 or len(s) == 0:
            raise InvalidProblem(f"footprint sizes must be (n, 2) with n >= 1, got shape {s.shape}")
        if np.any(s < 0):
            raise InvalidProblem(f"part {int(np.argwhere(s < 0)[0, 0])} has a negative size")
        h = np.array(self.heights, dtype=float).ravel()
        if h.shape != (len(s),) or not np.all(np.isfinite(h)) or np.any(h < 0):
            raise InvalidProblem(f"heights must be {len(s)} finite values >= 0, got {self.heights!r}")
        h.setflags(write=False)
        bed = tuple(float(v) for v in self.bed_mm)
        if len(bed) != 2 or not all(np.isfinite(v) and v > 0 for v in bed):
            raise InvalidProblem(f"the bed must be two positive sizes, got {self.bed_mm}")
        for k in ("edge_mm", "spacing_mm", "margin_mm", "z_clearance_mm"):
            v = getattr(self, k)
            if not (np.isfinite(v) and v >= 0):
                raise InvalidProblem(f"{k} must be >= 0, got {v}")
        if self.cost not in SEQ_METRICS:
            raise InvalidProblem(f"the one-by-one path cost must be one of {', '.join(SEQ_METRICS)}, "
                                 f"got {self.cost!r}")
        if not all(isinstance(b, ClearanceBox) for b in self.boxes):
            raise InvalidProblem("boxes must be ClearanceBox instances")
        if self.names and len(self.names) != len(s):
            raise InvalidProblem(f"{len(self.names)} names for {len(s)} parts")
        object.__setattr__(self, "sizes", s)
        object.__setattr__(self, "heights", h)
        object.__setattr__(self, "boxes", tuple(self.boxes))
        object.__setattr__(self, "bed_mm", bed)
        object.__setattr__(self, "names", tuple(self.names))

    # -- data ---------------------------------------------------------------------------------
    @property
    def n(self) -> int:
        return int(self.sizes.shape[0])

    def name(self, i: int) -> str:
        return self.names[i] if self.names else f"#{i}"

    @property
    def gap_mm(self) -> float:
        """Least X or Y gap between any two footprints (spacing, and the tip's margin)."""
        return max(self.spacing_mm, self.margin_mm)

    def guaranteed_gap_mm(self) -> float:
        """The least X-or-Y gap every valid placement keeps between any two parts: the spacing
        and tip margin, or a finite box's least side gap when the box reaches every part."""
        g = self.gap_mm
        for b in self.boxes:
            if not b.spans_x and all(self.active(b, i) for i in range(self.n)):
                g = max(g, min(b.gaps(self.margin_mm)))
        return g

    def active(self, b: ClearanceBox, i: int) -> bool:
        """Whether box ``b`` can reach part ``i`` once it is finished (i taller than its reach)."""
        return bool(self.heights[i] > b.z_min_mm - self.z_clearance_mm + 1e-9)

    def centre_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        lo = self.edge_mm + self.sizes / 2
        hi = np.asarray(self.bed_mm) - self.edge_mm - self.sizes / 2
        return lo, hi

    def subset(self, idx) -> SequentialPackProblem:
        """The same problem on the parts ``idx`` only (for infeasibility cores)."""
        idx = [int(k) for k in idx]
        from dataclasses import replace

        return replace(self, sizes=self.sizes[idx], heights=self.heights[idx],
                       names=tuple(self.name(k) for k in idx))

    def without_box(self, name: str) -> SequentialPackProblem:
        from dataclasses import replace

        return replace(self, boxes=tuple(b for b in self.boxes if b.name != name))

    def cost_kind(self) -> str:
        return self.cost

    def describe(self) -> dict:
        """What the formulation is: variables, constraints, objective and cost kind."""
        n = self.n
        reified = sum(1 for i in range(n) for j in range(n) if i != j
                      for b in self.boxes if self.active(b, i))
        return {"variables": {"centres": f"({n}, 2) continuous, mm", "order": f"permutation of {n}"},
                "constraints": {"bed": n, "no_overlap_pairs": n * (n - 1) // 2,
                                "clearance_ordered_pair_boxes": reified},
                "objective": f"open {self.cost} path over the centres in print order ({max(n - 1, 0)} moves)",
                "cost_kind": self.cost_kind()}

    # -- evaluation -------------------------------------------------------------------------------
    def path_lengths(self, centres, order) -> np.ndarray:
        c = np.asarray(centres, dtype=float)[list(order)]
        d = np.abs(np.diff(c, axis=0))
        if self.cost == "manhattan":
            return d.sum(axis=1)
        if self.cost == "chebyshev":
            return d.max(axis=1) if len(d) else np.zeros(0)
        return np.hypot(d[:, 0], d[:, 1])

    def objective(self, sol: SequentialLayout) -> float:
        return float(self.path_lengths(sol.centres, sol.order).sum())

    def clearance_conflict(self, rects, i: int, j: int) -> ClearanceBox | None:
        """The first box reaching finished part i while j is printed after it (None: i safe);
        the nozzle tip (no overlap + margin) is checked by :meth:`violations` separately."""
        for b in self.boxes:
            if self.active(b, i) and _overlap(rects[i], b.sweep(rects[j], self.margin_mm)):
                return b
        return None

    def violations(self, sol) -> list[str]:
        try:
            c = np.asarray(sol.centres, dtype=float)
            order = [int(k) for k in sol.order]
        except (AttributeError, TypeError, ValueError):
            return ["the candidate must be a SequentialLayout (numeric centres, an integer order)"]
        if c.shape != (self.n, 2):
            return [f"the centres must be ({self.n}, 2), got shape {c.shape}"]
        if not np.all(np.isfinite(c)):
            return ["the placement has a NaN or infinite coordinate"]
        if sorted(order) != list(range(self.n)):
            return [f"the order must be a permutation of 0..{self.n - 1}, got {order}"]
        out = []
        lo, hi = self.centre_bounds()
        outside = np.nonzero(np.any((c < lo - TOL_MM) | (c > hi + TOL_MM), axis=1))[0]
        for i in outside[:5]:
            out.append(f"{self.name(int(i))} leaves the bed (centre {c[i].round(3).tolist()}, "
                       f"allowed {lo[i].round(3).tolist()}..{hi[i].round(3).tolist()})")
        r = np.c_[c - self.sizes / 2, c + self.sizes / 2]
        g = self.gap_mm
        for i in range(self.n):
            for j in range(i + 1, self.n):
                grown = (r[j, 0] - g, r[j, 1] - g, r[j, 2] + g, r[j, 3] + g)
                if _overlap(r[i], grown):
                    out.append(f"{self.name(i)} and {self.name(j)} are closer than {g:g} mm")
        for a, i in enumerate(order):
            for j in order[a + 1:]:
                b = self.clearance_conflict(r, i, j)
                if b is not None:
                    out.append(f"head box {b.name!r} reaches {self.name(i)} ({self.heights[i]:.1f} mm) "
                               f"while {self.name(j)} is printed after it")
        return out[:20]

    # -- necessary conditions -------------------------------------------------------------------
    def pair_separation_mm(self) -> np.ndarray:
        """(n, n) least L-infinity distance between the centres of two parts in any valid
        placement: in the better order, every box reaching the first (and the tip) needs the
        gap of one of its sides, so at least the least of them (a valid bound for the path)."""
        n = self.n
        half = (self.sizes[:, None, :] + self.sizes[None, :, :]) / 2
        g = self.gap_mm
        base = np.minimum(half[..., 0], half[..., 1]) + g
        need = np.stack([base, base])                    # [order: i first, j first]
        for b in self.boxes:
            gl, gr, gf, gb = b.gaps(self.margin_mm)
            side = np.minimum(half[..., 0] + min(gl, gr), half[..., 1] + min(gf, gb))
            act = np.array([self.active(b, i) for i in range(n)])
            need[0] = np.where(act[:, None], np.maximum(need[0], side), need[0])
            need[1] = np.where(act[None, :], np.maximum(need[1], side), need[1])
        L = np.minimum(need[0], need[1])
        np.fill_diagonal(L, 0.0)
        return L

    def pair_separable(self, i: int, j: int) -> ClearanceBox | str | None:
        """None when parts i and j alone can be placed on the bed in some order; else what stops
        them (the box that collides in both orders, or a string for the bed). Exact for two parts:
        the relative offset is free once the bed holds both."""
        lo, hi = self.centre_bounds()
        if np.any(hi[[i, j]] < lo[[i, j]] - TOL_MM):
            k = i if np.any(hi[i] < lo[i] - TOL_MM) else j
            return f"{self.name(k)} does not fit on the bed"
        # the largest centre offsets the bed allows in x and y (either sign)
        reach = np.maximum(hi[i] - lo[j], hi[j] - lo[i])
        half = (self.sizes[i] + self.sizes[j]) / 2

        def allowed(first: int) -> ClearanceBox | None:
            """None if some offset keeps the tip and every box active for ``first`` clear, else
            a box that blocks. The two parts' offset reaches +-``reach`` on both axes at once, so
            it suffices to try the four corners: a box is cleared at a corner (sx, sy) when the
            gap it needs on the x side sx or on the y side sy is within reach."""
            tip = ClearanceBox("nozzle tip", 0.0, -self.gap_mm + self.margin_mm, self.gap_mm - self.margin_mm,
                               -self.gap_mm + self.margin_mm, self.gap_mm - self.margin_mm)
            act = [tip] + [b for b in self.boxes if self.active(b, first)]
            fits = [[half[k // 2] + g <= reach[k // 2] + TOL_MM for k, g in enumerate(b.gaps(self.margin_mm))]
                    for b in act]
            for sx in (0, 1):
                for sy in (2, 3):
                    if all(f[sx] or f[sy] for f in fits):
                        return None
            for b, f in zip(act, fits):
                if not any(f):
                    return b
            return act[-1]

        a, b = allowed(i), allowed(j)
        if a is None or b is None:
            return None
        return a

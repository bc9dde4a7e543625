"""CP-SAT model of the pack stage (builds, does not solve).

Data: rectangles on a grid of ``unit = grid_mm / 2`` (lower-left corners on the grid, sizes
rounded up to it, bed and margin rounded inwards), so every answer of the model is a valid
placement of the real rectangles. Centres are kept doubled (``2 s + w``) so that they stay
integers.

Variables: interval variables for x and y of each rectangle (``NoOverlap2D``, eq. 3-4/3-5);
one literal per arc ``i -> j`` tied by ``AddCircuit`` (the tour over the centres, thesis eq.
3-8..3-14 in circuit form); per pair the exact L1 or L-infinity distance of the centres
(``AddAbsEquality`` and a sum or ``AddMaxEquality``); per pair an arc cost equal to that
distance when either arc is used.

Valid cuts: a closed tour crosses the centres' x and y ranges twice each; every pair's distance is at least ``min(w_i + w_j, h_i + h_j)`` doubled units
(non-overlap forces that in L-infinity), and the tour is at least the optimal tour over those
separations (Held-Karp for n <= 12, a 1-tree bound beyond). Without them CP-SAT's own bound
stays near zero.

Exactness: when every size, the bed and the margin are multiples of ``grid_mm`` and the metric is
``manhattan``, the model loses nothing. For fixed arcs and fixed sides of every pair the
remaining problem is a linear programme over difference constraints with integer data (the dual
of a min-cost flow), so some optimal placement has centres on the half-grid and corners on
``grid_mm / 2``. Its proven bound is then a bound on the real problem (:attr:`PackModel.exact`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from formulations.errors import Unsupported
from formulations.pack.costs import TourCost, tour_lower_bound
from formulations.pack.problem import PackProblem

EXACT_METRICS = ("manhattan", "chebyshev")


@dataclass
class PackModel:
    model: object
    unit_mm: float
    sx: list
    sy: list
    wx: np.ndarray                  # sizes in units
    wy: np.ndarray
    arcs: dict = field(default_factory=dict)   # (i, j) -> literal
    pair_dist: dict = field(default_factory=dict)  # (i, j), i < j -> distance var (doubled units)
    objective_scale: float = 1.0    # model objective * scale = cost in mm
    tour_lb_mm: float = 0.0         # the TSP-over-separations cut, in mm (model sizes)
    exact: bool = False             # the model's optimum is the real problem's optimum
    fits: bool = True

    def centres(self, solver) -> np.ndarray:
        """Decoded centres (n, 2) mm from a solved CP-SAT solver."""
        x = np.array([solver.Value(v) for v in self.sx], dtype=float)
        y = np.array([solver.Value(v) for v in self.sy], dtype=float)
        return np.c_[(x + self.wx / 2) * self.unit_mm, (y + self.wy / 2) * self.unit_mm]


def metric_of(problem: PackProblem) -> str:
    """The metric name the CP-SAT model can encode, or raise :class:`Unsupported`."""
    cost = problem.cost_fn
    if not isinstance(cost, TourCost):
        raise Unsupported("CP-SAT cannot encode a custom pack cost (a callable); "
                          "use the ga or decomp solver")
    if not cost.closed:
        raise Unsupported("the CP-SAT pack model encodes closed tours only")
    if not isinstance(cost.metric, str) or cost.metric not in EXACT_METRICS:
        name = cost.metric if isinstance(cost.metric, str) else getattr(cost.metric, "__name__", "callable")
        raise Unsupported(f"CP-SAT encodes the pack tour in the manhattan or chebyshev metric "
                          f"only (exactly, on a grid), not {name!r}; use ga or decomp")
    return cost.metric


def _on_grid(v, g) -> bool:
    return abs(v / g - round(v / g)) < 1e-9


def build_pack_cpsat(problem: PackProblem, grid_mm: float = 1.0, *, hint=None,
                     fixed_tour=None, metric: str | None = None) -> PackModel:
    """Build the model. ``fixed_tour`` (a node order) fixes the arcs: only placement remains
    (the decomposition solver's re-placement step). ``metric`` overrides the problem's metric
    (the decomposition uses it as a surrogate for metrics CP-SAT cannot encode)."""
    from ortools.sat.python import cp_model

    metric = metric or metric_of(problem)
    if metric not in EXACT_METRICS:
        raise Unsupported(f"CP-SAT pack metric must be manhattan or chebyshev, got {metric!r}")
    if not (grid_mm > 0 and math.isfinite(grid_mm)):
        raise Unsupported(f"grid_mm must be positive, got {grid_mm}")
    u = grid_mm / 2
    n = problem.n
    # data: sizes up, bed and margin inwards, so the model never accepts an invalid placement
    wx = np.ceil(problem.sizes[:, 0] / u - 1e-9).astype(np.int64)
    wy = np.ceil(problem.sizes[:, 1] / u - 1e-9).astype(np.int64)
    m = int(math.ceil(problem.margin_mm / u - 1e-9))
    bx = int(math.floor(problem.bed_mm[0] / u + 1e-9))
    by = int(math.floor(problem.bed_mm[1] / u + 1e-9))
    exact = (metric == "manhattan" and metric_of_safe(problem) == "manhattan"
             and all(_on_grid(v, grid_mm) for v in (*problem.sizes.ravel(), *problem.bed_mm,
                                                     problem.margin_mm)))
    model = cp_model.CpModel()
    pm = PackModel(model=model, unit_mm=u, sx=[], sy=[], wx=wx, wy=wy, exact=exact)
    if np.any(bx - m - wx < m) or np.any(by - m - wy < m):
        pm.fits = False
        return pm
    # variables
    xi, yi = [], []
    for i in range(n):
        sx = model.NewIntVar(m, bx - m - int(wx[i]), f"x{i}")
        sy = model.NewIntVar(m, by - m - int(wy[i]), f"y{i}")
        pm.sx.append(sx)
        pm.sy.append(sy)
        xi.append(model.NewFixedSizeIntervalVar(sx, int(wx[i]), f"ix{i}"))
        yi.append(model.NewFixedSizeIntervalVar(sy, int(wy[i]), f"iy{i}"))
    # no overlap (eq. 3-4, 3-5)
    model.AddNoOverlap2D(xi, yi)
    # the same no-overlap as explicit disjunctions (redundant): branching on a side per pair
    # lets the LP relaxation, with the span cut below, bound each case tightly
    if fixed_tour is None and n <= 12:
        for i in range(n):
            for j in range(i + 1, n):
                sides = [model.NewBoolVar(f"s{i}_{j}_{k}") for k in range(4)]
                model.AddBoolOr(sides)
                model.Add(pm.sx[i] + int(wx[i]) <= pm.sx[j]).OnlyEnforceIf(sides[0])
                model.Add(pm.sx[j] + int(wx[j]) <= pm.sx[i]).OnlyEnforceIf(sides[1])
                model.Add(pm.sy[i] + int(wy[i]) <= pm.sy[j]).OnlyEnforceIf(sides[2])
                model.Add(pm.sy[j] + int(wy[j]) <= pm.sy[i]).OnlyEnforceIf(sides[3])
    # identical rectangles are interchangeable: order them (valid, the tour cost is symmetric)
    for i in range(n):
        for j in range(i + 1, n):
            if wx[i] == wx[j] and wy[i] == wy[j]:
                model.Add(2 * pm.sx[i] + int(wx[i]) <= 2 * pm.sx[j] + int(wx[j]))
                break
    if hint is not None:
        h = np.asarray(hint, dtype=float)
        for i in range(n):
            model.AddHint(pm.sx[i], int(np.clip(round(h[i, 0] / u - wx[i] / 2), m, bx - m - wx[i])))
            model.AddHint(pm.sy[i], int(np.clip(round(h[i, 1] / u - wy[i] / 2), m, by - m - wy[i])))
    pm.objective_scale = u / 2
    if n == 1:
        model.Minimize(0)
        return pm
    # centre distances, doubled units
    sep = np.minimum(wx[:, None] + wx[None, :], wy[:, None] + wy[None, :])
    np.fill_diagonal(sep, 0)
    span_x, span_y = 2 * bx, 2 * by
    top = span_x + span_y if metric == "manhattan" else max(span_x, span_y)
    if fixed_tour is not None:
        t = [int(k) for k in fixed_tour]
        pairs = sorted({(min(a, b), max(a, b)) for a, b in zip(t, t[1:] + t[:1])})
    else:
        pairs = [(i, j) for i in range(n) for j in range(i + 1, n)]
    for i, j in pairs:
        dx = model.NewIntVar(0, span_x, f"dx{i}_{j}")
        dy = model.NewIntVar(0, span_y, f"dy{i}_{j}")
        model.AddAbsEquality(dx, 2 * pm.sx[i] + int(wx[i]) - 2 * pm.sx[j] - int(wx[j]))
        model.AddAbsEquality(dy, 2 * pm.sy[i] + int(wy[i]) - 2 * pm.sy[j] - int(wy[j]))
        d = model.NewIntVar(int(sep[i, j]), top, f"d{i}_{j}")
        if metric == "manhattan":
            model.Add(d == dx + dy)
        else:
            model.AddMaxEquality(d, [dx, dy])
        pm.pair_dist[(i, j)] = d
    # the tour: a circuit over the centres, or a fixed order
    arc_cost = []
    if fixed_tour is not None:
        t = [int(k) for k in fixed_tour]
        for a, b in zip(t, t[1:] + t[:1]):
            arc_cost.append(pm.pair_dist[(min(a, b), max(a, b))])
    elif n == 2:
        arc_cost = [pm.pair_dist[(0, 1)], pm.pair_dist[(0, 1)]]
    else:
        lits = []
        for i in range(n):
            for j in range(n):
                if i != j:
                    lit = model.NewBoolVar(f"a{i}_{j}")
                    pm.arcs[(i, j)] = lit
                    lits.append((i, j, lit))
        model.AddCircuit(lits)
        for (i, j), d in pm.pair_dist.items():
            used = model.NewBoolVar(f"e{i}_{j}")
            model.AddBoolOr([pm.arcs[(i, j)], pm.arcs[(j, i)]]).OnlyEnforceIf(used)
            model.AddImplication(pm.arcs[(i, j)], used)
            model.AddImplication(pm.arcs[(j, i)], used)
            t = model.NewIntVar(0, top, f"t{i}_{j}")
            model.Add(t >= d).OnlyEnforceIf(used)
            model.Add(t == 0).OnlyEnforceIf(used.Not())
            model.Add(t >= int(sep[i, j])).OnlyEnforceIf(used)
            arc_cost.append(t)
    total = sum(arc_cost)
    # any closed tour crosses the centres' x range twice and the y range twice: in L1 it is at
    # least 2 (x span + y span), in L-infinity at least 2 max(x span, y span). This cut ties
    # the objective to the positions, where NoOverlap2D's reasoning can bound it.
    cx = [2 * pm.sx[i] + int(wx[i]) for i in range(n)]
    cy = [2 * pm.sy[i] + int(wy[i]) for i in range(n)]
    spans = []
    for c, top_c in ((cx, span_x), (cy, span_y)):
        hi_v = model.NewIntVar(0, top_c, "")
        lo_v = model.NewIntVar(0, top_c, "")
        model.AddMaxEquality(hi_v, c)
        model.AddMinEquality(lo_v, c)
        spans.append(hi_v - lo_v)
    if metric == "manhattan":
        model.Add(total >= 2 * (spans[0] + spans[1]))
    else:
        model.Add(total >= 2 * spans[0])
        model.Add(total >= 2 * spans[1])
    # the valid TSP bound over the separations (doubled units)
    lb = tour_lower_bound(sep.astype(float), closed=True) if fixed_tour is None else 0.0
    model.Add(total >= int(math.ceil(lb - 1e-6)))
    pm.tour_lb_mm = lb * pm.objective_scale
    model.Minimize(total)
    return pm


def metric_of_safe(problem: PackProblem) -> str | None:
    try:
        return metric_of(problem)
    except Unsupported:
        return None

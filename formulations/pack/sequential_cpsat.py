"""CP-SAT model of the one-by-one pack stage (builds, does not solve).

Data on a grid of ``grid_mm``: lower-left corners are integers. ``rounding="safe"`` rounds sizes
and gaps up and the bed inwards, so every answer of the model is a valid placement of the real
parts; ``rounding="relaxed"`` rounds sizes and gaps down (every real placement, its corners
floored, is an answer of that model), so when the relaxed model is infeasible the real problem
is too.

Variables: corners ``X_i, Y_i``; a print position ``pos_i`` per part; one literal per pair
``i before j`` (``pos_i < pos_j``); for the tour an ``AddCircuit`` over the parts and a depot
(the open path in print order: the depot's arcs mark the first and last part, every other arc
``i -> j`` fixes ``pos_j = pos_i + 1``).

Constraints:

- no overlap: ``NoOverlap2D`` over the footprints widened by the least gap;
- per head box b and its active parts T_b (taller than ``z_min - z_clearance``): for two parts
  both in T_b the clearance binds in either order, so the order-free form is added as a global
  constraint (``NoOverlap`` over Y intervals widened by the band's gap for a box spanning X,
  ``NoOverlap2D`` over rectangles widened by the box's reach for a finite box); it is exact
  when the box is symmetric about the tip. The other ordered pairs (i in T_b before j) get the
  reified disjunction ``before_ij => OR(sides)``, one literal per side of the box's sweep;
- identical parts (size and height) are interchangeable: their print positions are ordered.

Objective: the open path's length in doubled grid units (centres ``2 X + W``), manhattan or
chebyshev, per pair the exact distance of the centres used when either arc is. Valid cuts: the
path crosses the centres' x and y ranges, and is at least the shortest path over the pairwise
least separations.

Exactness: with every size, gap, edge and bed size a multiple of ``grid_mm`` and the manhattan
metric, the safe model loses nothing (for fixed order and sides the rest is a linear programme
over difference constraints with integer data, whose optimum has integer corners), so its
proven bound is a bound on the real problem (:attr:`SequentialModel.exact`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from formulations.errors import Unsupported
from formulations.pack.costs import tour_lower_bound
from formulations.pack.sequential import SequentialPackProblem

CPSAT_METRICS = ("manhattan", "chebyshev")


@dataclass
class SequentialModel:
    model: object
    unit_mm: float
    X: list
    Y: list
    W: np.ndarray
    H: np.ndarray
    pos: list
    before: dict = field(default_factory=dict)      # (i, j), i < j -> literal "i printed before j"
    objective_scale: float = 1.0                    # model objective * scale = path length, mm
    path_lb_mm: float = 0.0
    exact: bool = False
    fits: bool = True

    def centres(self, solver) -> np.ndarray:
        x = np.array([solver.Value(v) for v in self.X], dtype=float)
        y = np.array([solver.Value(v) for v in self.Y], dtype=float)
        return np.c_[(x + self.W / 2) * self.unit_mm, (y + self.H / 2) * self.unit_mm]

    def order(self, solver) -> tuple[int, ...]:
        p = [solver.Value(v) for v in self.pos]
        return tuple(int(k) for k in np.argsort(p, kind="stable"))


def _on_grid(v: float, g: float) -> bool:
    return not math.isfinite(v) or abs(v / g - round(v / g)) < 1e-9


def check_metric(problem: SequentialPackProblem) -> str:
    if problem.cost not in CPSAT_METRICS:
        raise Unsupported(f"CP-SAT encodes the one-by-one path in the manhattan or chebyshev metric only "
                          f"(exactly, on a grid), not {problem.cost!r}; use the column solver")
    return problem.cost


def build_sequential_cpsat(problem: SequentialPackProblem, grid_mm: float = 1.0, *, rounding: str = "safe",
                           hint=None, objective: bool = True, fixed_order=None) -> SequentialModel:
    """Build the model (see the module doc). ``hint``: a :class:`SequentialLayout` to start from;
    ``objective=False`` builds the feasibility model only (infeasibility proofs); ``fixed_order``
    fixes the print order (only the positions remain: an improvement step for a start)."""
    from ortools.sat.python import cp_model

    metric = check_metric(problem) if objective else "manhattan"
    if not (grid_mm > 0 and math.isfinite(grid_mm)):
        raise Unsupported(f"grid_mm must be positive, got {grid_mm}")
    if rounding not in ("safe", "relaxed"):
        raise Unsupported(f"rounding must be 'safe' or 'relaxed', got {rounding!r}")
    u = float(grid_mm)
    up = rounding == "safe"

    def rnd(v: float) -> int:
        if not math.isfinite(v):
            return -1
        return int(math.ceil(v / u - 1e-9)) if up else int(math.floor(v / u + 1e-9))

    n = problem.n
    W = np.array([rnd(v) for v in problem.sizes[:, 0]], dtype=np.int64)
    H = np.array([rnd(v) for v in problem.sizes[:, 1]], dtype=np.int64)
    lo = rnd(problem.edge_mm)
    hx = int(math.floor((problem.bed_mm[0] - problem.edge_mm) / u + 1e-9))
    hy = int(math.floor((problem.bed_mm[1] - problem.edge_mm) / u + 1e-9))
    G = rnd(problem.gap_mm)
    data = [*problem.sizes.ravel(), *problem.bed_mm, problem.edge_mm, problem.gap_mm]
    for b in problem.boxes:
        data += list(b.gaps(problem.margin_mm))
    exact = up and metric == "manhattan" and all(_on_grid(float(v), u) for v in data)
    model = cp_model.CpModel()
    sm = SequentialModel(model=model, unit_mm=u, X=[], Y=[], W=W, H=H, pos=[], exact=exact)
    if np.any(hx - W < lo) or np.any(hy - H < lo):
        sm.fits = False
        return sm
    # variables
    for i in range(n):
        sm.X.append(model.NewIntVar(lo, int(hx - W[i]), f"x{i}"))
        sm.Y.append(model.NewIntVar(lo, int(hy - H[i]), f"y{i}"))
        sm.pos.append(model.NewIntVar(0, n - 1, f"pos{i}"))
    X, Y, pos = sm.X, sm.Y, sm.pos
    model.AddAllDifferent(pos)
    for i in range(n):
        for j in range(i + 1, n):
            lit = model.NewBoolVar(f"b{i}_{j}")
            model.Add(pos[i] < pos[j]).OnlyEnforceIf(lit)
            model.Add(pos[i] > pos[j]).OnlyEnforceIf(lit.Not())
            sm.before[(i, j)] = lit

    def before(i, j):
        return sm.before[(i, j)] if i < j else sm.before[(j, i)].Not()

    # no overlap, with the least gap
    model.AddNoOverlap2D([model.NewFixedSizeIntervalVar(X[i], int(W[i] + G), f"ix{i}") for i in range(n)],
                         [model.NewFixedSizeIntervalVar(Y[i], int(H[i] + G), f"iy{i}") for i in range(n)])
    # clearances per box
    for k, b in enumerate(problem.boxes):
        T = [i for i in range(n) if problem.active(b, i)]
        if not T:
            continue
        gl, gr, gf, gb = (rnd(g) for g in b.gaps(problem.margin_mm))
        gy = min(gf, gb)
        symmetric = gf == gb and (b.spans_x or gl == gr)
        if len(T) > 1:
            if b.spans_x:
                model.AddNoOverlap([model.NewFixedSizeIntervalVar(Y[i], int(H[i] + gy), f"by{k}_{i}") for i in T])
            else:
                gx = min(gl, gr)
                model.AddNoOverlap2D(
                    [model.NewFixedSizeIntervalVar(X[i], int(W[i] + gx), f"bx{k}_{i}") for i in T],
                    [model.NewFixedSizeIntervalVar(Y[i], int(H[i] + gy), f"by{k}_{i}") for i in T])
        Tset = set(T)
        for i in T:
            for j in range(n):
                if j == i or (j in Tset and symmetric):
                    continue
                sides = []
                if not b.spans_x:
                    s = model.NewBoolVar("")
                    model.Add(X[i] + int(W[i] + gl) <= X[j]).OnlyEnforceIf(s)
                    sides.append(s)
                    s = model.NewBoolVar("")
                    model.Add(X[j] + int(W[j] + gr) <= X[i]).OnlyEnforceIf(s)
                    sides.append(s)
                s = model.NewBoolVar("")
                model.Add(Y[i] + int(H[i] + gf) <= Y[j]).OnlyEnforceIf(s)
                sides.append(s)
                s = model.NewBoolVar("")
                model.Add(Y[j] + int(H[j] + gb) <= Y[i]).OnlyEnforceIf(s)
                sides.append(s)
                model.AddBoolOr([before(i, j).Not(), *sides])
    if fixed_order is not None:
        for r, i in enumerate(fixed_order):
            model.Add(pos[int(i)] == r)
    # identical parts are interchangeable: print them in index order
    for i in range(n if fixed_order is None else 0):
        for j in range(i + 1, n):
            if W[i] == W[j] and H[i] == H[j] and problem.heights[i] == problem.heights[j]:
                model.Add(pos[i] < pos[j])
                break
    if hint is not None:
        c = np.asarray(hint.centres, dtype=float)
        for i in range(n):
            model.AddHint(X[i], int(np.clip(round(c[i, 0] / u - W[i] / 2), lo, hx - W[i])))
            model.AddHint(Y[i], int(np.clip(round(c[i, 1] / u - H[i] / 2), lo, hy - H[i])))
        for p, i in enumerate(hint.order):
            model.AddHint(pos[int(i)], p)
    sm.objective_scale = u / 2
    if n == 1 or not objective:
        return sm
    # the open path: a circuit over the parts and a depot (node n)
    span_x, span_y = 2 * hx, 2 * hy
    top = span_x + span_y if metric == "manhattan" else max(span_x, span_y)
    arcs, lits = {}, []
    for i in range(n):
        for j in range(n):
            if i != j:
                a = model.NewBoolVar(f"a{i}_{j}")
                arcs[(i, j)] = a
                lits.append((i, j, a))
                model.Add(pos[j] == pos[i] + 1).OnlyEnforceIf(a)
        s = model.NewBoolVar(f"first{i}")
        model.Add(pos[i] == 0).OnlyEnforceIf(s)
        lits.append((n, i, s))
        e = model.NewBoolVar(f"last{i}")
        model.Add(pos[i] == n - 1).OnlyEnforceIf(e)
        lits.append((i, n, e))
    model.AddCircuit(lits)
    sep = np.floor(problem.pair_separation_mm() * 2 / u + 1e-9).astype(np.int64)
    if not up:
        sep = np.zeros_like(sep)
    costs = []
    for i in range(n):
        for j in range(i + 1, n):
            dx = model.NewIntVar(0, span_x, "")
            dy = model.NewIntVar(0, span_y, "")
            model.AddAbsEquality(dx, 2 * X[i] + int(W[i]) - 2 * X[j] - int(W[j]))
            model.AddAbsEquality(dy, 2 * Y[i] + int(H[i]) - 2 * Y[j] - int(H[j]))
            d = model.NewIntVar(0, top, "")
            if metric == "manhattan":
                model.Add(d == dx + dy)
            else:
                model.AddMaxEquality(d, [dx, dy])
            used = model.NewBoolVar("")
            model.AddBoolOr([arcs[(i, j)], arcs[(j, i)]]).OnlyEnforceIf(used)
            model.AddImplication(arcs[(i, j)], used)
            model.AddImplication(arcs[(j, i)], used)
            t = model.NewIntVar(0, top, "")
            model.Add(t >= d).OnlyEnforceIf(used)
            model.Add(t >= int(sep[i, j])).OnlyEnforceIf(used)
            model.Add(t == 0).OnlyEnforceIf(used.Not())
            costs.append(t)
    total = sum(costs)
    # the path crosses the centres' x and y ranges
    spans = []
    for v, w, top_c in ((X, W, span_x), (Y, H, span_y)):
        c = [2 * v[i] + int(w[i]) for i in range(n)]
        hi_v, lo_v = model.NewIntVar(0, top_c, ""), model.NewIntVar(0, top_c, "")
        model.AddMaxEquality(hi_v, c)
        model.AddMinEquality(lo_v, c)
        spans.append(hi_v - lo_v)
    if metric == "manhattan":
        model.Add(total >= spans[0] + spans[1])
    else:
        model.Add(total >= spans[0])
        model.Add(total >= spans[1])
    lb = tour_lower_bound(sep.astype(float), closed=False)
    model.Add(total >= int(math.ceil(lb - 1e-6)))
    sm.path_lb_mm = lb * sm.objective_scale
    model.Minimize(total)
    return sm


def separation_bound_mm(problem: SequentialPackProblem) -> float:
    """A valid lower bound of the real path (mm): the shortest path over the pairwise least
    L-infinity centre separations (:meth:`SequentialPackProblem.pair_separation_mm`); valid for
    every metric here (each dominates L-infinity)."""
    if problem.n < 2:
        return 0.0
    return float(tour_lower_bound(problem.pair_separation_mm(), closed=False))

"""Turn benchmark rows into per-stage tables: references, cells, solver summaries, profiles,
the virtual best solver, shifted geometric means and primal integrals.

Gaps and references are :mod:`formulations.gap`'s, the one definition every layer uses:
gap(v, r) = (v - r) / max(|v|, |r|), against the instance's known optimum, else the best
objective found by any row (the best known solution); the *certified gap* of a row is its gap
to the best bound proven in any row (an exact method's, or a heuristic's certified bound).

A row is *solved* (for performance profiles and counts) when it has a solution whose objective
is within ``tol`` (relative, by the same gap) of the best objective found for that instance by
any solver, or of the known optimum when one is given.

Times (shifted geometric mean, time profiles) count a row at its time limit when it has no
solution or stopped on that limit; the shift is :func:`sgm_shift` of the stage's time limit.
The primal integral of a row (Berthold 2013) is the integral over [0, T] of its gap to the
reference at time t (1 before its first incumbent; its final gap after it stopped), from its
``history``; T is the longest run of that problem, the same horizon for every solver.
"""

from __future__ import annotations

import math
import re
import statistics
from collections import Counter, defaultdict
from dataclasses import dataclass, field

from formulations.gap import NOISE, best_bound, gap, reference

STAGE_ORDER = ("tsp", "pack", "orient", "flatten", "transition")
STATUSES = ("optimal", "feasible", "no_solution", "infeasible", "error")
HAS_SOLUTION = ("optimal", "feasible")
NOISE_GAP = NOISE
#: label of the virtual best solver: per problem, the best objective and the least time of any solver
VBS = "virtual best"
#: Mittelmann's shift for the shifted geometric mean of times (10 s with his 1-hour limits)
MITTELMANN_SHIFT_S = 10.0
MITTELMANN_LIMIT_S = 3600.0


def sgm_shift(time_limit_s: float | None) -> float:
    """The SGM shift for a stage: Mittelmann's 10 s scaled to the stage's time limit (10 s at a
    1-hour limit; 1/360 of the limit), at least 1 ms."""
    if not time_limit_s:
        return MITTELMANN_SHIFT_S
    return max(1e-3, MITTELMANN_SHIFT_S * float(time_limit_s) / MITTELMANN_LIMIT_S)


def shifted_geomean(values, shift: float) -> float | None:
    """exp(mean(log(v + shift))) - shift; None for no values."""
    v = [float(x) for x in values]
    if not v:
        return None
    return math.exp(statistics.fmean(math.log(max(x, 0.0) + shift) for x in v)) - shift


def quantiles(values, qs=(0.1, 0.5, 0.9)) -> tuple | None:
    """Linear-interpolation quantiles of ``values`` (None for none)."""
    v = sorted(float(x) for x in values)
    if not v:
        return None
    out = []
    for q in qs:
        pos = q * (len(v) - 1)
        lo = int(math.floor(pos))
        hi = min(lo + 1, len(v) - 1)
        out.append(v[lo] + (v[hi] - v[lo]) * (pos - lo))
    return tuple(out)


def primal_integral(history, final_objective, wall_time_s: float, ref: float | None, horizon_s: float) -> float | None:
    """Integral over [0, horizon] of the gap to ``ref`` at time t: 1 before the first incumbent,
    the incumbent's gap (clipped to [0, 1]) after, the final gap once the run stopped."""
    if ref is None:
        return None
    pts = sorted((max(float(t), 0.0), float(v)) for t, v in history or [] if v is not None)
    if final_objective is not None:
        end_t = min(max(float(wall_time_s or 0.0), 0.0), horizon_s)
        if not pts or final_objective < pts[-1][1]:
            pts.append((end_t, float(final_objective)))
    total, t_prev, g_prev = 0.0, 0.0, 1.0
    for t, v in pts:
        t = min(t, horizon_s)
        total += g_prev * max(0.0, t - t_prev)
        g = gap(v, ref)
        g_prev = 1.0 if g is None else min(max(g, 0.0), 1.0)
        t_prev = max(t_prev, t)
    total += g_prev * max(0.0, horizon_s - t_prev)
    return total


def natural_key(text: str):
    return [int(t) if t.isdigit() else t for t in re.split(r"(\d+)", str(text))]


def rel_gap(objective, ref) -> float | None:
    """:func:`formulations.gap.gap` (kept under this name for the plots and tables)."""
    return gap(objective, ref)


def status_label(row: dict) -> str:
    """The row's status; a heuristic's 'optimal' (a local certificate) is marked with a dagger."""
    s = row.get("status") or "error"
    if s == "optimal" and row.get("exact") is False:
        return "optimal†"
    return s


@dataclass
class Reference:
    value: float | None
    kind: str            # "optimum", "proven optimum", "best found", "bound" or "none"
    best_objective: float | None
    bound_violated: bool = False
    best_bound: float | None = None


@dataclass
class Cell:
    instance: str
    label: str
    rows: list = field(default_factory=list)

    @property
    def statuses(self) -> Counter:
        return Counter(status_label(r) for r in self.rows)

    def objectives(self) -> list[float]:
        return [r["objective"] for r in self.rows if r.get("objective") is not None and
                r.get("status") in HAS_SOLUTION]

    @property
    def median_objective(self) -> float | None:
        o = self.objectives()
        return statistics.median(o) if o else None

    @property
    def best_objective(self) -> float | None:
        o = self.objectives()
        return min(o) if o else None

    @property
    def mean_time_s(self) -> float:
        return statistics.fmean(float(r.get("wall_time_s") or 0.0) for r in self.rows)

    @property
    def errors(self) -> list[str]:
        return sorted({r.get("message") or r.get("stop_reason") or "" for r in self.rows
                       if r.get("status") == "error"} - {""})


@dataclass
class StageReport:
    stage: str
    instances: list[str]
    labels: list[str]
    refs: dict[str, Reference]
    cells: dict[tuple[str, str], Cell]
    sizes: dict[str, int | None]
    kinds: dict[str, str]                  # label -> "exact" / "heuristic" / "?"
    rows: list[dict]
    tol: float

    def gap(self, row: dict) -> float | None:
        if row.get("status") not in HAS_SOLUTION:
            return None
        return rel_gap(row.get("objective"), self.refs[row["instance"]].value)

    def certified_gap(self, row: dict) -> float | None:
        """Gap of the row's answer to the best proven bound of its instance, or to a "same-path"
        bound of a solver the row's solver names in ``same_path_as`` (same path options)."""
        if row.get("status") not in HAS_SOLUTION:
            return None
        bounds = [self.refs[row["instance"]].best_bound]
        ex = row.get("extra") or {}
        peers = set(ex.get("same_path_as") or ())
        if peers:
            path = ex.get("path_options") or {}
            for r in self.rows:
                if r["instance"] != row["instance"] or r.get("solver") not in peers or \
                        r.get("bound_kind") != "same-path" or r.get("bound") is None:
                    continue
                if ((r.get("extra") or {}).get("path_options") or {}) == path:
                    bounds.append(r["bound"])
        return gap(row.get("objective"), best_bound(bounds))

    def cell_gap(self, cell: Cell) -> float | None:
        g = [x for x in (self.gap(r) for r in cell.rows) if x is not None]
        return statistics.median(g) if g else None

    def solved(self, row: dict) -> bool:
        """Has a solution within tol of the best found (or the known optimum)."""
        if row.get("status") not in HAS_SOLUTION or row.get("objective") is None:
            return False
        ref = self.refs[row["instance"]]
        target = ref.value if ref.kind == "optimum" else ref.best_objective
        if target is None:
            return False
        g = gap(row["objective"], target)
        return g is not None and g <= self.tol

    def time_limit(self, row: dict) -> float:
        return float((row.get("options") or {}).get("time_limit_s") or self.limit_s or 0.0)

    @property
    def limit_s(self) -> float | None:
        lims = [float((r.get("options") or {}).get("time_limit_s") or 0) for r in self.rows]
        lims = [x for x in lims if x > 0]
        return max(lims) if lims else None

    @property
    def shift_s(self) -> float:
        return sgm_shift(self.limit_s)

    def counted_time(self, row: dict) -> float:
        """The row's time for SGM and time profiles: its time limit when it found nothing or
        stopped on that limit, else its measured time."""
        t = float(row.get("wall_time_s") or 0.0)
        if row.get("status") not in HAS_SOLUTION or row.get("stop_reason") == "time_limit":
            return max(t, self.time_limit(row))
        return t

    def horizon(self, key: tuple) -> float:
        rows = self.problems()[key].values()
        return max([float(r.get("wall_time_s") or 0.0) for r in rows] + [1e-6])

    def primal_integral(self, row: dict) -> float | None:
        key = (row["instance"], row.get("seed", 0), row.get("rep", 0))
        final = row.get("objective") if row.get("status") in HAS_SOLUTION else None
        return primal_integral(row.get("history"), final, row.get("wall_time_s"),
                               self.refs[row["instance"]].value, self.horizon(key))

    def vbs(self) -> dict[tuple, dict]:
        """(instance, seed, rep) -> the virtual best row: the least objective and the least
        counted time of any solver on that problem (of the solvers that solved it, for the time)."""
        out = {}
        for key, by_label in self.problems().items():
            rows = list(by_label.values())
            objs = [r["objective"] for r in rows if r.get("status") in HAS_SOLUTION and r.get("objective") is not None]
            solved = [r for r in rows if self.solved(r)]
            t = min((self.counted_time(r) for r in solved), default=max(self.counted_time(r) for r in rows))
            out[key] = {"instance": key[0], "seed": key[1], "rep": key[2], "label": VBS,
                        "objective": min(objs) if objs else None, "counted_time_s": t,
                        "status": "feasible" if objs else "no_solution", "solved": bool(solved)}
        return out

    def instance_counts(self) -> dict[str, int]:
        """How many instances some solver solved (a solution), and how many are proven optimal."""
        solved = {r["instance"] for r in self.rows if r.get("status") in HAS_SOLUTION}
        proven = {r["instance"] for r in self.rows if r.get("status") == "optimal" and r.get("exact")}
        return {"instances": len(self.instances), "with a solution": len(solved), "proven optimal": len(proven)}

    def problems(self) -> dict[tuple, dict[str, dict]]:
        """(instance, seed, rep) -> label -> row: the performance profile's problems."""
        out: dict[tuple, dict[str, dict]] = defaultdict(dict)
        for r in self.rows:
            out[(r["instance"], r.get("seed", 0), r.get("rep", 0))][r["label"]] = r
        return out

    def profile(self) -> dict[str, list[float]]:
        """label -> sorted ratios t / best t over the problems (inf when not solved)."""
        ratios: dict[str, list[float]] = {lab: [] for lab in self.labels}
        for by_label in self.problems().values():
            times = {lab: max(self.counted_time(r), 1e-6) for lab, r in by_label.items()
                     if self.solved(r)}
            best = min(times.values()) if times else None
            for lab in self.labels:
                t = times.get(lab)
                ratios[lab].append(math.inf if t is None or best is None else t / best)
        return {lab: sorted(v) for lab, v in ratios.items()}

    def ratio_profile(self) -> dict[str, list[float]]:
        """label -> sorted objective ratios over the problems: 1 / (1 - gap to the problem's best
        objective), which is objective / best for positive objectives (inf without a solution)."""
        ratios: dict[str, list[float]] = {lab: [] for lab in self.labels}
        for by_label in self.problems().values():
            objs = [r["objective"] for r in by_label.values()
                    if r.get("status") in HAS_SOLUTION and r.get("objective") is not None]
            best = min(objs) if objs else None
            for lab in self.labels:
                r = by_label.get(lab)
                g = None if r is None or r.get("status") not in HAS_SOLUTION else gap(r.get("objective"), best)
                ratios[lab].append(math.inf if g is None or g >= 1 else 1.0 / (1.0 - max(g, 0.0)))
        return {lab: sorted(v) for lab, v in ratios.items()}

    def machine_dependent(self) -> list[dict]:
        """Rows whose content depends on the machine: they stopped on their wall-clock limit."""
        return [r for r in self.rows if r.get("stop_reason") == "time_limit"]

    def seed_bands(self, label: str) -> tuple | None:
        """(q10, median, q90) over seeds of the per-(instance, seed) gap, pooled over instances."""
        gaps = [g for g in (self.gap(r) for r in self.rows if r["label"] == label) if g is not None]
        return quantiles(gaps)

    def summary(self, label: str) -> dict:
        if label == VBS:
            v = list(self.vbs().values())
            gaps = [g for g in (gap(x["objective"], self.refs[x["instance"]].value) for x in v) if g is not None]
            return {"label": VBS, "kind": "virtual", "runs": len(v), "counts": Counter(x["status"] for x in v),
                    "solved": sum(x["solved"] for x in v), "proven": None,
                    "median_gap": statistics.median(gaps) if gaps else None, "max_gap": max(gaps) if gaps else None,
                    "sgm_time_s": shifted_geomean([x["counted_time_s"] for x in v], self.shift_s),
                    "primal_integral_s": None, "bands": quantiles(gaps), "seeds": len({x["seed"] for x in v}),
                    "certified_gap": None}
        rows = [r for r in self.rows if r["label"] == label]
        gaps = [g for g in (self.gap(r) for r in rows) if g is not None]
        counts = Counter(status_label(r) for r in rows)
        pis = [p for p in (self.primal_integral(r) for r in rows) if p is not None]
        cert = [g for g in (self.certified_gap(r) for r in rows) if g is not None]
        return {"label": label, "kind": self.kinds.get(label, "?"), "runs": len(rows),
                "counts": counts, "solved": sum(self.solved(r) for r in rows),
                "proven": sum(r.get("status") == "optimal" and bool(r.get("exact")) for r in rows),
                "median_gap": statistics.median(gaps) if gaps else None,
                "max_gap": max(gaps) if gaps else None,
                "sgm_time_s": shifted_geomean([self.counted_time(r) for r in rows], self.shift_s),
                "primal_integral_s": statistics.fmean(pis) if pis else None,
                "certified_gap": statistics.median(cert) if cert else None,
                "bands": quantiles(gaps), "seeds": len({r.get("seed", 0) for r in rows})}


def _is_exact(stage: str, solver: str) -> bool | None:
    from solvers import UnknownSolver, solver_class

    try:
        return bool(solver_class(stage, solver).exact)
    except UnknownSolver:
        return None


def _reference(rows: list[dict]) -> Reference:
    objs = [r["objective"] for r in rows if r.get("status") in HAS_SOLUTION and r.get("objective") is not None]
    best = min(objs) if objs else None
    optima = [r["known_optimum"] for r in rows if r.get("known_optimum") is not None]
    bounds = [r["bound"] for r in rows if r.get("bound") is not None and
              (r.get("bound_kind") == "proven" if "bound_kind" in r else r.get("exact"))]
    value, kind = reference(optima[0] if optima else None, bounds, objs)
    bb = best_bound(bounds)
    violated = bb is not None and best is not None and (gap(best, bb) or 0.0) < 0
    if kind == "best found" and bb is not None and gap(value, bb) == 0:
        kind = "proven optimum"      # the best found meets a proven bound
    return Reference(value, kind, best, violated, bb)


def analyse(rows: list[dict], tol: float = 1e-3) -> list[StageReport]:
    """One :class:`StageReport` per stage present in ``rows`` (stage order, then by name)."""
    by_stage: dict[str, list[dict]] = defaultdict(list)
    for r in rows:
        r = dict(r)
        r.setdefault("label", r.get("solver", "?"))
        r.setdefault("instance", "?")
        if r.get("exact") is None:  # rows of `hybridfab bench STAGE` carry no kind: ask the registry
            r["exact"] = _is_exact(r.get("stage", ""), r.get("solver", ""))
        by_stage[r.get("stage", "?")].append(r)
    order = [s for s in STAGE_ORDER if s in by_stage] + sorted(s for s in by_stage if s not in STAGE_ORDER)
    out = []
    for stage in order:
        srows = by_stage[stage]
        instances = sorted({r["instance"] for r in srows}, key=natural_key)
        labels = sorted({r["label"] for r in srows}, key=natural_key)
        cells: dict[tuple[str, str], Cell] = {}
        for r in srows:
            cells.setdefault((r["instance"], r["label"]), Cell(r["instance"], r["label"])).rows.append(r)
        refs = {i: _reference([r for r in srows if r["instance"] == i]) for i in instances}
        sizes = {i: next((r.get("size") for r in srows if r["instance"] == i and r.get("size") is not None), None)
                 for i in instances}
        kinds = {}
        for lab in labels:
            ex = {r.get("exact") for r in srows if r["label"] == lab} - {None}
            kinds[lab] = "exact" if ex == {True} else "heuristic" if ex == {False} else "?"
        out.append(StageReport(stage, instances, labels, refs, cells, sizes, kinds, srows, tol))
    return out

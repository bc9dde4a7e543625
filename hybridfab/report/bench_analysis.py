"""Turn benchmark rows into per-stage tables: references, cells, solver summaries, profiles.

Gaps are measured against one reference per instance, chosen in this order:

``optimum``     the instance's known optimum (TSPLIB optima, ...);
``bound``       the best (largest) lower bound proven by an exact solver in any row;
``best found``  the best objective any solver found (heuristic-only stages).

A row is *solved* (for performance profiles) when it has a solution whose objective is within
``tol`` (relative) of the best objective found for that instance by any solver, or of the known
optimum when one is given.
"""

from __future__ import annotations

import math
import re
import statistics
from collections import Counter, defaultdict
from dataclasses import dataclass, field

STAGE_ORDER = ("tsp", "pack", "orient", "flatten", "transition")
STATUSES = ("optimal", "feasible", "no_solution", "infeasible", "error")
HAS_SOLUTION = ("optimal", "feasible")
#: relative differences below this are numerical noise (CP-SAT's costs scaled to integers, grids): shown as 0
NOISE_GAP = 1e-7


def natural_key(text: str):
    return [int(t) if t.isdigit() else t for t in re.split(r"(\d+)", str(text))]


def rel_gap(objective, ref) -> float | None:
    """(objective - ref) / |ref|; 0 when equal; None when undefined (no value, ref 0)."""
    if objective is None or ref is None:
        return None
    if objective == ref:
        return 0.0
    if ref == 0:
        return None
    g = (objective - ref) / abs(ref)
    return 0.0 if abs(g) < NOISE_GAP else g


def status_label(row: dict) -> str:
    """The row's status; a heuristic's 'optimal' (a local certificate) is marked with a dagger."""
    s = row.get("status") or "error"
    if s == "optimal" and row.get("exact") is False:
        return "optimal†"
    return s


@dataclass
class Reference:
    value: float | None
    kind: str            # "optimum", "bound", "best found" or "none"
    best_objective: float | None
    bound_violated: bool = False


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
        return row["objective"] <= target + self.tol * max(abs(target), 1e-12)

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
            times = {lab: max(float(r.get("wall_time_s") or 0.0), 1e-6) for lab, r in by_label.items()
                     if self.solved(r)}
            best = min(times.values()) if times else None
            for lab in self.labels:
                t = times.get(lab)
                ratios[lab].append(math.inf if t is None or best is None else t / best)
        return {lab: sorted(v) for lab, v in ratios.items()}

    def summary(self, label: str) -> dict:
        rows = [r for r in self.rows if r["label"] == label]
        gaps = [g for g in (self.gap(r) for r in rows) if g is not None]
        times = [max(float(r.get("wall_time_s") or 0.0), 1e-6) for r in rows]
        counts = Counter(status_label(r) for r in rows)
        return {"label": label, "kind": self.kinds.get(label, "?"), "runs": len(rows),
                "counts": counts, "solved": sum(self.solved(r) for r in rows),
                "median_gap": statistics.median(gaps) if gaps else None,
                "max_gap": max(gaps) if gaps else None,
                "geomean_time_s": math.exp(statistics.fmean(math.log(t) for t in times)) if times else None}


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
    if optima:
        return Reference(float(optima[0]), "optimum", best)
    bounds = [r["bound"] for r in rows if r.get("bound") is not None and r.get("exact")]
    if bounds:
        b = max(bounds)
        violated = best is not None and best < b - NOISE_GAP * max(abs(b), 1e-12)
        return Reference(b, "bound", best, violated)
    if best is not None:
        return Reference(best, "best found", best)
    return Reference(None, "none", None)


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

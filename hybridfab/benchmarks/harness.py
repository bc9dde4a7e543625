"""The solver benchmark harness, generic over stages.

``run_benchmark(stage, instances, solvers, ...)`` solves every instance with every solver and
seed and returns one row per run, straight from :meth:`Result.to_dict` plus ``instance``,
``seed``, ``size`` and ``known_optimum``. ``write_reports`` writes, under ``out_dir``:

``<stage>.json``    the rows of this run (a JSON list)
``results.jsonl``   the same rows appended, one JSON object per line (all stages, all runs)
``<stage>.md``      a table instance x solver -> objective, gap to the reference, time, status
``<stage>.png``     gap versus time (matplotlib, Agg), with each run's incumbent history

The reference of an instance is its known optimum, else an objective some run proved optimal,
else the best (largest) proven bound, else the best objective found; the table says which.
"""

from __future__ import annotations

import json
import math
import platform
import statistics
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from formulations.errors import InvalidProblem, Unsupported
from solvers import SolveOptions, get_solver


@dataclass(frozen=True)
class Instance:
    """One benchmark instance: a problem of the stage, named, with its optimum if known."""

    name: str
    problem: Any
    known_optimum: float | None = None
    size: int | None = None
    meta: dict = field(default_factory=dict)


def _row(stage: str, inst: Instance, seed: int, d: dict) -> dict:
    return {**d, "stage": stage, "instance": inst.name, "seed": seed, "size": inst.size,
            "known_optimum": inst.known_optimum, **({"meta": inst.meta} if inst.meta else {})}


def run_one(stage: str, inst: Instance, solver: str, seed: int, *, time_limit_s: float,
            threads: int = 1, backend: dict | None = None, include_solution: bool = False,
            rel_gap: float = 0.0, verbose: bool = False, include_log: bool = False,
            work_limit: float | None = None) -> dict:
    """Solve one instance once; a solver that refuses the instance gives an ``error`` row."""
    opts = SolveOptions(time_limit_s=time_limit_s, seed=seed, threads=threads, rel_gap=rel_gap,
                        verbose=verbose, backend=dict((backend or {}).get(solver, {})), work_limit=work_limit)
    try:
        res = get_solver(stage, solver).solve(inst.problem, opts)
    except (Unsupported, InvalidProblem) as exc:
        return _row(stage, inst, seed, {
            "stage": stage, "solver": solver, "status": "error", "objective": None, "bound": None,
            "gap": None, "wall_time_s": 0.0, "stop_reason": "unsupported", "history": [],
            "options": opts.to_dict(), "extra": {}, "message": str(exc).splitlines()[0]})
    return _row(stage, inst, seed, res.to_dict(include_solution=include_solution, include_log=include_log))


def run_benchmark(stage: str, instances: Sequence[Instance], solvers: Sequence[str], *,
                  time_limit_s: float, seeds: Sequence[int] = (0,), threads: int = 1,
                  backend: dict | None = None, include_solution: bool = False,
                  on_run: Callable[[dict], None] | None = None) -> list[dict]:
    """Every instance x solver x seed; ``backend`` maps a solver name to its backend options;
    ``include_solution`` keeps each run's solution in its row (``"solution"``).

    ``on_run(row)`` is called after each run (progress bars, printing).
    """
    for name in solvers:  # fail before any work on a misspelt solver name
        get_solver(stage, name)
    rows = []
    for inst in instances:
        for name in solvers:
            for seed in seeds:
                row = run_one(stage, inst, name, seed, time_limit_s=time_limit_s, threads=threads,
                              backend=backend, include_solution=include_solution)
                rows.append(row)
                if on_run is not None:
                    on_run(row)
    return rows


# -- summaries ---------------------------------------------------------------------------------

def references(rows: Sequence[dict]) -> dict[str, tuple[float | None, str]]:
    """instance -> (reference value, what it is)."""
    out = {}
    for inst in dict.fromkeys(r["instance"] for r in rows):
        rs = [r for r in rows if r["instance"] == inst]
        known = next((r["known_optimum"] for r in rs if r.get("known_optimum") is not None), None)
        proven = [r["objective"] for r in rs if r["status"] == "optimal" and r["objective"] is not None]
        bounds = [r["bound"] for r in rs if r.get("bound") is not None]
        objs = [r["objective"] for r in rs if r["objective"] is not None]
        if known is not None:
            out[inst] = (float(known), "known optimum")
        elif proven:
            out[inst] = (min(proven), "proven optimum")
        elif bounds:
            out[inst] = (max(bounds), "best bound")
        elif objs:
            out[inst] = (min(objs), "best found")
        else:
            out[inst] = (None, "none")
    return out


def gap_to(value: float | None, ref: float | None) -> float | None:
    if value is None or ref is None:
        return None
    if ref == 0:
        return 0.0 if value == 0 else math.inf
    return (value - ref) / abs(ref)


def summarize(rows: Sequence[dict]) -> list[dict]:
    """One entry per (instance, solver): objectives over seeds, gap of the mean, mean time."""
    refs = references(rows)
    out = []
    keys = dict.fromkeys((r["instance"], r["solver"]) for r in rows)
    for inst, solver in keys:
        rs = [r for r in rows if r["instance"] == inst and r["solver"] == solver]
        objs = [r["objective"] for r in rs if r["objective"] is not None]
        bounds = [r["bound"] for r in rs if r["bound"] is not None]
        ref, ref_kind = refs[inst]
        mean_obj = statistics.fmean(objs) if objs else None
        statuses: dict[str, int] = {}
        for r in rs:
            statuses[r["status"]] = statuses.get(r["status"], 0) + 1
        out.append({
            "instance": inst, "solver": solver, "size": rs[0].get("size"), "runs": len(rs),
            "objective_mean": mean_obj, "objective_best": min(objs) if objs else None,
            "objective_worst": max(objs) if objs else None, "bound_best": max(bounds) if bounds else None,
            "reference": ref, "reference_kind": ref_kind, "gap_mean": gap_to(mean_obj, ref),
            "gap_best": gap_to(min(objs) if objs else None, ref),
            "time_mean_s": statistics.fmean(r["wall_time_s"] for r in rs),
            "time_max_s": max(r["wall_time_s"] for r in rs),
            "statuses": statuses, "stop_reasons": sorted({r["stop_reason"] for r in rs if r["stop_reason"]}),
            "messages": sorted({r["message"] for r in rs if r.get("message")}),
        })
    return out


def _fmt(x, spec=".6g"):
    return "-" if x is None else format(x, spec)


def _pct(x):
    if x is None:
        return "-"
    return "inf" if math.isinf(x) else f"{100 * x:.3g} %"


def markdown(stage: str, rows: Sequence[dict], title: str | None = None) -> str:
    """The table of :func:`summarize`, with the environment and run settings in a header."""
    from importlib import metadata

    versions = []
    for pkg in ("ortools", "numpy", "scipy"):
        try:
            versions.append(f"{pkg} {metadata.version(pkg)}")
        except metadata.PackageNotFoundError:
            continue
    limits = sorted({r["options"].get("time_limit_s") for r in rows if r.get("options")})
    seeds = sorted({r["seed"] for r in rows})
    lines = [f"# {title or f'Benchmark: {stage}'}", "",
             f"Python {platform.python_version()}, {', '.join(versions)}; {platform.machine()}; "
             f"time limit {', '.join(f'{t:g}' for t in limits)} s; seeds {seeds}.", "",
             "Gap = (objective - reference) / reference; the reference is the known optimum when there "
             "is one, else a proven optimum, else the best bound, else the best objective found. "
             "With several seeds: mean objective (best..worst), mean time.", "",
             "| instance | n | reference | solver | status | objective | gap | bound | time s |",
             "|---|---:|---|---|---|---:|---:|---:|---:|"]
    for s in summarize(rows):
        obj = _fmt(s["objective_mean"])
        if s["runs"] > 1 and s["objective_best"] is not None and s["objective_best"] != s["objective_worst"]:
            obj += f" ({_fmt(s['objective_best'])}..{_fmt(s['objective_worst'])})"
        status = ", ".join(f"{k}" + (f"×{v}" if s["runs"] > 1 else "") for k, v in s["statuses"].items())
        if s["stop_reasons"]:
            status += f" ({', '.join(s['stop_reasons'])})"
        if s["messages"]:
            status += f": {s['messages'][0][:80]}"
        ref = f"{_fmt(s['reference'])} ({s['reference_kind']})"
        lines.append(f"| {s['instance']} | {_fmt(s['size'], 'd') if s['size'] is not None else '-'} | {ref} "
                     f"| {s['solver']} | {status} | {obj} | {_pct(s['gap_mean'])} | {_fmt(s['bound_best'])} "
                     f"| {s['time_mean_s']:.3f} |")
    return "\n".join(lines) + "\n"


def write_reports(stage: str, rows: Sequence[dict], out_dir, *, title: str | None = None,
                  plot: bool = True, name: str | None = None) -> dict[str, Path]:
    """Write ``<name>.json``, append ``results.jsonl``, write ``<name>.md`` and ``<name>.png``
    (``name`` defaults to the stage; benchmarks of one stage use their own names)."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    stem = name or stage
    paths = {"json": out / f"{stem}.json", "jsonl": out / "results.jsonl", "md": out / f"{stem}.md"}
    paths["json"].write_text(json.dumps(list(rows), indent=1) + "\n")
    with paths["jsonl"].open("a") as fh:
        for r in rows:
            fh.write(json.dumps(r) + "\n")
    paths["md"].write_text(markdown(stage, rows, title))
    if plot:
        from hybridfab.benchmarks.plot import plot_gap_vs_time

        paths["png"] = plot_gap_vs_time(stage, rows, references(rows), out / f"{stem}.png")
    return paths

"""One benchmark run: :class:`Instance` (what the study generators and loaders build) and
:func:`run_one` (solve it once, one JSON-ready row straight from :meth:`Result.to_dict`).

Studies (:mod:`hybridfab.benchmarks.study`) plan, run and store the rows; ``hybridfab report``
turns them into tables and plots with the one gap definition of :mod:`formulations.gap`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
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

"""A fallback chain per stage: try each solver in turn until one has a solution."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from solvers.options import SolveOptions
from solvers.registry import get_solver, is_available, solver_class
from solvers.result import Result


def solve_with_chain(stage: str, chain: str | Sequence[str], problem: Any,
                     options: SolveOptions | None = None) -> tuple[Result, list[Result]]:
    """Run ``chain`` (a name or a list of names) in order; return (chosen, all attempts).

    A solver whose backend is missing is skipped only if a later one exists; each attempt gets
    the full time limit of ``options``. The chosen result is the first with a solution, or the
    last attempt when none has one.
    """
    names = [chain] if isinstance(chain, str) else list(chain)
    if not names:
        raise ValueError(f"empty solver chain for stage {stage!r}")
    for n in names:
        solver_class(stage, n)  # unknown names raise before anything runs
    attempts: list[Result] = []
    for i, n in enumerate(names):
        if not is_available(stage, n) and i < len(names) - 1:
            continue
        res = get_solver(stage, n).solve(problem, options)
        attempts.append(res)
        if res.status.has_solution:
            return res, attempts
    return attempts[-1], attempts

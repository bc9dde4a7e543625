"""A fallback chain per stage: try each solver in turn until one has a solution.

One rule for every caller (the CLI, the job pipeline's driver, benchmarks):

- every name must be registered (an unknown one raises before anything runs);
- a solver whose backend is missing is skipped when a later one exists;
- a solver that refuses the problem (``Unsupported``: the problem type or cost kind it cannot
  encode, checked by :meth:`Solver.check` before any work, or a size it is limited to) is
  skipped with a note when a later one exists, or when an earlier attempt ran;
- each attempt gets the full time limit; the chosen result is the first with a solution, or
  the last attempt when none has one.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

from formulations.errors import Unsupported
from solvers.options import SolveOptions
from solvers.registry import is_available, solver_class
from solvers.result import Result


@dataclass
class ChainRun:
    """What a chain did: the chosen Result, every attempt, and the solvers passed over (why)."""

    chosen: Result
    attempts: list[Result]
    skipped: list[str] = field(default_factory=list)


def run_chain(stage: str, chain: str | Sequence[str], problem: Any,
              options: SolveOptions | Callable[[str], SolveOptions] | None = None) -> ChainRun:
    """Run ``chain`` by the module's rule; ``options`` may be one SolveOptions or, per solver
    name, a function giving each its own (its backend table)."""
    names = [chain] if isinstance(chain, str) else list(chain)
    if not names:
        raise ValueError(f"empty solver chain for stage {stage!r}")
    for n in names:
        solver_class(stage, n)  # unknown names raise before anything runs
    attempts: list[Result] = []
    skipped: list[str] = []
    for i, n in enumerate(names):
        last = i == len(names) - 1
        if not is_available(stage, n) and not last:
            skipped.append(f"{n}: backend not installed")
            continue
        opts = options(n) if callable(options) else (options or SolveOptions())
        try:
            res = solver_class(stage, n)().solve(problem, opts)
        except Unsupported as exc:
            if last and not attempts:
                if skipped:
                    raise Unsupported(f"no solver of the {stage} chain {names} accepts this problem: "
                                      + "; ".join(skipped + [str(exc)])) from None
                raise
            skipped.append(f"{n}: {exc}")
            continue
        attempts.append(res)
        if res.status.has_solution:
            return ChainRun(res, attempts, skipped)
    return ChainRun(attempts[-1], attempts, skipped)


def solve_with_chain(stage: str, chain: str | Sequence[str], problem: Any,
                     options: SolveOptions | None = None) -> tuple[Result, list[Result]]:
    """:func:`run_chain`, returning (chosen, all attempts)."""
    run = run_chain(stage, chain, problem, options)
    return run.chosen, run.attempts

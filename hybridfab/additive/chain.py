"""Running a stage's solver chain from a job: try each name in turn until one has a solution.

Unlike :func:`solvers.solve_with_chain`, a solver that cannot encode the request (it raises
``Unsupported``, e.g. CP-SAT given a euclidean tour) is skipped with a note instead of
stopping the chain, so ``solver = ["cpsat", "ga"]`` works whatever the metric.
"""

from __future__ import annotations

from formulations.errors import Unsupported
from solvers import Result, SolveOptions, get_solver, is_available, solver_class


def solve_chain(stage: str, chain, problem, options: SolveOptions) -> tuple[Result, list[Result]]:
    names = [chain] if isinstance(chain, str) else list(chain)
    for n in names:
        solver_class(stage, n)   # unknown names fail before anything runs
    attempts: list[Result] = []
    refused: list[str] = []
    for i, n in enumerate(names):
        if not is_available(stage, n) and i < len(names) - 1:
            continue
        try:
            res = get_solver(stage, n).solve(problem, options)
        except Unsupported as exc:
            refused.append(f"{n}: {exc}")
            continue
        attempts.append(res)
        if res.status.has_solution:
            return res, attempts
    if not attempts:
        raise Unsupported(f"no solver of the {stage} chain {names} accepts this problem: "
                          + "; ".join(refused))
    return attempts[-1], attempts

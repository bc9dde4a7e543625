"""Work budgets (``SolveOptions.work_limit``) for the backends that count work themselves.

A work budget is what makes a heuristic's row reproducible on any machine: a run stopped by
it did the same steps wherever it ran. ``time_limit_s`` stays a safety cap; a run that hits
the cap first says ``time_limit`` (machine-dependent), one that spends its work says
``work_limit``.
"""

from __future__ import annotations

from solvers.result import StopReason


def counted_stop(options, done: int, limit: int) -> str:
    """Stop reason of a loop that ran ``done`` of ``limit`` steps (the limit from ``options.work``
    or the solver's own default)."""
    if done < limit:
        return StopReason.TIME_LIMIT
    return StopReason.WORK_LIMIT if options.work_limit is not None else StopReason.ITERATIONS


def work_stop(options, stop: str) -> str:
    """An iteration-limit stop is a ``work_limit`` stop when the limit came from ``work_limit``."""
    if stop == StopReason.ITERATIONS and options.work_limit is not None:
        return StopReason.WORK_LIMIT
    return stop


def cpsat_apply(prm, options) -> None:
    """CP-SAT: ``work_limit`` is ``max_deterministic_time`` (CP-SAT's deterministic seconds, a
    count of work units that does not depend on the machine for a fixed ``num_workers``)."""
    if options.work_limit is not None:
        prm.max_deterministic_time = float(options.work_limit)


def cpsat_stop(solver, options, stop: str) -> str:
    """``work_limit`` instead of ``time_limit`` when CP-SAT spent its deterministic budget."""
    if stop != StopReason.TIME_LIMIT or options.work_limit is None:
        return stop
    try:
        spent = float(solver.ResponseProto().deterministic_time)
    except Exception:  # an OR-Tools without the field: keep the honest time_limit
        return stop
    return StopReason.WORK_LIMIT if spent >= 0.999 * float(options.work_limit) else stop

"""The one call shape: ``solver.solve(problem, options) -> Result``.

:class:`Solver` implements ``solve`` once for everyone: it checks the problem type, times the
whole call, turns a crash into an ``ERROR`` result, recomputes the objective with the problem,
and refuses to call a solution with violations feasible. Subclasses implement ``_solve`` and
return a :class:`Raw`; heuristics report incumbents through :class:`Context`.
"""

from __future__ import annotations

import abc
import time
import traceback
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from formulations.errors import InvalidProblem, Unsupported
from solvers.options import InvalidOptions, SolveOptions
from solvers.result import Result, Status, StopReason


@dataclass
class Raw:
    """What a solver's ``_solve`` hands back; the base class builds the Result from it."""

    status: Status
    solution: Any = None
    bound: float | None = None
    stop_reason: str = ""
    log: str = ""
    extra: dict = field(default_factory=dict)


class Context:
    """Per-solve helpers: the deadline, a seeded RNG, and the incumbent history."""

    def __init__(self, options: SolveOptions):
        self.options = options
        self.t0 = time.perf_counter()
        self.deadline = self.t0 + options.time_limit_s
        self.rng = np.random.default_rng(options.seed)
        self.history: list[tuple[float, float]] = []
        self.log_lines: list[str] = []

    def elapsed(self) -> float:
        return time.perf_counter() - self.t0

    def time_left(self) -> float:
        return self.deadline - time.perf_counter()

    def expired(self) -> bool:
        return time.perf_counter() >= self.deadline

    def improve(self, objective: float) -> None:
        """Record a new incumbent objective (kept only if it improves)."""
        objective = float(objective)
        if not self.history or objective < self.history[-1][1]:
            self.history.append((self.elapsed(), objective))

    def log(self, line: str) -> None:
        self.log_lines.append(line)


def cost_kind(problem: Any) -> str | None:
    """``problem.cost_kind()``: the name of what it minimises (None if the problem has no such method)."""
    fn = getattr(problem, "cost_kind", None)
    return None if fn is None else str(fn())


class Solver(abc.ABC):
    """Base class of every registered solver.

    Class attributes (capabilities, read by the registry and the conformance tests):

    exact : bool -- builds a model and proves bounds (True) or searches heuristically.
    problems : tuple of problem classes this solver accepts.
    supports_costs : tuple of str -- cost/metric names it can encode; ``"callable"`` if it
        accepts arbitrary callables (heuristics do: they only need ``objective``).
    requires : tuple of str -- importable modules its backend needs.
    deterministic : bool -- same seed (and threads=1) gives the same answer.
    reproducible_rel : float -- how far apart (relative) two such answers may be: 0 for the
        same objective to the bit; an interior-point solver's iterates depend on how its
        numerical kernels round (data alignment, SIMD), so they agree to its tolerance only.
    backend_options : dict -- every key ``SolveOptions.backend`` may hold, with its default.
        :meth:`solve` refuses any other key before any work (one error text for every solver);
        a solver that also passes its backend's own parameters through (CP-SAT's) lists them in
        :meth:`backend_passthrough`.

    The cost check: every problem says what it minimises with ``problem.cost_kind()`` (a metric
    or energy name, or ``"callable"`` for a user function). A solver lists in ``supports_costs``
    the kinds it encodes; ``"callable"`` there means it only needs ``problem.objective`` and so
    takes any cost (it searches on the recomputed objective, or -- see each solver's doc --
    minimises its own energy and reports the problem's cost). :meth:`solve` refuses any other
    kind with :class:`~formulations.errors.Unsupported` before any work.
    work_unit : str -- what ``SolveOptions.work_limit`` counts for this solver ("generations",
        "kicks", "iterations", "deterministic seconds (CP-SAT)", ...); "" when it takes no work
        limit (a direct method, or one that always stops by its own rule).
    default_work : float | None -- the work limit a ``budget = "work"`` study uses when its
        solver entry gives none.
    bound_kind : str -- what ``Result.bound`` is when there is one: "proven" (a lower bound on
        this problem's optimum; the default for exact solvers), "same-path" (a bound for answers
        on the same discretised path only), "" (no bound; the default for heuristics).
    same_path_as : tuple of str -- solvers of the stage whose "same-path" bound holds for this
        solver's answers when both ran with the same ``same_path_options`` (the report's
        certified gap uses it).
    same_path_options : tuple of str -- the backend options that define that path and grid.
    """

    stage: ClassVar[str] = ""
    name: ClassVar[str] = ""
    exact: ClassVar[bool] = False
    problems: ClassVar[tuple] = ()
    supports_costs: ClassVar[tuple] = ("callable",)
    requires: ClassVar[tuple] = ()
    deterministic: ClassVar[bool] = True
    reproducible_rel: ClassVar[float] = 0.0
    backend_options: ClassVar[dict] = {}

    @classmethod
    def backend_passthrough(cls) -> frozenset:
        """Backend keys accepted beyond :attr:`backend_options` (none unless a solver says so)."""
        return frozenset()

    @classmethod
    def check_backend(cls, backend: dict) -> None:
        """Raise :class:`InvalidOptions` for a key neither declared nor passed through."""
        declared = set(cls.backend_options)
        unknown = sorted(k for k in backend if k not in declared)
        if unknown:
            extra = cls.backend_passthrough()
            unknown = [k for k in unknown if k not in extra]
        if unknown:
            import difflib

            hint = ""
            close = difflib.get_close_matches(unknown[0], sorted(declared), n=1)
            if close:
                hint = f"; did you mean {close[0]!r}?"
            valid = ", ".join(sorted(declared)) or "none"
            more = " (and the backend's own parameters)" if cls.backend_passthrough() else ""
            raise InvalidOptions(f"{cls.stage}/{cls.name}: unknown backend option(s) {unknown}; "
                                 f"valid: {valid}{more}{hint}")

    @classmethod
    def backend(cls, options: SolveOptions) -> dict:
        """The declared defaults with ``options.backend`` over them (checked)."""
        cls.check_backend(options.backend)
        return {**cls.backend_options, **options.backend}

    @classmethod
    def supports_cost(cls, kind: str) -> bool:
        return "callable" in cls.supports_costs or kind in cls.supports_costs

    @classmethod
    def check_cost(cls, problem: Any) -> None:
        """Raise :class:`Unsupported` when the solver cannot encode the problem's cost kind."""
        kind = cost_kind(problem)
        if kind is not None and not cls.supports_cost(kind):
            raise Unsupported(f"{cls.stage}/{cls.name} cannot minimise a {kind!r} cost; it encodes: "
                              f"{', '.join(cls.supports_costs)}")

    @classmethod
    def check(cls, problem: Any, options: SolveOptions) -> None:
        """Everything :meth:`solve` refuses before any work: problem type, backend keys, cost kind."""
        if not cls.accepts(problem):
            names = ", ".join(p.__name__ for p in cls.problems)
            raise Unsupported(f"solver {cls.stage}/{cls.name} accepts {names}, "
                              f"not {type(problem).__name__}")
        cls.check_backend(options.backend)
        cls.check_cost(problem)
    work_unit: ClassVar[str] = ""
    default_work: ClassVar[float | None] = None
    bound_kind: ClassVar[str] = ""
    same_path_as: ClassVar[tuple] = ()
    same_path_options: ClassVar[tuple] = ()

    @classmethod
    def accepts(cls, problem: Any) -> bool:
        return not cls.problems or isinstance(problem, cls.problems)

    @classmethod
    def promises_solution(cls, problem: Any) -> bool:
        """Whether this solver claims to find a feasible answer to ``problem`` (the conformance
        suite holds it to that); a solver defined on part of its problems' space says which."""
        return True

    def solve(self, problem: Any, options: SolveOptions | None = None) -> Result:
        options = SolveOptions() if options is None else options
        if not isinstance(options, SolveOptions):
            raise TypeError(f"options must be a SolveOptions, got {type(options).__name__}")
        self.check(problem, options)
        ctx = Context(options)
        try:
            raw = self._solve(problem, options, ctx)
        except (Unsupported, InvalidProblem, InvalidOptions):  # bad input, not a crash
            raise
        except Exception as exc:  # a crash inside a backend is a Result, not an exception
            return Result(self.stage, self.name, Status.ERROR, wall_time_s=ctx.elapsed(),
                          stop_reason=StopReason.ERROR, options=options.to_dict(),
                          log="\n".join(ctx.log_lines + [f"{type(exc).__name__}: {exc}",
                                                        traceback.format_exc()]),
                          history=tuple(ctx.history))
        return self._finish(problem, options, ctx, raw)

    def _finish(self, problem, options, ctx: Context, raw: Raw) -> Result:
        status, objective, extra = raw.status, None, dict(raw.extra)
        if raw.solution is not None:
            violations = problem.violations(raw.solution)
            if violations:
                extra["violations"] = violations[:20]
                if status.has_solution:
                    status = Status.NO_SOLUTION
            else:
                objective = float(problem.objective(raw.solution))
        elif status.has_solution:
            status = Status.NO_SOLUTION
        bound = None if raw.bound is None else float(raw.bound)
        if status == Status.OPTIMAL and bound is None:
            bound = objective  # an optimality proof is a bound equal to the objective
        log = "\n".join(ctx.log_lines + ([raw.log] if raw.log else []))
        return Result(self.stage, self.name, status, objective=objective, bound=bound,
                      wall_time_s=ctx.elapsed(), solution=raw.solution,
                      stop_reason=raw.stop_reason, history=tuple(ctx.history),
                      log=log, options=options.to_dict(), extra=extra)

    @abc.abstractmethod
    def _solve(self, problem: Any, options: SolveOptions, ctx: Context) -> Raw:
        """Solve ``problem`` within ``options.time_limit_s``; report incumbents via ``ctx``."""

"""One frozen record for every stage and solver: the answer, how good it is, how it ended."""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from formulations.gap import gap


class Status(enum.Enum):
    OPTIMAL = "optimal"          # proven optimal (exact solver, gap within rel_gap), or a local
                                 # optimum certified by the backend for NLPs (stop_reason says so)
    FEASIBLE = "feasible"        # a valid solution, optimality not proven
    INFEASIBLE = "infeasible"    # proven: no solution exists
    NO_SOLUTION = "no_solution"  # none found (time limit, heuristic failure), nothing proven
    ERROR = "error"              # the backend crashed; message in ``log``

    @property
    def has_solution(self) -> bool:
        return self in (Status.OPTIMAL, Status.FEASIBLE)

    def __str__(self) -> str:
        return self.value


class StopReason:
    """Conventional ``stop_reason`` strings (free text is allowed for anything else)."""

    TIME_LIMIT = "time_limit"
    CONVERGED = "converged"      # the method's own stopping rule (local optimum, no improvement)
    PROVEN = "proven"            # optimality or infeasibility proven
    GAP = "gap"                  # rel_gap reached
    ITERATIONS = "iterations"    # iteration/generation limit
    WORK_LIMIT = "work_limit"    # SolveOptions.work_limit reached (machine-independent)
    ERROR = "error"


@dataclass(frozen=True)
class Result:
    """The outcome of one ``solve()``.

    objective : float | None -- ``problem.objective(solution)``, never the solver's own number.
    bound : float | None -- best proven lower bound (minimisation); None for heuristics.
    wall_time_s : float, s -- perf_counter around the whole ``solve()``.
    history : list of (t_s, objective) -- incumbent improvements, for convergence plots.
    """

    stage: str
    solver: str
    status: Status
    objective: float | None = None
    bound: float | None = None
    wall_time_s: float = 0.0
    solution: Any = None
    stop_reason: str = ""
    history: tuple = ()
    log: str = ""
    options: dict = field(default_factory=dict)
    extra: dict = field(default_factory=dict)

    @property
    def gap(self) -> float | None:
        """(objective - bound) / max(|objective|, |bound|): :func:`formulations.gap.gap`, the one
        gap definition every report uses."""
        return gap(self.objective, self.bound)

    def summary(self) -> str:
        def f(x):
            return "-" if x is None else f"{x:.6g}"

        gap = self.gap
        gap_s = "-" if gap is None else f"{100 * gap:.3g}%"
        return (
            f"{self.stage}/{self.solver}: {self.status.value}  objective {f(self.objective)}  "
            f"bound {f(self.bound)}  gap {gap_s}  time {self.wall_time_s:.3f}s"
            + (f"  ({self.stop_reason})" if self.stop_reason else "")
        )

    def to_dict(self, include_solution: bool = False, include_log: bool = False) -> dict:
        """JSON-ready dictionary (numpy values converted)."""
        d = {
            "stage": self.stage,
            "solver": self.solver,
            "status": self.status.value,
            "objective": jsonable(self.objective),
            "bound": jsonable(self.bound),
            "gap": jsonable(self.gap),
            "wall_time_s": self.wall_time_s,
            "stop_reason": self.stop_reason,
            "history": [[float(t), jsonable(v)] for t, v in self.history],
            "options": jsonable(self.options),
            "extra": jsonable(self.extra),
        }
        if include_solution:
            d["solution"] = jsonable(self.solution)
        if include_log:
            d["log"] = self.log
        return d


def jsonable(x):
    """``x`` as plain JSON values: numpy scalars and arrays, enums, dataclasses, ``to_dict()``
    objects; non-finite floats become None; anything else its repr."""
    if x is None or isinstance(x, (bool, str)):
        return x
    if isinstance(x, np.bool_):
        return bool(x)
    if isinstance(x, enum.Enum):
        return x.value
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, (float, np.floating)):
        x = float(x)
        return x if math.isfinite(x) else None
    if isinstance(x, int):
        return x
    if isinstance(x, np.ndarray):
        return jsonable(x.tolist())
    if isinstance(x, dict):
        return {str(k): jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [jsonable(v) for v in x]
    if hasattr(x, "to_dict"):
        return jsonable(x.to_dict())
    if hasattr(x, "__dataclass_fields__"):
        return {k: jsonable(getattr(x, k)) for k in x.__dataclass_fields__}
    if callable(x):
        return getattr(x, "__name__", repr(x))
    return repr(x)

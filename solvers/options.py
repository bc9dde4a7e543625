"""Typed common solver options plus an untyped pass-through for the backend."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, fields
from typing import Any


class InvalidOptions(ValueError):
    """A solve option has an impossible value (negative time limit, ...)."""


@dataclass(frozen=True)
class SolveOptions:
    """Options every solver understands.

    time_limit_s : float, s -- wall-clock budget for the whole ``solve()``; every solver,
        heuristics included, returns its best answer when it runs out.
    seed : int -- the only source of randomness (``np.random.default_rng(seed)``).
    threads : int -- worker threads the backend may use.
    rel_gap : float -- stop once (objective - bound) / objective <= rel_gap (exact solvers).
    work_limit : float | None -- a budget of work in the solver's own unit (its ``work_unit``,
        shown by ``hybridfab solvers``: generations, kicks, iterations, CP-SAT deterministic
        time, ...). A run that stops on it is reproducible on any machine (stop reason
        ``work_limit``); ``time_limit_s`` still holds as a safety cap. None: no work budget.
    verbose : bool -- keep the backend log in ``Result.log`` (solvers never print).
    backend : dict -- passed through as-is to the backend (e.g. ``{"num_workers": 8}``).

    A misspelt option is a ``TypeError`` (dataclass keyword check); :meth:`from_dict` does the
    same for dictionaries and lists the valid names.
    """

    time_limit_s: float = 10.0
    seed: int = 0
    threads: int = 1
    rel_gap: float = 0.0
    verbose: bool = False
    backend: dict = field(default_factory=dict)
    work_limit: float | None = None

    def __post_init__(self):
        t = self.time_limit_s
        if not isinstance(t, (int, float)) or math.isnan(t) or t <= 0:
            raise InvalidOptions(f"time limit must be a positive number of seconds, got {t!r}")
        if not isinstance(self.seed, int) or isinstance(self.seed, bool) or self.seed < 0:
            raise InvalidOptions(f"seed must be an integer >= 0 (numpy's generators take no negative "
                                 f"seed), got {self.seed!r}")
        if not isinstance(self.threads, int) or self.threads < 1:
            raise InvalidOptions(f"threads must be an integer >= 1, got {self.threads!r}")
        if not (0.0 <= float(self.rel_gap) < 1.0):
            raise InvalidOptions(f"rel_gap must be in [0, 1), got {self.rel_gap!r}")
        w = self.work_limit
        if w is not None and (isinstance(w, bool) or not isinstance(w, (int, float)) or math.isnan(w) or w <= 0):
            raise InvalidOptions(f"work_limit must be a positive number (in the solver's work unit) or None, "
                                 f"got {w!r}")
        if not isinstance(self.backend, dict):
            raise InvalidOptions(f"backend options must be a table/dict, got {type(self.backend).__name__}")

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> SolveOptions:
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise TypeError(f"unknown solve option(s) {unknown}; valid: {sorted(known)}")
        return cls(**data)

    def check_backend(self, valid, solver: str) -> None:
        """Raise :class:`InvalidOptions` naming ``solver`` if ``backend`` has a key not in ``valid``."""
        unknown = sorted(set(self.backend) - set(valid))
        if unknown:
            raise InvalidOptions(f"{solver}: unknown backend option(s) {unknown}; valid: {sorted(valid)}")

    def backend_over(self, defaults: dict, solver: str) -> dict:
        """``backend`` merged over ``defaults`` (checked with :meth:`check_backend`)."""
        self.check_backend(defaults, solver)
        return {**defaults, **self.backend}

    def work(self, default: int | None = None) -> int | None:
        """The work limit as a whole count (rounded up), else ``default``."""
        return default if self.work_limit is None else max(1, int(math.ceil(self.work_limit)))

    def replace(self, **changes) -> SolveOptions:
        d = asdict(self)
        d.update(changes)
        return SolveOptions.from_dict(d)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

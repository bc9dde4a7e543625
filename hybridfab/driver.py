"""The driver: one solver plan per stage, and one run log of every solve.

Solver choice lives here alone. The pipeline builds a formulation from its domain data, asks
the driver for "the tsp stage on this problem" (:meth:`Driver.solve`) and reads back a
:class:`~solvers.Result`; the driver picks the chain (the job's ``[solvers]`` table over the
defaults declared once in :data:`DEFAULT_CHAINS`), runs it by the one fallback rule of
:func:`solvers.fallback.run_chain`, and records the call in its :class:`RunLog`, which is what
plan.json (``run_log``, ``results``) and the report read.

A job file's ``[solvers]`` table (every key optional)::

    [solvers]
    tsp = ["circuit", "two_opt"]                 # a name or a fallback chain
    transition = "toppra"                         # times and shapes every inter-part move
    pack = { chain = ["cpsat", "ga"], time_limit_s = 30, seed = 0 }
    pack.backend.ga = { population = 60 }         # backend options of one solver of the chain
    cost.pack = "mymodule:my_cost"                # a custom cost (module next to the job file)

A plan key is a stage of the solver toolkit (``orient``, ``pack``, ``sequential``, ``tsp``,
``transition``, ``flatten``) or a named use of one (``place``: a plate of one part, a pack
problem with no tour to optimise; ``order``: the carving's pen-up order, a tsp problem).
``sequential`` packs a one-by-one plate whose parts stand above a head box: positions and print
order together (:mod:`formulations.pack.sequential`).

Fast evaluators stay what they are: :func:`formulations.tsp.fast.shortest_tour` (Held-Karp /
ILS on a small matrix) scores candidate strategies inside the sequencing objective and orders
a layer's islands, and :func:`formulations.transition.stop_time_batch` is the ``stop`` solver's
exact answer for many moves at once; the driver records when the plan's figures come from one
(:meth:`Driver.evaluated`), so that nothing replaces a stage silently.
"""

from __future__ import annotations

import difflib
import importlib
import sys
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from hybridfab.errors import UserError

#: The default solver chain of every plan key, declared once.
DEFAULT_CHAINS: dict[str, tuple[str, ...]] = {
    "orient": ("sampled",),
    "pack": ("cpsat", "decomp"),
    "place": ("centre", "ga"),          # a single part: no tour to optimise (ga for a custom cost)
    "sequential": ("cpsat", "column"),  # one by one with tall parts: positions and print order together
    "tsp": ("circuit",),
    "transition": ("stop",),
    "flatten": ("arap", "lscm"),
    "order": ("two_opt",),
    "tsplib": ("two_opt", "circuit", "dfj"),   # `hybridfab tsp`: the first registered one
}
#: The solver-toolkit stage each plan key runs.
STAGE_OF: dict[str, str] = {"orient": "orient", "pack": "pack", "place": "pack", "sequential": "sequential",
                            "tsp": "tsp", "transition": "transition", "flatten": "flatten", "order": "tsp",
                            "tsplib": "tsp"}
#: Default time limit of one solve per plan key, s (job sections may set their own).
DEFAULT_TIME_S: dict[str, float] = {"orient": 5.0, "pack": 30.0, "place": 30.0, "sequential": 30.0, "tsp": 2.0, "transition": 2.0,
                                    "flatten": 30.0, "order": 5.0, "tsplib": 10.0}
#: Plan keys whose problem takes a custom cost from a job file, and the callable's signature
#: (``cost.pack`` also prices a single part's placement, the ``place`` key).
COST_SIGNATURES: dict[str, str] = {"pack": "cost(problem, centres) -> float",
                                   "orient": "cost(problem, up) -> float"}
_ENTRY_KEYS = ("chain", "time_limit_s", "seed", "backend")


def default_chain(key: str, *, available_only: bool = False) -> tuple[str, ...]:
    """The declared default chain of ``key`` (only registered, installed names if asked)."""
    chain = DEFAULT_CHAINS[key]
    if available_only:
        from solvers import is_available, solvers_for

        known = set(solvers_for(STAGE_OF[key]))
        chain = tuple(n for n in chain if n in known and is_available(STAGE_OF[key], n))
    return chain


@dataclass(frozen=True)
class StagePlan:
    """How one plan key is solved: the chain, one solve's budget and seed, backend options per
    solver name, and the job's custom cost (None: the formulation's own)."""

    key: str
    chain: tuple[str, ...]
    time_limit_s: float
    seed: int = 0
    backend: dict = field(default_factory=dict)
    cost: Callable | None = None
    cost_name: str = ""
    source: str = "default"            # "default" | "[solvers]" | the legacy key that set it

    @property
    def stage(self) -> str:
        return STAGE_OF[self.key]

    def options(self, name: str, *, threads: int = 1, time_limit_s: float | None = None):
        from solvers import SolveOptions

        return SolveOptions(time_limit_s=self.time_limit_s if time_limit_s is None else time_limit_s,
                            seed=self.seed, threads=threads, backend=dict(self.backend.get(name, {})))

    def to_dict(self) -> dict:
        return {"stage": self.stage, "chain": list(self.chain), "time_limit_s": self.time_limit_s,
                "seed": self.seed, "backend": self.backend, "cost": self.cost_name or None,
                "source": self.source}


def _one_line(where: str, msg: str) -> UserError:
    return UserError(f"{where}: {msg}")


def _check_chain(key: str, chain, where: str) -> tuple[str, ...]:
    from solvers import UnknownSolver, solver_class

    names = (chain,) if isinstance(chain, str) else tuple(chain)
    if not names or any(not isinstance(n, str) or not n for n in names):
        raise _one_line(where, "must be a solver name or a non-empty list of names")
    for n in names:
        try:
            solver_class(STAGE_OF[key], n)
        except UnknownSolver as exc:
            from solvers import solvers_for

            close = difflib.get_close_matches(n, solvers_for(STAGE_OF[key]), n=1)
            hint = f"; did you mean {close[0]!r}?" if close else ""
            raise _one_line(where, f"{exc}{hint}") from None
    return names


def _check_backend(key: str, chain: tuple[str, ...], backend, where: str) -> dict:
    from solvers import InvalidOptions, solver_class

    if not isinstance(backend, dict):
        raise _one_line(where, f"must be a table of solver name -> options, got {backend!r}")
    out = {}
    for name, opts in backend.items():
        if name not in chain:
            close = difflib.get_close_matches(name, chain, n=1)
            hint = f"; did you mean {close[0]!r}?" if close else f"; the chain is {list(chain)}"
            raise _one_line(f"{where}.{name}", f"{name!r} is not in the {key} chain{hint}")
        if not isinstance(opts, dict):
            raise _one_line(f"{where}.{name}", f"must be a table of backend options, got {opts!r}")
        try:
            solver_class(STAGE_OF[key], name).check_backend(opts)
        except InvalidOptions as exc:
            raise _one_line(f"{where}.{name}", str(exc)) from None
        out[name] = dict(opts)
    return out


def load_cost(spec: str, key: str, base_dir: Path | None = None, where: str = "cost") -> Callable:
    """``"module:function"`` -> the function (the module is looked up next to the job file first)."""
    if not isinstance(spec, str) or spec.count(":") != 1 or not all(spec.split(":")):
        raise _one_line(where, f"must be \"module:function\" (a {COST_SIGNATURES[key]}), got {spec!r}")
    mod_name, fn_name = spec.split(":")
    added = False
    if base_dir is not None and str(base_dir) not in sys.path:
        sys.path.insert(0, str(base_dir))
        added = True
    try:
        mod = importlib.import_module(mod_name)
    except ModuleNotFoundError as exc:
        raise _one_line(where, f"no module {mod_name!r} ({exc}); put {mod_name}.py next to the job "
                               f"file or on PYTHONPATH") from None
    except Exception as exc:
        raise _one_line(where, f"importing {mod_name!r} failed: {type(exc).__name__}: {exc}") from None
    finally:
        if added:
            sys.path.remove(str(base_dir))
    fn = getattr(mod, fn_name, None)
    if fn is None:
        names = [n for n in dir(mod) if not n.startswith("_") and callable(getattr(mod, n))]
        close = difflib.get_close_matches(fn_name, names, n=1)
        hint = f"; did you mean {close[0]!r}?" if close else ""
        raise _one_line(where, f"module {mod_name!r} has no {fn_name!r}{hint}")
    if not callable(fn):
        raise _one_line(where, f"{spec} is not a function (expected a {COST_SIGNATURES[key]})")
    return fn


#: the plan keys a print job's [solvers] table may name (a carve job: CARVE_KEYS)
PRINT_KEYS = ("orient", "pack", "place", "sequential", "tsp", "transition")
CARVE_KEYS = ("flatten", "order")


def parse_solvers(table: dict, where: str = "solvers", base_dir: Path | None = None,
                  keys: tuple[str, ...] = PRINT_KEYS) -> dict[str, StagePlan]:
    """A job's ``[solvers]`` table -> {plan key: StagePlan}; every mistake is one UserError line.
    ``keys``: the plan keys this kind of job runs (naming another would be silently unused)."""
    if not isinstance(table, dict):
        raise _one_line(where, f"must be a table, got {table!r}")
    valid = set(keys) | ({"cost"} if set(COST_SIGNATURES) & set(keys) else set())
    out: dict[str, dict] = {}
    for key, value in table.items():
        if key not in valid:
            close = difflib.get_close_matches(key, sorted(valid), n=1)
            hint = f"; did you mean {close[0]!r}?" if close else f"; valid keys: {', '.join(sorted(valid))}"
            raise UserError(f"unknown key {key!r} in [{where}]{hint}")
        if key == "cost":
            continue
        w = f"{where}.{key}"
        entry: dict[str, Any] = {}
        if isinstance(value, dict):
            for k in value:
                if k not in _ENTRY_KEYS:
                    close = difflib.get_close_matches(k, _ENTRY_KEYS, n=1)
                    hint = f"; did you mean {close[0]!r}?" if close else f"; valid keys: {', '.join(_ENTRY_KEYS)}"
                    raise UserError(f"unknown key {k!r} in {w}{hint}")
            if "chain" not in value:
                raise _one_line(w, "a table needs chain = [...] (or give the chain itself: "
                                   f"{key} = [\"{DEFAULT_CHAINS[key][0]}\"])")
            entry["chain"] = _check_chain(key, value["chain"], f"{w}.chain")
            if "time_limit_s" in value:
                t = value["time_limit_s"]
                if isinstance(t, bool) or not isinstance(t, (int, float)) or not t > 0:
                    raise _one_line(f"{w}.time_limit_s", f"must be a positive number of seconds, got {t!r}")
                entry["time_limit_s"] = float(t)
            if "seed" in value:
                s = value["seed"]
                if isinstance(s, bool) or not isinstance(s, int) or s < 0:
                    raise _one_line(f"{w}.seed", f"must be an integer >= 0, got {s!r}")
                entry["seed"] = s
            if "backend" in value:
                entry["backend"] = _check_backend(key, entry["chain"], value["backend"], f"{w}.backend")
        elif isinstance(value, (str, list)):
            entry["chain"] = _check_chain(key, value, w)
        else:
            raise _one_line(w, f"must be a solver name, a list of names or a table with chain = [...], "
                               f"got {value!r}")
        out[key] = entry
    costs = table.get("cost", {})
    if not isinstance(costs, dict):
        raise _one_line(f"{where}.cost", f"must be a table such as cost.pack = \"module:function\", got {costs!r}")
    for key, spec in costs.items():
        w = f"{where}.cost.{key}"
        if key not in COST_SIGNATURES or key not in keys:
            extra = (f" (the {key} stage's cost is fixed by the machine: move times)"
                     if key in ("tsp", "transition") else "")
            raise _one_line(w, f"a job file can give a custom cost to "
                               f"{', '.join(sorted(set(COST_SIGNATURES) & set(keys)))} only{extra}")
        entry = out.setdefault(key, {})
        entry["cost"] = load_cost(spec, key, base_dir, w)
        entry["cost_name"] = spec
    return {k: StagePlan(key=k, chain=e.get("chain", DEFAULT_CHAINS[k]),
                         time_limit_s=e.get("time_limit_s", DEFAULT_TIME_S[k]), seed=e.get("seed", 0),
                         backend=e.get("backend", {}), cost=e.get("cost"), cost_name=e.get("cost_name", ""),
                         source="[solvers]" if "chain" in e else "default")
            for k, e in out.items()}


# -- the run log ---------------------------------------------------------------------------------
@dataclass
class Call:
    """One stage call: what was asked (key, label, part), the chain, and every attempt."""

    key: str
    stage: str
    label: str
    part: str
    chain: tuple[str, ...]
    chosen: Any                         # Result, or None for an evaluator entry
    attempts: list = field(default_factory=list)
    skipped: list = field(default_factory=list)
    evaluator: str = ""
    summary: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        d: dict[str, Any] = {"key": self.key, "stage": self.stage, "call": self.label, "chain": list(self.chain)}
        if self.part:
            d["part"] = self.part
        if self.evaluator:
            d["evaluator"] = self.evaluator
            d.update(self.summary)
            return d
        c = self.chosen
        d.update({"solver": c.solver, "status": c.status.value, "objective": c.objective, "bound": c.bound,
                  "wall_time_s": c.wall_time_s, "attempts": [a.solver for a in self.attempts]})
        if self.skipped:
            d["skipped"] = list(self.skipped)
        d.update(self.summary)
        return d


class RunLog:
    """Every stage call of one run, in order."""

    def __init__(self):
        self.calls: list[Call] = []

    def add(self, call: Call) -> Call:
        self.calls.append(call)
        return call

    def results(self, *, stages: tuple[str, ...] | None = None) -> list:
        """Every attempted Result (chosen or not), in call order."""
        return [a for c in self.calls if stages is None or c.stage in stages for a in c.attempts]

    def result_parts(self, *, stages: tuple[str, ...] | None = None) -> list[str]:
        return [c.part for c in self.calls if stages is None or c.stage in stages for _ in c.attempts]

    def to_list(self) -> list[dict]:
        return [c.to_dict() for c in self.calls]


class Driver:
    """One solver plan per stage and one run log; see the module doc."""

    def __init__(self, plans: dict[str, StagePlan] | None = None):
        self.plans = dict(plans or {})
        self.log = RunLog()

    @classmethod
    def for_job(cls, job) -> Driver:
        """The job's plan: ``[solvers]`` over the stage sections' keys over the defaults."""
        return cls.from_sections(layout=job.layout, orient=job.orient, plan=job.plan,
                                 plans=getattr(job, "solver_plans", None))

    @classmethod
    def from_sections(cls, *, layout=None, orient=None, plan=None, plans=None) -> Driver:
        """A plan from the job sections that name solvers (``[layout]``, ``[orient]``, ``[plan]``;
        any may be None) under a parsed ``[solvers]`` table (``plans``), which wins."""
        plans = dict(plans or {})
        legacy = {}
        if layout is not None:
            legacy["pack"] = (layout.solver, layout.time_limit_s, layout.seed, "layout.solver")
            legacy["place"] = (None, layout.time_limit_s, layout.seed, "layout")
            legacy["sequential"] = (None, layout.time_limit_s, layout.seed, "layout")
        if orient is not None:
            legacy["orient"] = (orient.solver, orient.time_limit_s, orient.seed, "orient.solver")
        if plan is not None:
            legacy["tsp"] = (plan.tsp_solver or "", plan.time_limit_s, 0, "plan.tsp_solver")
            legacy["transition"] = (plan.transition_solver, plan.time_limit_s, 0, "plan.transition_solver")
        for key, (chain, t, seed, src) in legacy.items():
            p = plans.get(key)
            if p is not None and p.source == "[solvers]":
                continue                      # [solvers] wins over a section's key
            if chain is None or (isinstance(chain, str) and (chain,) == DEFAULT_CHAINS[key]):
                names, src = DEFAULT_CHAINS[key], "default"
            elif chain == "":
                names = ()                    # the stage switched off (tsp_solver = "": fast path only)
            else:
                names = (chain,) if isinstance(chain, str) else tuple(chain)
            plans[key] = StagePlan(key=key, chain=names, time_limit_s=t, seed=seed,
                                   backend={} if p is None else p.backend, cost=None if p is None else p.cost,
                                   cost_name="" if p is None else p.cost_name,
                                   source=src)
        return cls(plans)

    def plan(self, key: str) -> StagePlan:
        p = self.plans.get(key)
        if p is None:
            p = self.plans[key] = StagePlan(key=key, chain=DEFAULT_CHAINS[key], time_limit_s=DEFAULT_TIME_S[key])
        return p

    def chain(self, key: str) -> tuple[str, ...]:
        return self.plan(key).chain

    def enabled(self, key: str) -> bool:
        """False when the job switched the stage's solver off (``tsp_solver = ""``)."""
        return bool(self.plan(key).chain)

    def cost(self, key: str) -> Callable | None:
        return self.plan(key).cost

    def uses_default(self, key: str, chain: tuple[str, ...]) -> bool:
        return self.plan(key).chain == tuple(chain)

    def solve(self, key: str, problem, *, label: str = "", part: str = "", threads: int = 1,
              time_limit_s: float | None = None, summary: dict | None = None, record: bool = True):
        """Run ``key``'s chain on ``problem``; record the call (unless the caller records a
        summary of many calls itself with :meth:`record`); return the chosen Result."""
        from solvers.fallback import run_chain

        p = self.plan(key)
        if not p.chain:
            raise ValueError(f"the {key} stage is switched off in this job")
        run = run_chain(p.stage, p.chain, problem,
                        lambda n: p.options(n, threads=threads, time_limit_s=time_limit_s))
        if not record:
            return run.chosen
        self.log.add(Call(key, p.stage, label or getattr(problem, "name", "") or key, part, p.chain,
                          run.chosen, run.attempts, run.skipped, summary=dict(summary or {})))
        return run.chosen

    def record(self, key: str, result, *, label: str = "", part: str = "", summary: dict | None = None) -> None:
        """Record one Result standing for several unrecorded :meth:`solve` calls (``summary``
        says how many and what they add up to)."""
        self.log.add(Call(key, STAGE_OF[key], label or key, part, self.plan(key).chain, result, [result],
                          summary=dict(summary or {})))

    def evaluated(self, key: str, evaluator: str, *, label: str = "", summary: dict | None = None) -> None:
        """Record that the plan's figures for ``key`` come from a named fast evaluator."""
        self.log.add(Call(key, STAGE_OF[key], label or key, "", self.plan(key).chain, None,
                          evaluator=evaluator, summary=dict(summary or {})))

    def to_dict(self) -> dict:
        return {"plans": {k: p.to_dict() for k, p in sorted(self.plans.items())}, "calls": self.log.to_list()}


__all__ = ["CARVE_KEYS", "COST_SIGNATURES", "DEFAULT_CHAINS", "PRINT_KEYS", "STAGE_OF", "Call", "Driver", "RunLog", "StagePlan",
           "default_chain", "load_cost", "parse_solvers"]

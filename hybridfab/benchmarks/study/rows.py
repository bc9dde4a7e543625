"""Rows of a sweep: one per (stage, instance, solver, options, seed, repetition).

:func:`plan_rows` expands a study into :class:`Task` records (plain, picklable data); the
executor runs :func:`run_task` wherever it likes and gets back one JSON-ready row, straight
from ``Result.to_dict()`` plus the instance name, its known optimum, the cost name and the
row key. The key is a hash of what defines the row (never of where or when it ran), so a
resumed sweep skips finished rows and two executors produce the same keys.
"""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import dataclass, field
from typing import Any

from hybridfab.benchmarks.study.spec import InstanceSpec, Study, build_instance, instance_specs

#: fields a row always has (the report relies on them)
ROW_FIELDS = ("key", "study", "budget", "stage", "instance", "instance_sha256", "instance_seed", "size", "cost",
              "solver", "label", "exact", "seed", "rep", "status", "objective", "bound", "bound_kind", "gap",
              "known_optimum", "wall_time_s", "stop_reason", "history", "options", "extra", "message")

#: fields that depend on the machine's speed or load, not on the sweep's definition (the times
#: of ``history`` too; its objectives do not)
TIME_FIELDS = ("wall_time_s",)


def is_time_key(key: str) -> bool:
    """A measured duration in ``extra`` (``solver_time_s``, ``lkh_wall_s``...)."""
    return key.endswith(("time_s", "wall_s"))


@dataclass(frozen=True)
class Task:
    key: str
    study: str
    instance: InstanceSpec
    solver: str
    label: str
    options: dict = field(default_factory=dict)
    rep: int = 0
    budget: str = "time"


def row_key(stage: str, instance: dict, solver: str, label: str, options: dict, seed: int, rep: int) -> str:
    blob = json.dumps({"stage": stage, "instance": instance, "solver": solver, "label": label,
                       "options": options, "seed": seed, "rep": rep}, sort_keys=True, default=str)
    return hashlib.sha256(blob.encode()).hexdigest()[:20]


def plan_rows(study: Study) -> list[Task]:
    """Every row of the study, in a stable order (stage, instance, solver, seed, repetition)."""
    from solvers import solver_class

    tasks = []
    budget = study.study.budget
    specs = instance_specs(study)
    for spec in specs:
        for s in study.solvers:
            if s.stage != spec.stage:
                continue
            for seed in study.seeds(spec.stage):
                opts = {"time_limit_s": float(study.time_limit_s(spec.stage)), "seed": int(seed),
                        "threads": int(study.threads(spec.stage)), "rel_gap": float(s.rel_gap),
                        "verbose": bool(s.verbose), "backend": dict(s.backend)}
                if budget == "work":
                    w = s.work_limit if s.work_limit is not None else solver_class(s.stage, s.name).default_work
                    opts["work_limit"] = None if w is None else float(w)
                for rep in range(study.study.repetitions):
                    key = row_key(spec.stage, spec.identity(), s.name, s.display, opts, int(seed), rep)
                    tasks.append(Task(key, study.study.name, spec, s.name, s.display, opts, rep, budget))
    return tasks


_CACHE: dict[InstanceSpec, Any] = {}
_WARM: set[tuple[str, str]] = set()


def warm_up(stage: str, solver: str) -> None:
    """Solve the stage's tiny warm-up instance once in this process (result discarded)."""
    from hybridfab.benchmarks.study.generators import WARM_UP, get_generator
    from solvers import SolveOptions, get_solver

    if (stage, solver) in _WARM:
        return
    _WARM.add((stage, solver))
    name, params = WARM_UP[stage]
    try:
        problem = get_generator(stage, name, "warm-up")(0, **params).problem
        get_solver(stage, solver).solve(problem, SolveOptions(time_limit_s=2.0))
    except Exception:  # the real row will report whatever goes wrong
        pass


def _instance(spec: InstanceSpec):
    inst = _CACHE.get(spec)
    if inst is None:
        if len(_CACHE) > 32:
            _CACHE.clear()
        inst = _CACHE[spec] = build_instance(spec)
    return inst


def _base_row(task: Task) -> dict:
    spec = task.instance
    ident = hashlib.sha256(json.dumps(spec.identity(), sort_keys=True, default=str).encode()).hexdigest()
    return {"instance_sha256": spec.file_sha256 or ident, "instance_seed": spec.seed if spec.generator else None,
            "key": task.key, "study": task.study, "stage": spec.stage, "instance": spec.name,
            "budget": task.budget, "cost": spec.cost or "", "solver": task.solver, "label": task.label,
            "seed": task.options.get("seed", 0), "rep": task.rep}


def error_row(task: Task, message: str, stop_reason: str = "error", wall_time_s: float = 0.0) -> dict:
    """A row for a run that produced no Result (bad options, missing backend, worker lost)."""
    return {**_base_row(task), "size": None, "exact": None, "status": "error", "objective": None,
            "bound": None, "bound_kind": "", "gap": None, "known_optimum": None, "wall_time_s": wall_time_s,
            "stop_reason": stop_reason, "history": [], "options": task.options, "extra": {},
            "message": message.strip().splitlines()[0][:300] if message.strip() else stop_reason}


def run_task(task: Task) -> dict:
    """Solve one row (in any process) with the harness's ``run_one``; a JSON-ready dict."""
    from hybridfab.benchmarks.harness import run_one
    from solvers import InvalidOptions, is_available, solver_class

    threads = int(task.options.get("threads", 1))
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(var, str(threads))
    stage = task.instance.stage
    cls = solver_class(stage, task.solver)
    if not is_available(cls):
        return error_row(task, f"backend not installed: {', '.join(cls.requires)}", "unavailable")
    warm_up(stage, task.solver)
    o = task.options
    try:
        inst = _instance(task.instance)
        row = run_one(stage, inst, task.solver, int(o["seed"]), time_limit_s=float(o["time_limit_s"]),
                      threads=threads, backend={task.solver: dict(o.get("backend", {}))},
                      rel_gap=float(o.get("rel_gap", 0.0)), verbose=bool(o.get("verbose", False)),
                      include_log=True, work_limit=o.get("work_limit"))
    except (InvalidOptions, TypeError, ValueError) as exc:  # bad backend options, a bad instance
        return error_row(task, f"{type(exc).__name__}: {exc}")
    log = row.pop("log", "") or ""
    if row.get("status") == "error" and not row.get("message"):
        lines = [ln for ln in log.splitlines() if ln.strip() and not ln.startswith(("Traceback", " "))]
        row["message"] = lines[0][:300] if lines else (row.get("stop_reason") or "error")
    row.update(_base_row(task))
    from solvers.registry import bound_kind

    row.update({"exact": bool(cls.exact), "options": task.options, "bound_kind": bound_kind(cls)})
    if getattr(cls, "same_path_options", ()):   # the path and grid, for same-path bounds
        be = task.options.get("backend") or {}
        extra = {**(row.get("extra") or {}), "path_options": {k: be[k] for k in cls.same_path_options if k in be}}
        if cls.same_path_as:                      # whose same-path bounds hold for this answer
            extra["same_path_as"] = list(cls.same_path_as)
        row["extra"] = extra
    return {k: row.get(k) for k in ROW_FIELDS}


def comparable(row: dict) -> dict:
    """The row without its measured times (what must match across executors and machines when
    every row stopped by its own rule or its work limit): ``wall_time_s``, the times of
    ``history`` (its objectives stay) and the durations in ``extra``."""
    out = {k: v for k, v in row.items() if k not in TIME_FIELDS}
    out["history"] = [v for _, v in row.get("history") or []]
    out["extra"] = {k: v for k, v in (row.get("extra") or {}).items() if not is_time_key(k)}
    return out

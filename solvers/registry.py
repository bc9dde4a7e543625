"""Solvers registered by (stage, name), with capabilities declared on the class.

Solver modules register themselves on import; :func:`_load_all` imports every module of the
``solvers`` package (except the core ones) the first time the registry is queried. Backends
(OR-Tools, CasADi, ...) are imported inside ``solve()``, never at module level, so listing works
without them; availability is probed with ``importlib.util.find_spec``.
"""

from __future__ import annotations

import importlib
import importlib.util
import pkgutil
from typing import Any

_REGISTRY: dict[tuple[str, str], type] = {}
_LOADED = False
_CORE_MODULES = {"registry", "options", "result", "base", "status_maps", "errors", "fallback"}


class UnknownSolver(LookupError):
    def __str__(self) -> str:  # LookupError would repr() the message
        return str(self.args[0]) if self.args else ""


def register(stage: str, name: str):
    """Class decorator: ``@register("tsp", "circuit")``. A duplicate registration raises."""

    def deco(cls):
        key = (stage, name)
        if key in _REGISTRY and _REGISTRY[key] is not cls:
            raise ValueError(f"solver {name!r} for stage {stage!r} is already registered "
                             f"by {_REGISTRY[key].__module__}")
        cls.stage = stage
        cls.name = name
        _REGISTRY[key] = cls
        return cls

    return deco


def _load_all() -> None:
    global _LOADED
    if _LOADED:
        return
    _LOADED = True
    import solvers

    for info in pkgutil.iter_modules(solvers.__path__):
        if info.name in _CORE_MODULES or info.name.startswith("_"):
            continue
        mod = importlib.import_module(f"solvers.{info.name}")
        if info.ispkg:  # a folder per stage: import its modules too
            for sub in pkgutil.iter_modules(mod.__path__):
                if not sub.name.startswith("_"):
                    importlib.import_module(f"solvers.{info.name}.{sub.name}")


def stages() -> list[str]:
    _load_all()
    return sorted({s for s, _ in _REGISTRY})


def solver_class(stage: str, name: str) -> type:
    _load_all()
    try:
        return _REGISTRY[(stage, name)]
    except KeyError:
        known = sorted(n for s, n in _REGISTRY if s == stage)
        if not known:
            raise UnknownSolver(f"unknown stage {stage!r}; known stages: {stages()}") from None
        raise UnknownSolver(f"no solver {name!r} for stage {stage!r}; known: {known}") from None


def get_solver(stage: str, name: str, **kwargs: Any):
    """An instance of the solver registered as (stage, name); raises listing the known names."""
    return solver_class(stage, name)(**kwargs)


def is_available(cls_or_stage, name: str | None = None) -> bool:
    """True when every module the solver's backend needs can be imported."""
    cls = solver_class(cls_or_stage, name) if name is not None else cls_or_stage
    return all(importlib.util.find_spec(m) is not None for m in getattr(cls, "requires", ()))


def solvers_for(stage: str, *, available_only: bool = False, exact: bool | None = None,
                problem: Any = None) -> list[str]:
    """Names registered for ``stage``, filtered by availability, kind, or problem type."""
    _load_all()
    out = []
    for (s, n), cls in sorted(_REGISTRY.items()):
        if s != stage:
            continue
        if available_only and not is_available(cls):
            continue
        if exact is not None and bool(cls.exact) != exact:
            continue
        if problem is not None and not cls.accepts(problem):
            continue
        out.append(n)
    return out


def bound_kind(cls) -> str:
    """What the solver's ``Result.bound`` is: "proven" for exact solvers unless they say otherwise,
    the class's ``bound_kind`` for a heuristic that computes one, "" for none."""
    kind = getattr(cls, "bound_kind", "")
    return kind or ("proven" if cls.exact else "")


def describe_all() -> list[dict[str, Any]]:
    """One row per registered solver: stage, name, kind, backend installed, capabilities."""
    _load_all()
    rows = []
    for (s, n), cls in sorted(_REGISTRY.items()):
        rows.append({
            "stage": s,
            "name": n,
            "kind": "exact" if cls.exact else "heuristic",
            "available": is_available(cls),
            "requires": list(getattr(cls, "requires", ())),
            "problems": [p.__name__ for p in getattr(cls, "problems", ())],
            "supports_costs": list(getattr(cls, "supports_costs", ())),
            "backend_options": dict(getattr(cls, "backend_options", {})),
            "work_unit": getattr(cls, "work_unit", ""),
            "bound": bound_kind(cls),
            "same_path_as": list(getattr(cls, "same_path_as", ())),
            "description": (cls.__doc__ or "").strip().splitlines()[0] if cls.__doc__ else "",
        })
    return rows

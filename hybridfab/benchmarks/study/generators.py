"""Instance generators and file loaders for benchmark studies, registered per stage.

A study names its instances either by generator (``generator = "random_points"`` with
``params`` and ``seeds``) or by files (paths or globs). Generators are plain functions
``fn(seed, **params) -> Instance`` (the harness's :class:`~hybridfab.benchmarks.harness.Instance`;
``size`` is the stage's natural count) registered with :func:`generator`; file loaders are
``fn(path, **params) -> Instance`` registered with :func:`file_loader` for a set of suffixes.
The per-stage modules (``gen_tsp``, ``gen_pack``, ...) register themselves when first needed,
so a study is reproducible from its file alone: the same generator, parameters and seed always
give the same instance (randomness only from ``np.random.default_rng(seed)``).
"""

from __future__ import annotations

import importlib
import inspect
from collections.abc import Callable

from hybridfab.config import suggest
from hybridfab.errors import UserError

#: the stage modules holding the generators (imported on first use)
STAGE_MODULES = {"tsp": "gen_tsp", "pack": "gen_pack", "orient": "gen_orient",
                 "flatten": "gen_flatten", "transition": "gen_transition"}

#: a tiny instance per stage, solved once per worker and solver before the first timed row so that
#: backend imports and JIT compilation never count against a row's time limit
WARM_UP = {"tsp": ("random_points", {"n": 6}), "pack": ("random_rectangles", {"n": 3}),
           "orient": ("primitive", {"shape": "box", "random_pose": False}),
           "flatten": ("wave", {"n": 5}), "transition": ("random_transition", {"n_via": 1})}

_GENERATORS: dict[str, dict[str, Callable]] = {}
_LOADERS: dict[str, dict[str, Callable]] = {}
_LOADED = False


def generator(stage: str, name: str):
    """Register ``fn(seed, **params) -> Instance`` as generator ``name`` of ``stage``."""

    def deco(fn):
        _GENERATORS.setdefault(stage, {})[name] = fn
        return fn

    return deco


def file_loader(stage: str, suffixes: tuple[str, ...]):
    """Register ``fn(path, **params) -> Instance`` for files of ``stage`` ending in ``suffixes``."""

    def deco(fn):
        for s in suffixes:
            _LOADERS.setdefault(stage, {})[s.lower()] = fn
        return fn

    return deco


def _load_all() -> None:
    global _LOADED
    if _LOADED:
        return
    _LOADED = True
    for mod in STAGE_MODULES.values():
        importlib.import_module(f"hybridfab.benchmarks.study.{mod}")


def known_stages() -> list[str]:
    return sorted(STAGE_MODULES)


def generators_for(stage: str) -> dict[str, Callable]:
    _load_all()
    return dict(_GENERATORS.get(stage, {}))


def _check_stage(stage: str, where: str) -> None:
    if stage not in STAGE_MODULES:
        raise UserError(f"unknown stage {stage!r} in {where}{suggest(stage, STAGE_MODULES)}")


def check_params(fn: Callable, params: dict, where: str, skip: int = 1) -> None:
    """Unknown parameter names raise a one-line error with a suggestion."""
    sig = inspect.signature(fn)
    names = [p for p in list(sig.parameters)[skip:]]
    for key in params:
        if key not in names:
            raise UserError(f"unknown parameter {key!r} in {where}{suggest(key, names)}")


def get_generator(stage: str, name: str, where: str) -> Callable:
    _check_stage(stage, where)
    gens = generators_for(stage)
    if name not in gens:
        raise UserError(f"unknown generator {name!r} for stage {stage!r} in {where}{suggest(name, gens)}")
    return gens[name]


def get_loader(stage: str, path: str, where: str) -> Callable:
    _check_stage(stage, where)
    _load_all()
    loaders = _LOADERS.get(stage, {})
    lower = path.lower()
    for suffix, fn in loaders.items():
        if lower.endswith(suffix):
            return fn
    raise UserError(f"{where}: cannot read {path!r} for stage {stage!r}; "
                    f"accepted files: {', '.join(sorted(loaders)) or 'none'}")


def describe_generators() -> list[dict]:
    """One row per generator: stage, name, parameters with defaults, first docstring line."""
    _load_all()
    rows = []
    for stage in sorted(_GENERATORS):
        for name, fn in sorted(_GENERATORS[stage].items()):
            params = {p.name: p.default for p in list(inspect.signature(fn).parameters.values())[1:]}
            doc = (fn.__doc__ or "").strip().splitlines()
            rows.append({"stage": stage, "name": name, "params": params, "doc": doc[0] if doc else ""})
    return rows

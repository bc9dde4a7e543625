"""The benchmark study file (TOML): what to run, loaded strictly.

```toml
[study]
name = "smoke"
time_limit_s = 1.0        # the same wall-clock budget for every solver (per row)
budget = "time"           # "time": rows stop on time_limit_s (heuristic rows then depend on the
                          # machine); "work": every solver gets its work limit (SolveOptions.work_limit,
                          # in its own unit, see `hybridfab solvers`) and time_limit_s is only a cap,
                          # so the same study gives the same rows on any machine and executor
threads = 1               # the same thread count for every solver
seeds = [0, 1]            # solver seeds (SolveOptions.seed); one row per seed
repetitions = 1           # rows per (instance, solver, seed): timing repeats

[stages.tsp]              # optional per-stage overrides (still the same for every solver)
time_limit_s = 2.0        # also: threads, seeds

[[instances]]             # an instance set: a generator with seeds, or files / globs
stage = "tsp"
generator = "random_points"
params = { n = 12, distribution = "clustered" }
seeds = [0, 1, 2]         # generator seeds: one instance each
cost = "mypkg.costs:gantry_time"   # optional custom cost, reported by this name

[[instances]]
stage = "tsp"
files = ["package:tsplib/eil51.tsp"]   # relative to the study file; globs allowed;
                                        # package:PATH is data shipped in hybridfab/data

[[solvers]]
stage = "tsp"
name = "two_opt"
label = "two_opt-200"     # optional; distinguishes one solver with several option sets
rel_gap = 0.0
work_limit = 200          # budget = "work": this solver's work limit (default: its default_work)
backend = { neighbours = 8 }
```

Every table is checked against its dataclass (:func:`hybridfab.config.from_dict`): an unknown
key, stage, solver or generator is a one-line :class:`~hybridfab.errors.UserError` with a
suggestion.
"""

from __future__ import annotations

import glob
import hashlib
import importlib
import inspect
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from hybridfab.benchmarks.harness import Instance
from hybridfab.benchmarks.study import generators as gen
from hybridfab.config import from_dict, load_toml, suggest
from hybridfab.errors import UserError

TOP_KEYS = ("study", "stages", "instances", "solvers")
BUDGETS = ("time", "work")


@dataclass(frozen=True)
class StudyHeader:
    name: str = "study"
    description: str = ""
    time_limit_s: float = 10.0
    threads: int = 1
    seeds: tuple[int, ...] = (0,)
    repetitions: int = 1
    budget: str = "time"


@dataclass(frozen=True)
class StageSettings:
    time_limit_s: float | None = None
    threads: int | None = None
    seeds: tuple[int, ...] | None = None


@dataclass(frozen=True)
class InstanceSet:
    stage: str
    generator: str = ""
    files: tuple[str, ...] = ()
    params: dict[str, Any] = field(default_factory=dict)
    seeds: tuple[int, ...] = (0,)
    name: str = ""
    cost: str = ""


@dataclass(frozen=True)
class SolverEntry:
    stage: str
    name: str
    label: str = ""
    rel_gap: float = 0.0
    verbose: bool = False
    backend: dict[str, Any] = field(default_factory=dict)
    work_limit: float | None = None

    @property
    def display(self) -> str:
        return self.label or self.name


@dataclass(frozen=True)
class Study:
    study: StudyHeader = field(default_factory=StudyHeader)
    stages: dict[str, StageSettings] = field(default_factory=dict)
    instances: tuple[InstanceSet, ...] = ()
    solvers: tuple[SolverEntry, ...] = ()
    # filled by load_study: where the file is, and its hash
    path: str = field(default="", compare=False)
    sha256: str = field(default="", compare=False)

    def time_limit_s(self, stage: str) -> float:
        s = self.stages.get(stage)
        return s.time_limit_s if s and s.time_limit_s is not None else self.study.time_limit_s

    def seeds(self, stage: str) -> tuple[int, ...]:
        s = self.stages.get(stage)
        return s.seeds if s and s.seeds else self.study.seeds

    def threads(self, stage: str) -> int:
        s = self.stages.get(stage)
        return s.threads if s and s.threads is not None else self.study.threads

    @property
    def base_dir(self) -> Path:
        return Path(self.path).resolve().parent if self.path else Path.cwd()

    @property
    def used_stages(self) -> list[str]:
        return sorted({i.stage for i in self.instances} | {s.stage for s in self.solvers})


@dataclass(frozen=True)
class InstanceSpec:
    """How to rebuild one instance anywhere (a worker process, a Dask worker): plain data only."""

    stage: str
    name: str
    generator: str = ""
    file: str = ""
    params: tuple = ()          # sorted (key, value) pairs
    seed: int = 0
    cost: str = ""
    base_dir: str = ""
    file_sha256: str = ""

    def identity(self) -> dict:
        """What makes the instance what it is (not where the study file lives)."""
        return {"stage": self.stage, "name": self.name, "generator": self.generator,
                "file": Path(self.file).name if self.file else "", "file_sha256": self.file_sha256,
                "params": [list(p) for p in self.params], "seed": self.seed, "cost": self.cost}


def file_sha256(path: str | Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def resolve_cost(spec: str, base_dir: str | Path, where: str = "cost"):
    """Import the callable named ``"module:function"`` (the study's folder is importable)."""
    if ":" not in spec:
        raise UserError(f"{where}: a custom cost is named 'module:function', got {spec!r}")
    mod_name, _, attr = spec.partition(":")
    base = str(Path(base_dir).resolve())
    if base not in sys.path:
        sys.path.insert(0, base)
    try:
        mod = importlib.import_module(mod_name)
    except ImportError as exc:
        raise UserError(f"{where}: cannot import module {mod_name!r} ({exc})") from None
    fn = getattr(mod, attr, None)
    if fn is None or not callable(fn):
        raise UserError(f"{where}: {mod_name!r} has no callable {attr!r}")
    return fn


def _params_label(params: dict) -> str:
    parts = [f"{k}{v}" for k, v in sorted(params.items()) if isinstance(v, (int, float, str, bool))]
    return "-".join(str(p).replace(" ", "") for p in parts)


PACKAGE_PREFIX = "package:"


def package_data_dir() -> Path:
    """The data folder installed with hybridfab (``hybridfab/data``)."""
    import hybridfab

    return Path(hybridfab.__file__).resolve().parent / "data"


def _expand_files(patterns, base_dir: Path, where: str) -> list[Path]:
    """The files of ``patterns``: absolute, relative to the study file's folder, or
    ``package:PATH`` inside :func:`package_data_dir`; globs allowed."""
    out: list[Path] = []
    for pat in patterns:
        if pat.startswith(PACKAGE_PREFIX):
            root = package_data_dir()
            full = str(root / pat[len(PACKAGE_PREFIX):])
            looked = f"in the data installed with hybridfab, {root}"
        else:
            full = pat if Path(pat).is_absolute() else str(base_dir / pat)
            looked = f"looked for {full}" if Path(pat).is_absolute() else \
                f"looked for {full}, relative to the study file's folder; data shipped with hybridfab " \
                f"is named {PACKAGE_PREFIX}PATH"
        hits = sorted(glob.glob(full, recursive=True))
        if not hits:
            raise UserError(f"{where}: no file matches {pat!r} ({looked})")
        out.extend(Path(h).resolve() for h in hits)
    return out


def instance_specs(study: Study) -> list[InstanceSpec]:
    """Every instance of the study, in file order; names unique per stage."""
    specs: list[InstanceSpec] = []
    base = study.base_dir
    for k, s in enumerate(study.instances):
        where = f"[[instances]] #{k + 1} (stage {s.stage!r})"
        gen._check_stage(s.stage, where)
        if bool(s.generator) == bool(s.files):
            raise UserError(f"{where}: give either generator = \"...\" or files = [...] (exactly one)")
        if s.files and tuple(s.seeds) != (0,):
            raise UserError(f"{where}: seeds apply to generators; a file is one instance (drop seeds)")
        cost_suffix = f"@{s.cost}" if s.cost else ""
        params = tuple(sorted(s.params.items()))
        if s.generator:
            fn = gen.get_generator(s.stage, s.generator, where)
            gen.check_params(fn, s.params, f"{where}.params")
            if s.cost and "cost" not in inspect.signature(fn).parameters:
                raise UserError(f"{where}: generator {s.generator!r} takes no custom cost")
            prefix = s.name or "-".join(x for x in (s.generator, _params_label(s.params)) if x)
            for seed in s.seeds:
                specs.append(InstanceSpec(s.stage, f"{prefix}-s{seed}{cost_suffix}", generator=s.generator,
                                          params=params, seed=int(seed), cost=s.cost, base_dir=str(base)))
        else:
            for p in _expand_files(s.files, base, where):
                fn = gen.get_loader(s.stage, str(p), where)
                gen.check_params(fn, s.params, f"{where}.params")
                if s.cost and "cost" not in inspect.signature(fn).parameters:
                    raise UserError(f"{where}: {p.name} files of stage {s.stage!r} take no custom cost")
                name = (f"{s.name}-" if s.name else "") + p.name.split(".")[0] + cost_suffix
                specs.append(InstanceSpec(s.stage, name, file=str(p), params=params, cost=s.cost,
                                          base_dir=str(base), file_sha256=file_sha256(p)))
    seen: dict[tuple, int] = {}
    for sp in specs:
        key = (sp.stage, sp.name)
        if key in seen:
            raise UserError(f"instance name {sp.name!r} appears twice for stage {sp.stage!r}; "
                            "give the instance sets distinct name = \"...\"")
        seen[key] = 1
    return specs


def build_instance(spec: InstanceSpec) -> Instance:
    """Rebuild the instance from its spec (deterministic: same spec, same problem)."""
    where = f"instance {spec.name!r}"
    kwargs = dict(spec.params)
    if spec.cost:
        kwargs["cost"] = resolve_cost(spec.cost, spec.base_dir, f"{where}: cost")
    if spec.generator:
        inst = gen.get_generator(spec.stage, spec.generator, where)(spec.seed, **kwargs)
    else:
        inst = gen.get_loader(spec.stage, spec.file, where)(spec.file, **kwargs)
    return Instance(spec.name, inst.problem, known_optimum=inst.known_optimum, size=inst.size)


def _check_instances(study: Study) -> None:
    """Build every instance once so that a bad parameter fails before any row runs."""
    from formulations.errors import InvalidProblem, Unsupported

    for spec in instance_specs(study):
        try:
            build_instance(spec)
        except (InvalidProblem, Unsupported, TypeError, ValueError) as exc:
            msg = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            raise UserError(f"instance {spec.name!r} (stage {spec.stage}): {msg}") from None


def _check_solvers(study: Study) -> None:
    from solvers import UnknownSolver, solver_class

    labels: set[tuple[str, str]] = set()
    for k, s in enumerate(study.solvers):
        where = f"[[solvers]] #{k + 1}"
        gen._check_stage(s.stage, where)
        try:
            solver_class(s.stage, s.name)
        except UnknownSolver as exc:
            raise UserError(f"{where}: {exc}") from None
        if (s.stage, s.display) in labels:
            raise UserError(f"{where}: solver {s.display!r} appears twice for stage {s.stage!r}; "
                            "give one a label = \"...\"")
        labels.add((s.stage, s.display))
        if not (0.0 <= s.rel_gap < 1.0):
            raise UserError(f"{where}.rel_gap must be in [0, 1), got {s.rel_gap}")
        if s.work_limit is not None and not s.work_limit > 0:
            raise UserError(f"{where}.work_limit must be > 0 (in the solver's work unit), got {s.work_limit}")


def parse_study(data: dict, path: str = "", sha256: str = "") -> Study:
    where = Path(path).name if path else "study"
    for key in ("path", "sha256"):
        if key in data:
            raise UserError(f"unknown key {key!r} in {where}{suggest(key, TOP_KEYS)}")
    study = from_dict(Study, data, where)
    study = Study(study.study, study.stages, study.instances, study.solvers, path=path, sha256=sha256)
    h = study.study
    if h.time_limit_s <= 0:
        raise UserError(f"{where}: [study].time_limit_s must be > 0, got {h.time_limit_s}")
    if h.budget not in BUDGETS:
        raise UserError(f"{where}: [study].budget must be one of {', '.join(BUDGETS)}, got {h.budget!r}")
    if h.threads < 1 or h.repetitions < 1 or not h.seeds:
        raise UserError(f"{where}: [study] needs threads >= 1, repetitions >= 1 and at least one seed")
    for st, settings in study.stages.items():
        gen._check_stage(st, f"[stages.{st}]")
        if settings.time_limit_s is not None and settings.time_limit_s <= 0:
            raise UserError(f"[stages.{st}].time_limit_s must be > 0")
    if not study.instances:
        raise UserError(f"{where}: no [[instances]] given")
    _check_solvers(study)
    _check_instances(study)
    with_inst = {i.stage for i in study.instances}
    with_solv = {s.stage for s in study.solvers}
    for st in sorted(with_inst ^ with_solv):
        what = "instances but no solvers" if st in with_inst else "solvers but no instances"
        raise UserError(f"{where}: stage {st!r} has {what}")
    return study


def load_study(path: str | Path) -> Study:
    """Read and check a study file (one-line UserError on any mistake)."""
    p = Path(path)
    data = load_toml(p, "study file")
    return parse_study(data, str(p.resolve()), file_sha256(p))

"""Job files (TOML): the parts, the machine, and one table per pipeline stage.

A job is a :class:`Job` dataclass composed of one dataclass per section, so that a later stage
adds its section as one more field (``slicing: SlicingSection = SlicingSection()``) and the
strict loader (:func:`hybridfab.config.from_dict`) accepts it, with "did you mean" suggestions for
unknown keys everywhere. Mesh and machine paths are relative to the job file.

Minimal job::

    machine = "desktop"            # a shipped profile name, or a path to a profile TOML
    [[parts]]
    mesh = "tower101.stl"          # relative to the job file
    copies = 2                     # default 1
    orient = "keep"                # "auto" (default) | "keep" | [rx, ry, rz] in degrees
    scale = 1.0                    # default 1
    [[parts.carve]]                # optional: carved into every copy once printed (hybridfab plan)
    text = "SN {copy:03d}"         # or image = "logo.svg"; the keys of a carve job file
    [layout]
    strategy = "auto"              # "auto" | "layer" | "band" | "sequential"
    solver = ["cpsat", "ga"]       # a name or a fallback chain, for the pack stage
    time_limit_s = 30              # the pack stage's (shared by auto's layouts); [orient] has its own
    spacing_mm = 6                 # least gap between parts on top of what the head requires
"""

from __future__ import annotations

import dataclasses
import difflib
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar, Literal

from hybridfab.config import from_dict, load_toml
from hybridfab.config.carve import CarveSpec
from hybridfab.config.plan import PlanSettings
from hybridfab.config.slicing import SliceSettings
from hybridfab.errors import UserError

Chain = str | tuple[str, ...]

STRATEGIES = ("auto", "layer", "band", "sequential")
PACK_METRICS = ("euclidean", "manhattan", "chebyshev", "time")
ORIENT_OBJECTIVES = ("robust", "support_area", "thesis", "support", "contact", "height")


@dataclass(frozen=True)
class PartSpec:
    """One ``[[parts]]`` entry. ``mesh`` is resolved to an absolute path by :func:`load_job`."""

    mesh: str
    copies: int = 1
    orient: str | tuple[float, float, float] = "auto"   # "auto" | "keep" | (rx, ry, rz) degrees
    scale: float = 1.0
    name: str = ""                 # default: the mesh file's stem
    object: str = ""               # a 3MF plate: the object (or "NAME #K" instance) to take
    #: [[parts.carve]]: carvings cut into every copy once the plate is printed (the carve job's
    #: keys; text placeholders {copy} {part} {date} are filled in per copy)
    carve: tuple[CarveSpec, ...] = ()
    #: per-part slicing settings (SliceSettings keys), from a 3MF's per-object settings
    slicing: tuple = field(default=(), metadata={"config": False})

    def __post_init__(self):
        if self.copies < 1:
            raise ValueError(f"copies must be at least 1, got {self.copies}")
        if not (math.isfinite(self.scale) and self.scale > 0):
            raise ValueError(f"scale must be a positive number, got {self.scale}")
        if isinstance(self.orient, str) and self.orient not in ("auto", "keep"):
            close = difflib.get_close_matches(self.orient, ["auto", "keep"], n=1)
            hint = f"; did you mean {close[0]!r}?" if close else ""
            raise ValueError(f"orient must be \"auto\", \"keep\" or [rx, ry, rz] in degrees, "
                             f"got {self.orient!r}{hint}")
        if isinstance(self.orient, tuple) and not all(math.isfinite(a) for a in self.orient):
            raise ValueError(f"orient angles must be finite, got {list(self.orient)}")

    @property
    def label(self) -> str:
        return self.name or self.object or Path(self.mesh).stem

    @property
    def is_plate(self) -> bool:
        return Path(self.mesh).suffix.lower() == ".3mf"


def _check_chain(chain: Chain, what: str) -> None:
    names = (chain,) if isinstance(chain, str) else chain
    if not names or any(not n for n in names):
        raise ValueError(f"{what} must be a solver name or a non-empty list of names")


def _check_time(t: float) -> None:
    if not (math.isfinite(t) and t > 0):
        raise ValueError(f"time_limit_s must be a positive number of seconds, got {t}")


def _section_chain(solver, stage: str) -> tuple[str, ...]:
    """A section's ``solver`` as a chain; None: the driver's default chain for ``stage``."""
    if solver is None:
        from hybridfab.driver import DEFAULT_CHAINS

        return DEFAULT_CHAINS[stage]
    return (solver,) if isinstance(solver, str) else tuple(solver)


@dataclass(frozen=True)
class HeadRoomSpec:
    """``[[layout.head_room]]``: a part that will be carved where it is printed. The layout keeps
    every neighbour that could reach the subtractive head's bodies out of the region they cover
    while carving the part's surface within ``radius_mm`` of ``at``."""

    part: str                                            # the [[parts]] entry's name (mesh stem)
    at: str | tuple[float, float, float] = "top"         # "top", or a surface point (mesh file frame)
    radius_mm: float = 20.0                              # the carving covers the surface this close
    depth_mm: float = 0.3                                # groove depth (the tool's plunge)

    def __post_init__(self):
        if isinstance(self.at, str) and self.at != "top":
            raise ValueError(f"at must be \"top\" or a point [x, y, z] in mm, got {self.at!r}")
        if isinstance(self.at, tuple) and not all(math.isfinite(c) for c in self.at):
            raise ValueError(f"at must be three finite numbers, got {list(self.at)}")
        if not (math.isfinite(self.radius_mm) and self.radius_mm > 0):
            raise ValueError(f"radius_mm must be a positive number, got {self.radius_mm}")
        if not (math.isfinite(self.depth_mm) and self.depth_mm >= 0):
            raise ValueError(f"depth_mm must be zero or positive, got {self.depth_mm}")


@dataclass(frozen=True)
class LayoutSection:
    """``[layout]``: strategy, and the pack stage's solver chain, time limit and cost."""

    STAGE: ClassVar[str] = "pack"

    strategy: Literal["auto", "layer", "band", "sequential"] = "auto"
    solver: Chain | None = None    # None: the driver's default chain (hybridfab.driver.DEFAULT_CHAINS)
    time_limit_s: float = 30.0
    spacing_mm: float = 6.0        # least gap between parts on top of what the head requires
    margin_mm: float = 3.0         # least distance from a part's collision region to the bed edge
    metric: Literal["euclidean", "manhattan", "chebyshev", "time"] = "chebyshev"
    grid_mm: float = 1.0           # resolution of exact (CP-SAT) models
    z_clearance_mm: float = 1.0    # vertical safety under a head box (band height, sequential)
    keep_placement: bool = False   # keep the parts where their files put them (no orient, no packing)
    layer_height_mm: float = 0.2   # for the strategy time estimate only
    seed: int = 0
    #: parts carved in place: room for the subtractive head around them ([[layout.head_room]])
    head_room: tuple[HeadRoomSpec, ...] = ()

    def __post_init__(self):
        if self.solver is not None:
            _check_chain(self.solver, "solver")
        _check_time(self.time_limit_s)
        for name in ("spacing_mm", "margin_mm", "z_clearance_mm"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"{name} must be a number >= 0, got {v}")
        for name in ("grid_mm", "layer_height_mm"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be a positive number, got {v}")

    @property
    def chain(self) -> tuple[str, ...]:
        return _section_chain(self.solver, self.STAGE)


@dataclass(frozen=True)
class OrientSection:
    """``[orient]``: the orient stage's solver chain, time limit and objective."""

    STAGE: ClassVar[str] = "orient"

    solver: Chain | None = None    # None: the driver's default chain
    time_limit_s: float = 5.0
    objective: Literal["robust", "support_area", "thesis", "support", "contact", "height"] = "robust"
    critical_angle_deg: float = 45.0   # overhangs flatter than this (from horizontal) need support
    margin_deg: float = 10.0           # robust objective: safety margin on the critical angle
    min_contact_mm2: float | None = None  # robust objective: least bed contact (default: automatic)
    seed: int = 0

    def __post_init__(self):
        if self.solver is not None:
            _check_chain(self.solver, "solver")
        _check_time(self.time_limit_s)
        if not (0 < self.critical_angle_deg < 90):
            raise ValueError(f"critical_angle_deg must be in (0, 90), got {self.critical_angle_deg}")
        if not (0 <= self.margin_deg < 90 - self.critical_angle_deg + 1e-9):
            raise ValueError(f"margin_deg must be in [0, {90 - self.critical_angle_deg:g}], "
                             f"got {self.margin_deg}")
        if self.min_contact_mm2 is not None and self.min_contact_mm2 < 0:
            raise ValueError(f"min_contact_mm2 must be >= 0, got {self.min_contact_mm2}")

    @property
    def chain(self) -> tuple[str, ...]:
        return _section_chain(self.solver, self.STAGE)


@dataclass(frozen=True)
class Job:
    """A whole job file. Add a section as one field with a default."""

    parts: tuple[PartSpec, ...]
    machine: str = "desktop"
    layout: LayoutSection = LayoutSection()
    orient: OrientSection = OrientSection()
    slicing: SliceSettings = SliceSettings()
    plan: PlanSettings = PlanSettings()
    solvers: dict[str, Any] = field(default_factory=dict)   # [solvers]: see hybridfab.driver
    path: str = field(default="", compare=False, metadata={"config": False})
    # the parsed [solvers] table (hybridfab.driver.StagePlan per key), filled by job_from_dict
    solver_plans: dict = field(default_factory=dict, init=False, compare=False, repr=False)

    @property
    def base_dir(self) -> Path:
        return Path(self.path).parent if self.path else Path.cwd()

    def load_machine(self):
        from hybridfab.machine import load_machine

        return load_machine(self.machine)

    def replace(self, **changes) -> Job:
        new = dataclasses.replace(self, **changes)
        if "solvers" in changes:
            from hybridfab.driver import parse_solvers

            plans = parse_solvers(new.solvers, "solvers", self.base_dir)
        else:
            plans = self.solver_plans
        object.__setattr__(new, "solver_plans", plans)
        return new


def _resolve(base: Path, value: str) -> Path:
    p = Path(value).expanduser()
    return p if p.is_absolute() else (base / p)


def _looks_like_path(machine: str) -> bool:
    return machine.endswith(".toml") or "/" in machine or "\\" in machine


def job_from_dict(data: dict, path: str | Path | None = None) -> Job:
    """Build a :class:`Job` from a TOML table; paths are resolved against ``path``'s folder."""
    where = Path(path).name if path else "job"
    if "path" in data:
        raise UserError(f"unknown key 'path' in {where}; valid keys: "
                        f"{', '.join(f.name for f in dataclasses.fields(Job) if f.name != 'path')}")
    if "parts" not in data:
        raise UserError(f"{where}: no [[parts]]; add at least one [[parts]] table with a mesh")
    if not isinstance(data["parts"], list) or not data["parts"]:
        raise UserError(f"{where}: 'parts' must be a non-empty list of [[parts]] tables")
    _refuse_plan_keys(data["parts"], where)
    job = from_dict(Job, data, where)
    base = Path(path).resolve().parent if path else Path.cwd()
    parts = []
    for i, part in enumerate(job.parts):
        mesh = _resolve(base, part.mesh)
        if not mesh.is_file():
            raise UserError(f"{where}: parts[{i}].mesh {part.mesh!r} not found "
                            f"(looked for {mesh}; paths are relative to the job file)")
        part = dataclasses.replace(part, mesh=str(mesh), carve=_resolve_carvings(base, part.carve, f"{where}: parts[{i}]"))
        parts.extend(expand_plate(part, f"{where}: parts[{i}]") if part.is_plate else [part])
    machine = job.machine
    if _looks_like_path(machine):
        mp = _resolve(base, machine)
        if not mp.is_file():
            raise UserError(f"{where}: machine profile {machine!r} not found (looked for {mp})")
        machine = str(mp)
    _check_solver_names(job, where)
    from hybridfab.driver import parse_solvers

    slicing = job.slicing
    if slicing.prusaslicer_config:
        cfg = _resolve(base, slicing.prusaslicer_config)
        if not cfg.is_file():
            raise UserError(f"{where}: slicing.prusaslicer_config {slicing.prusaslicer_config!r} not found "
                            f"(looked for {cfg}; export it from PrusaSlicer with File > Export > Export Config)")
        slicing = dataclasses.replace(slicing, prusaslicer_config=str(cfg))
    job = dataclasses.replace(job, parts=tuple(parts), machine=machine, slicing=slicing,
                              path=str(Path(path).resolve()) if path else "")
    object.__setattr__(job, "solver_plans", parse_solvers(job.solvers, "solvers", base))
    return job


def _refuse_plan_keys(parts: list, where: str) -> None:
    """A carving's mesh, pose, scale and machine are the placed part's: say so, rather than
    "unknown key"."""
    from hybridfab.config.carve import PLAN_SUPPLIED

    for i, part in enumerate(parts):
        carvings = part.get("carve") if isinstance(part, dict) else None
        if not isinstance(carvings, list):
            continue
        for k, c in enumerate(carvings):
            bad = [key for key in PLAN_SUPPLIED if isinstance(c, dict) and key in c]
            if bad:
                raise UserError(f"{where}: parts[{i}].carve[{k}].{bad[0]}: a carving in the print job cuts "
                                f"the placed part (its mesh, pose and scale, the job's machine); remove {bad[0]}")


def _resolve_carvings(base: Path, carvings, where: str) -> tuple:
    """The carvings' image files resolved against the job file's folder (and present)."""
    out = []
    for k, c in enumerate(carvings):
        if c.image:
            img = _resolve(base, c.image)
            if not img.is_file():
                raise UserError(f"{where}.carve[{k}].image {c.image!r} not found (looked for {img}; paths are "
                                f"relative to the job file)")
            c = dataclasses.replace(c, image=str(img))
        out.append(c)
    return tuple(out)


def expand_plate(part: PartSpec, where: str) -> list[PartSpec]:
    """A ``[[parts]]`` entry naming a 3MF: one part per build item of the plate (or of its
    ``object``), each with the object's per-object slicing settings."""
    from hybridfab.threemf import read_plate, select

    objects = read_plate(part.mesh)
    if part.object:
        objects = select(objects, part.object, where)
    if part.name and len(objects) > 1:
        raise UserError(f"{where}: name = {part.name!r} for {len(objects)} objects of {Path(part.mesh).name}; "
                        "give one [[parts]] entry per object (object = \"NAME\") to name them")
    return [dataclasses.replace(part, object=o.name, name=part.name or o.name,
                                slicing=tuple(sorted(o.settings.items()))) for o in objects]


def plate_job(path: str | Path, machine: str = "desktop", *, keep_placement: bool = False) -> Job:
    """A job printing every object of a 3MF plate (``hybridfab plan PLATE.3mf``)."""
    p = Path(path)
    data = {"machine": machine, "parts": [{"mesh": str(p.resolve()), "orient": "keep" if keep_placement else "auto"}],
            "layout": {"keep_placement": keep_placement}}
    job = job_from_dict(data, None)
    return dataclasses.replace(job, path=str(p.resolve()))


def _check_solver_names(job: Job, where: str) -> None:
    """Every solver a job names must be registered, even one a small job never runs (a single
    part skips packing): a misspelt name is an error at load time, not silently ignored."""
    from solvers import UnknownSolver, solver_class

    tsp = (job.plan.tsp_solver,) if job.plan.tsp_solver else ()
    transition = (job.plan.transition_solver,) if job.plan.transition_solver else ()
    for stage, names, key in (("pack", job.layout.chain, "layout.solver"),
                              ("orient", job.orient.chain, "orient.solver"),
                              ("tsp", tsp, "plan.tsp_solver"),
                              ("transition", transition, "plan.transition_solver")):
        for name in names:
            try:
                solver_class(stage, name)
            except UnknownSolver as exc:
                raise UserError(f"{where}: {key}: {exc}") from None


def load_job(path: str | Path) -> Job:
    """Read and validate a job file."""
    data = load_toml(path, "job file")
    return job_from_dict(data, path)

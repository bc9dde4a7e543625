"""The carve job file (TOML): the keys of :class:`CarveJob`, its ``[part]`` table, and :func:`load_job`
(paths relative to the file)."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from hybridfab.config import from_dict, load_toml
from hybridfab.errors import UserError


@dataclass(frozen=True)
class PartRef:
    """``[part]``: a placed part of the print job, whose pose (and mesh, scale) carving uses."""

    layout: str                                  # layout.json or plan.json (hybridfab layout / plan)
    name: str = ""                               # the part's name; "": the file's only part
    copy: int | None = None                      # 1, 2...; None: the part's only copy


@dataclass(frozen=True)
class CarveJob:
    """A carving job (the keys of a carve TOML file)."""

    mesh: str = ""                               # part mesh (STL/OBJ/3MF), in the part's frame;
                                                 # default with [part]: the layout's mesh
    image: str = ""                              # logo: PNG/JPG (raster) or SVG (or text, exactly one)
    width_mm: float = 30.0                       # width of the carved image (inked bounding box)
    text: str = ""                               # text to carve; placeholders {copy} {part} {date}
    height_mm: float = 5.0                       # the text's cap height
    font: Literal["single", "outline"] = "single"  # single-stroke Hershey, or DejaVu Sans outlines
    machine: str = "hybrid-gantry"               # shipped profile name or a profile TOML path
    at: tuple[float, float, float] | None = None  # surface point under the logo's centre (part frame)
    angle_deg: float = 0.0                       # in-plane rotation, CCW seen from outside, from +X
    depth_mm: float = 0.3                        # groove depth along the tool axis
    spacing_mm: float = 0.5                      # path point spacing (before splitting at edges)
    projection: Literal["flatten", "orthogonal"] = "flatten"
    surface: Literal["as-printed", "mesh"] | None = None   # the surface the depth is measured from:
                                                 # the printed layers (as-printed) or the mesh;
                                                 # None: as-printed for a part of a plan, else mesh
    flatten_solver: str | tuple[str, ...] | None = None   # default: the driver's flatten chain
    paths: Literal["contours", "edges", "centerline"] = "contours"
    threshold: float | None = None               # gray level 1..255 below which a pixel is ink; None: Otsu
    invert: bool = False                         # light ink on a dark background
    simplify_mm: float = 0.05                    # Douglas-Peucker tolerance
    order_solver: str | None = None              # TSP solver for the polyline order (None: the driver's)
    feed_mode: Literal["inverse_time", "units_per_minute"] = "inverse_time"
    patch_radius_mm: float | None = None         # None: the logo's half diagonal + 4 mm (widened if
                                                 # the logo does not fit); 0: the whole reachable part
    pose: tuple[tuple[float, float, float, float], ...] | None = None  # 4x4 part pose on the bed
    part: PartRef | None = None                  # pose, mesh and scale from the print layout
    mesh_scale: float = 1.0
    pole_deg: float = 2.0                        # tool axes this close to vertical: theta_z held/ramped
    ramp_deg: float = 5.0                        # theta_z ramps stay within this cone
    max_c_rate_deg_mm: float = 5.0               # theta_z rate limit inside the cone, deg per mm
    time_limit_s: float = 30.0                   # per solver call (flatten, tsp)
    seed: int = 0
    solvers: dict[str, Any] = field(default_factory=dict)   # [solvers]: flatten, order (hybridfab.driver)

    def __post_init__(self):
        if not self.image and not self.text:
            raise UserError("nothing to carve: give image = \"logo.png\" (PNG/JPG or SVG) or text = \"SN {copy:03d}\" "
                            "(or --image / --text)")
        if self.image and self.text:
            raise UserError("give either image or text, not both (one carving per job)")
        if not self.mesh and self.part is None:
            raise UserError("no part: give mesh = \"part.stl\" (or --mesh), or a placed part of a "
                            "layout ([part] layout/name, or --layout FILE --part NAME)")
        for name in ("width_mm", "height_mm", "spacing_mm", "mesh_scale", "time_limit_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise UserError(f"{name} must be a positive number, got {v}")
        if not (math.isfinite(self.depth_mm) and self.depth_mm >= 0):
            raise UserError(f"depth_mm must be zero or positive, got {self.depth_mm}")
        for name in ("angle_deg", "pole_deg", "ramp_deg", "max_c_rate_deg_mm"):
            if not math.isfinite(getattr(self, name)):
                raise UserError(f"{name} must be a finite number, got {getattr(self, name)}")
        if self.at is not None and not all(math.isfinite(c) for c in self.at):
            raise UserError(f"at must be three finite numbers x, y, z in mm, got {list(self.at)}")
        if self.pose is not None and (len(self.pose) != 4 or any(len(r) != 4 for r in self.pose)):
            raise UserError("pose must be a 4x4 matrix (4 rows of 4 numbers)")
        if self.pose is not None and not all(math.isfinite(c) for r in self.pose for c in r):
            raise UserError("pose must hold finite numbers only")


def load_job(path: str | Path, overrides: dict | None = None) -> CarveJob:
    """A carve TOML file (relative paths resolved against its folder), with ``overrides``."""
    p = Path(path)
    data = load_toml(p, "carve job")
    for key in ("mesh", "image"):
        if isinstance(data.get(key), str) and not Path(data[key]).is_absolute():
            data[key] = str((p.parent / data[key]).resolve())
    m = data.get("machine")
    if isinstance(m, str) and m.endswith(".toml") and not Path(m).is_absolute():
        data["machine"] = str((p.parent / m).resolve())
    part = data.get("part")
    if isinstance(part, dict) and isinstance(part.get("layout"), str) and not Path(part["layout"]).is_absolute():
        data["part"] = {**part, "layout": str((p.parent / part["layout"]).resolve())}
    over = {k: v for k, v in (overrides or {}).items() if v is not None}
    if isinstance(over.get("part"), dict) and isinstance(data.get("part"), dict):
        over["part"] = {**data["part"], **over["part"]}   # --part alone keeps the file's layout
    data.update(over)
    job = from_dict(CarveJob, data, f"carve job {p.name}")
    carve_driver(job)              # a bad [solvers] entry fails at load time
    return job


def carve_driver(job: CarveJob):
    """The carve job's solver plan: ``[solvers]`` (flatten, order) over ``flatten_solver`` /
    ``order_solver`` over the driver's defaults; time limits from ``time_limit_s``."""
    from hybridfab.driver import CARVE_KEYS, DEFAULT_CHAINS, Driver, StagePlan, parse_solvers

    plans = parse_solvers(job.solvers, "solvers", keys=CARVE_KEYS)
    legacy = {"flatten": (job.flatten_solver, job.time_limit_s, "flatten_solver"),
              "order": (job.order_solver, min(job.time_limit_s, 5.0), "order_solver")}
    for key, (chain, t, src) in legacy.items():
        p = plans.get(key)
        if p is not None and p.source == "[solvers]":
            continue
        names = DEFAULT_CHAINS[key] if not chain else ((chain,) if isinstance(chain, str) else tuple(chain))
        plans[key] = StagePlan(key, names, t, seed=job.seed, backend={} if p is None else p.backend,
                               source=src if chain else "default")
    return Driver(plans)


# -- carvings in the print job ([[parts.carve]]) ------------------------------------------------

#: CarveJob keys the print plan supplies for a carving (the placed part's mesh, pose and scale,
#: the job's machine): not allowed in a ``[[parts.carve]]`` table
PLAN_SUPPLIED = ("mesh", "machine", "part", "pose", "mesh_scale")


def _carve_spec_fields():
    out = []
    for f in dataclasses.fields(CarveJob):
        if f.name in PLAN_SUPPLIED:
            continue
        if f.name == "at":
            out.append(("at", "str | tuple[float, float, float] | None", dataclasses.field(default="top")))
        elif f.default_factory is not dataclasses.MISSING:
            out.append((f.name, f.type, dataclasses.field(default_factory=f.default_factory)))
        else:
            out.append((f.name, f.type, dataclasses.field(default=f.default)))
    return out


def _carve_spec_post_init(self):
    if isinstance(self.at, str) and self.at != "top":
        raise UserError(f"at must be \"top\" or [x, y, z] on the part (its mesh frame), got {self.at!r}")
    # every check of the carve job file, on the keys given here (the mesh is the placed part's)
    job = self.carve_job(mesh="(the placed part)", machine="hybrid-gantry")
    if job.text:
        check_text(job.text)
    carve_driver(job)


TEXT_PLACEHOLDERS = ("copy", "part", "date")


def check_text(template: str) -> None:
    """A carving's text fills in {copy}, {part} and {date} per copy (the carve pipeline's
    ``expand_text``, which calls this first): a bad placeholder fails when the job is read, not at
    the carving."""
    import difflib
    import string

    names = TEXT_PLACEHOLDERS
    try:
        fields = [f for _, f, _, _ in string.Formatter().parse(template) if f is not None]
    except ValueError as exc:
        raise UserError(f"text {template!r}: {exc}; write a literal brace as {{{{ or }}}}") from None
    for name in fields:
        if name not in names:
            close = difflib.get_close_matches(name, names, n=1)
            hint = f"did you mean {{{close[0]}}}? " if close else ""
            raise UserError(f"text {template!r}: unknown placeholder {{{name}}}; {hint}use {{copy}}, {{part}}, {{date}}")
    try:
        template.format(copy=1, part="part", date="2026-01-01")
    except (ValueError, TypeError, IndexError, KeyError) as exc:
        raise UserError(f"text {template!r}: {exc}") from None


def _carve_job(self, *, mesh: str = "", machine: str = "hybrid-gantry", part: PartRef | None = None) -> CarveJob:
    """The :class:`CarveJob` of this carving on a placed part (``part``: its layout entry)."""
    kw = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
    kw["at"] = None if kw["at"] == "top" else kw["at"]
    return CarveJob(mesh=mesh, machine=machine, part=part, **kw)


CarveSpec = dataclasses.make_dataclass(
    "CarveSpec", _carve_spec_fields(), frozen=True,
    namespace={"__module__": __name__, "__post_init__": _carve_spec_post_init, "carve_job": _carve_job,
               "__doc__": "One ``[[parts.carve]]`` table of the print job: every :class:`CarveJob` key "
                          "except those the plan supplies (:data:`PLAN_SUPPLIED`); ``at`` is \"top\" "
                          "(the default) or a point [x, y, z] on the part, in its mesh frame."})

"""Plate layout (thesis steps I-IV): meshes -> orientation -> footprint -> collision regions ->
strategy -> packing. ``plan_layout(job)`` returns a :class:`Layout`; the ``layout`` command and
the print-plan stage both call it.

Frames: the bed frame of :mod:`hybridfab.machine` (origin at the front-left corner, X right,
Y back, Z up). Each placed copy carries the 4 x 4 transform taking its source mesh's file
coordinates (before ``scale``) to the bed frame.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from formulations.pack import PackProblem, TourCost, TransitionTime
from formulations.pack.sequential import ClearanceBox, SequentialPackProblem
from hybridfab.additive.collision import collision_rect
from hybridfab.additive.footprint import Footprint, convex_hull_2d, footprint, min_area_rect
from hybridfab.additive.orient import orient_part, orient_problem
from hybridfab.additive.strategy import StrategyChoice, choose_strategy
from hybridfab.config.job import HeadRoomSpec, Job
from hybridfab.errors import UserError
from hybridfab.machine import Machine
from hybridfab.mesh import load_mesh
from solvers import Result, SolveOptions


@dataclass
class PreparedPart:
    """One ``[[parts]]`` entry after loading, orientation and footprint (shared by its copies)."""

    label: str
    path: str
    mesh: object                   # trimesh, scaled, in file orientation
    scale: float
    rotation: np.ndarray           # (3, 3): orientation then yaw
    z_min_mm: float                # lowest point after rotation
    height_mm: float
    fp: Footprint                  # in the rotated frame
    warnings: list[str] = field(default_factory=list)
    #: XY region (shapely, rotated frame) kept free of taller neighbours for the subtractive head
    keepout: object = None


@dataclass
class PlacedPart:
    name: str
    mesh: str
    copy: int
    spec: int                      # index of the [[parts]] entry
    transform: np.ndarray          # (4, 4) source (file) coordinates -> bed frame
    footprint: np.ndarray          # (k, 2) outline in the bed frame
    min_rect: tuple[float, float, float, float]
    collision_rect: tuple[float, float, float, float]
    height_mm: float
    #: the bounds of the region kept free for the subtractive head (bed frame), None: not carved
    head_room: tuple[float, float, float, float] | None = None

    def to_dict(self) -> dict:
        def box(r):
            return dict(zip(("xmin", "ymin", "xmax", "ymax"), (float(v) for v in r)))

        d = {"name": self.name, "mesh": self.mesh, "copy": self.copy,
             "transform": np.round(self.transform, 12).tolist(),
             "footprint": np.round(self.footprint, 6).tolist(),
             "min_rect": box(self.min_rect), "collision_rect": box(self.collision_rect),
             "height_mm": self.height_mm}
        if self.head_room is not None:
            d["head_room"] = box(self.head_room)
        return d


@dataclass
class Layout:
    machine: Machine
    strategy: StrategyChoice
    parts: list[PlacedPart]
    prepared: list[PreparedPart]
    results: list[Result]
    result_parts: list[str]        # the part each Result concerns ("" for the pack stage)
    tour: list[int]                # visiting order of the parts (indices into ``parts``)
    pack_problem: PackProblem | None = None
    pack_result: Result | None = None
    warnings: list[str] = field(default_factory=list)
    driver: object = None          # the run's hybridfab.driver.Driver (its run log has every call)

    def to_dict(self) -> dict:
        res = []
        for r, part in zip(self.results, self.result_parts):
            d = r.to_dict()
            if part:
                d["part"] = part
            res.append(d)
        return {"bed": {"x_mm": self.machine.bed.x_mm, "y_mm": self.machine.bed.y_mm,
                        "z_mm": self.machine.bed.z_mm},
                "machine": self.machine.name,
                "strategy": self.strategy.to_dict(),
                "parts": [p.to_dict() for p in self.parts],
                "tour": list(self.tour),
                "tour_cost": None if self.pack_result is None else self.pack_result.objective,
                "results": res,
                "run_log": self.driver.to_dict() if self.driver is not None else None,
                "warnings": self.warnings}

    def placed_meshes(self) -> list[tuple[str, object]]:
        """(name, trimesh in the bed frame) per placed copy."""
        out = []
        for p in self.parts:
            prep = self.prepared[p.spec]
            m = prep.mesh.copy()
            s = np.eye(4)
            s[:3, :3] /= prep.scale          # the loaded mesh is already scaled
            m.apply_transform(p.transform @ s)
            out.append((f"{p.name}-{p.copy}", m))
        return out


def _rotz(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])


def _fits(size, usable) -> bool:
    return bool(size[0] <= usable[0] + 1e-9 and size[1] <= usable[1] + 1e-9)


def _fits_somehow(mesh, usable, z_max) -> bool:
    """Whether any candidate orientation (flat faces, axes, sphere samples) fits the bed."""
    from formulations.orient import fibonacci_sphere, rotation_to_up
    from formulations.orient.problem import OrientProblem

    p = OrientProblem(np.asarray(mesh.vertices), np.asarray(mesh.faces), min_contact_mm2=0.0)
    dirs = np.vstack([p.candidate_directions(), np.eye(3), -np.eye(3), fibonacci_sphere(200)])
    for u in dirs:
        v = p.hull_points @ rotation_to_up(u).T
        if np.ptp(v[:, 2]) > z_max + 1e-9:
            continue
        r = min_area_rect(v[:, :2])
        size = sorted([r.width_mm, r.height_mm])
        if size[0] <= min(usable) + 1e-9 and size[1] <= max(usable) + 1e-9:
            return True
    return False


def load_part_mesh(spec):
    """The part's mesh: the file, or for a 3MF plate the object ``spec.object`` in the plate's
    coordinates (its build transform applied)."""
    if not spec.is_plate or not spec.object:
        return load_mesh(spec.mesh, scale=spec.scale, solid=True)
    from hybridfab.mesh import validate
    from hybridfab.threemf import read_plate, select

    objects = select(read_plate(spec.mesh), spec.object, Path(spec.mesh).name)
    if len(objects) > 1:
        raise UserError(f"{Path(spec.mesh).name}: object {spec.object!r} has {len(objects)} instances; "
                        f"name one: {', '.join(o.name for o in objects)}")
    return validate(objects[0].mesh, Path(f"{spec.mesh}:{spec.object}"), scale=spec.scale, solid=True)


def _kept_part(spec, lm, machine: Machine, job: Job) -> PreparedPart:
    """A part left where its file puts it: no rotation, its own XY on the bed, dropped to Z 0."""
    v = np.asarray(lm.mesh.vertices)
    z_min = float(v[:, 2].min())
    height = float(v[:, 2].max() - z_min)
    fp = Footprint(outline=convex_hull_2d(v[:, :2]), rect_min=v[:, :2].min(0), rect_max=v[:, :2].max(0),
                   yaw_rad=0.0)
    bed = machine.bed
    if np.any(fp.rect_min < -1e-6) or fp.rect_max[0] > bed.x_mm + 1e-6 or fp.rect_max[1] > bed.y_mm + 1e-6 \
            or height > bed.z_mm + 1e-9:
        raise UserError(f"part {spec.label!r} kept in place spans X {fp.rect_min[0]:.1f}..{fp.rect_max[0]:.1f}, "
                        f"Y {fp.rect_min[1]:.1f}..{fp.rect_max[1]:.1f}, height {height:.1f} mm: off the "
                        f"{bed.x_mm:g} x {bed.y_mm:g} x {bed.z_mm:g} mm bed of machine {machine.name!r}; "
                        "lay the parts out afresh (without keep_placement) or move it")
    if spec.copies != 1:
        raise UserError(f"part {spec.label!r}: copies = {spec.copies} cannot keep one placement; "
                        "place the copies in the file, or lay them out afresh")
    return PreparedPart(label=spec.label, path=spec.mesh, mesh=lm.mesh, scale=spec.scale, rotation=np.eye(3),
                        z_min_mm=z_min, height_mm=height, fp=fp, warnings=list(lm.warnings))


def prepare_part(spec, job: Job, machine: Machine, driver) -> PreparedPart:
    lm = load_part_mesh(spec)
    if job.layout.keep_placement:
        return _kept_part(spec, lm, machine, job)
    R, _ = orient_part(lm.mesh, spec.orient, job.orient, spec.label, driver=driver)
    v = np.asarray(lm.mesh.vertices) @ R.T
    fp = footprint(v)
    rot = _rotz(fp.yaw_rad) @ R
    m = job.layout.margin_mm
    usable = np.array([machine.bed.x_mm - 2 * m, machine.bed.y_mm - 2 * m])
    if not _fits(fp.size, usable) and _fits(fp.size[::-1], usable):
        rot = _rotz(np.pi / 2) @ rot       # a quarter turn lets it fit
        fp = footprint(np.asarray(lm.mesh.vertices) @ rot.T)
        rot = _rotz(fp.yaw_rad) @ rot
    vb = np.asarray(lm.mesh.vertices) @ rot.T
    z_min = float(vb[:, 2].min())
    height = float(vb[:, 2].max() - z_min)
    fp = Footprint(outline=convex_hull_2d(vb[:, :2]), rect_min=vb[:, :2].min(0),
                   rect_max=vb[:, :2].max(0), yaw_rad=0.0)
    if not _fits(fp.size, usable) or height > machine.bed.z_mm + 1e-9:
        bed = f"{machine.bed.x_mm:g} x {machine.bed.y_mm:g} x {machine.bed.z_mm:g} mm bed"
        what = (f"part {spec.label!r} ({fp.size[0]:.1f} x {fp.size[1]:.1f} x {height:.1f} mm as "
                f"oriented) does not fit the {bed} of machine {machine.name!r} (margin {m:g} mm)")
        if _fits_somehow(lm.mesh, usable, machine.bed.z_mm):
            raise UserError(f"{what}; another orientation fits: set orient = \"auto\" or other angles")
        raise UserError(f"{what}, in any orientation: scale it down or use a bigger machine")
    fp = _with_support(fp, vb, lm.mesh.faces, job)
    return PreparedPart(label=spec.label, path=spec.mesh, mesh=lm.mesh, scale=spec.scale, rotation=rot,
                        z_min_mm=z_min, height_mm=height, fp=fp, warnings=list(lm.warnings))


def _with_support(fp: Footprint, vb: np.ndarray, faces, job: Job) -> Footprint:
    """The footprint grown to hold the part's support material (whole grid cells and the base
    flange may reach past the part's outline: :func:`support_reach_points`), which belongs to
    the part and so to its footprint and collision region."""
    from hybridfab.additive.slicing.support import support_reach_points

    pts = support_reach_points(vb, faces, job.slicing)
    if not len(pts):
        return fp
    allp = np.vstack([vb[:, :2], pts])
    return Footprint(outline=convex_hull_2d(allp), rect_min=allp.min(0), rect_max=allp.max(0), yaw_rad=0.0)


@dataclass(frozen=True)
class CarvePoses:
    """Where the subtractive head will stand to carve a part: tool tips (n, 3) on the surface
    and unit tool axes (n, 3) (tip -> spindle), in the part's mesh file coordinates (the frame
    a placed part's ``transform`` starts from), and the groove depth."""

    tips: np.ndarray
    axes: np.ndarray
    depth_mm: float = 0.0


def _top_point(v: np.ndarray, mesh) -> np.ndarray:
    """The highest surface point on the vertical line through the bounding box's centre (the
    highest vertex when the line misses), in the rotated vertices ``v``."""
    import trimesh

    m = trimesh.Trimesh(v, np.asarray(mesh.faces), process=False)
    c = (v.min(axis=0) + v.max(axis=0)) / 2
    loc, _, _ = m.ray.intersects_location([[c[0], c[1], v[:, 2].max() + 10.0]], [[0.0, 0.0, -1.0]])
    return loc[np.argmax(loc[:, 2])] if len(loc) else v[np.argmax(v[:, 2])]


def head_room_poses(spec, prep: PreparedPart, machine: Machine, spacing_mm: float = 1.0) -> CarvePoses:
    """The poses a ``[[layout.head_room]]`` entry stands for: the part's reachable surface within
    ``radius_mm`` of ``at`` (the tool tilted at most the profile's tilt range from vertical),
    sampled about ``spacing_mm`` apart, each with its face's outward normal as the tool axis.
    Every point the carving can use is among them (a superset: the keep-out is conservative)."""
    import trimesh

    rot = prep.rotation
    vf = np.asarray(prep.mesh.vertices, float)          # scaled, file orientation
    v = vf @ rot.T
    if isinstance(spec.at, str):
        at = _top_point(v, prep.mesh)
    else:
        at = (np.asarray(spec.at, float) * prep.scale) @ rot.T
    m = trimesh.Trimesh(v, np.asarray(prep.mesh.faces), process=False)
    tilt = math.radians(machine.subtractive.tilt_max_deg) if machine.subtractive else math.pi / 2
    # the faces' nearest points to at, not their corners: a long face (a cylinder's side) passes
    # under at with its corners far away
    closest = trimesh.triangles.closest_point(m.triangles, np.tile(at, (len(m.faces), 1)))
    near = np.linalg.norm(closest - at, axis=1) <= spec.radius_mm
    ok = near & (m.face_normals[:, 2] >= math.cos(tilt) - 1e-9)
    if not ok.any():
        raise UserError(f"layout.head_room: no surface of part {prep.label!r} the head can reach lies within "
                        f"{spec.radius_mm:g} mm of {np.round(at, 2).tolist()}; give a point on the part "
                        "(at, mesh file coordinates) or a larger radius_mm")
    sub = m.submesh([np.flatnonzero(ok)], append=True)
    count = int(min(max(sub.area / spacing_mm ** 2, 50), 20000))
    pts, face = trimesh.sample.sample_surface_even(sub, count, seed=0) if count else ([], [])
    pts = np.r_[np.asarray(pts, float).reshape(-1, 3), sub.vertices, closest[ok]]
    normals = np.r_[sub.face_normals[np.asarray(face, np.int64)], sub.vertex_normals, m.face_normals[ok]]
    keep = np.linalg.norm(pts - at, axis=1) <= spec.radius_mm + 1e-9    # the faces' parts within reach
    pts, normals = pts[keep], normals[keep]
    back = rot / prep.scale                              # rotated -> file: p = R^T q / s
    return CarvePoses(pts @ back, normals @ rot, spec.depth_mm)


def part_keepout(prep: PreparedPart, poses, machine: Machine, below_z_mm: float, margin_mm: float | None = None):
    """The XY region (shapely, the prepared part's rotated frame, as its footprint) that the
    head's bodies cover below ``below_z_mm`` above the bed while carving at ``poses`` (a
    :class:`CarvePoses` or a list of them), for :func:`hybridfab.gcode.head_room.head_keepout`."""
    import shapely

    from hybridfab.gcode.head_room import KEEPOUT_MARGIN_MM, head_keepout

    regions = []
    for cp in ([poses] if isinstance(poses, CarvePoses) else poses):
        tips = (np.atleast_2d(np.asarray(cp.tips, float)) * prep.scale) @ prep.rotation.T
        tips[:, 2] -= prep.z_min_mm
        axes = np.atleast_2d(np.asarray(cp.axes, float)) @ prep.rotation.T
        regions.append(head_keepout(tips, axes, machine, below_z_mm, depth_mm=cp.depth_mm,
                                    margin_mm=KEEPOUT_MARGIN_MM if margin_mm is None else margin_mm))
    return shapely.union_all(regions) if regions else shapely.Polygon()


def _keepouts(job: Job, machine: Machine, prepared: list[PreparedPart], inst, head_room) -> None:
    """Set each carved part's ``keepout``: the head's bodies below the tallest other part on
    the plate (plus the vertical clearance), from ``[[layout.head_room]]`` and ``head_room``
    ({[[parts]] index: CarvePoses or HeadRoomSpec, or a list of them; a HeadRoomSpec is turned
    into its poses on the oriented part, as a ``[[layout.head_room]]`` entry})."""
    poses: dict[int, list] = {}
    labels = {p.label: i for i, p in enumerate(prepared)}
    for k, spec in enumerate(job.layout.head_room):
        if spec.part not in labels:
            raise UserError(f"layout.head_room[{k}].part {spec.part!r} is not a part of the job; parts: "
                            f"{', '.join(sorted(labels))}")
        i = labels[spec.part]
        poses.setdefault(i, []).append(head_room_poses(spec, prepared[i], machine))
    for i, cp in (head_room or {}).items():
        if not 0 <= int(i) < len(prepared):
            raise ValueError(f"head_room: no [[parts]] entry {i} (the job has {len(prepared)})")
        for e in ([cp] if isinstance(cp, (CarvePoses, HeadRoomSpec)) else list(cp)):
            poses.setdefault(int(i), []).append(head_room_poses(e, prepared[int(i)], machine)
                                                if isinstance(e, HeadRoomSpec) else e)
    if not poses:
        return
    if machine.subtractive is None:
        raise UserError(f"room for the subtractive head was asked for, but machine {machine.name!r} has no "
                        "[subtractive] head")
    heights = [prepared[i].height_mm for i, _ in inst]
    for i, cps in poses.items():
        others = list(heights)
        others.remove(prepared[i].height_mm)        # one instance is the carved part itself
        if not others:
            continue                                 # alone on the plate: nothing to keep out
        prepared[i].keepout = part_keepout(prepared[i], cps, machine, max(others) + job.layout.z_clearance_mm)


def pack_cost(job: Job, machine: Machine):
    metric = job.layout.metric
    if metric == "time":
        mo = machine.motion
        v = (min(mo.travel_speed_mm_s, mo.max_feed_mm_s.x), min(mo.travel_speed_mm_s, mo.max_feed_mm_s.y))
        a = (min(mo.accel_travel_mm_s2, mo.max_accel_mm_s2.x), min(mo.accel_travel_mm_s2, mo.max_accel_mm_s2.y))
        return TourCost(TransitionTime(v, a))
    return TourCost(metric)


def _prepare(job: Job, advance, driver, head_room=None):
    """Orientation and footprint of every [[parts]] entry (and the head's keep-out of the
    carved ones), the copies' names, heights and sizes, and the strategies to lay out for (best
    estimate first)."""
    machine = job.load_machine()
    prepared = []
    for spec in job.parts:
        advance(0, f"orienting {spec.label}")
        prepared.append(prepare_part(spec, job, machine, driver))
        advance(1)
    inst = [(i, k) for i, spec in enumerate(job.parts) for k in range(1, spec.copies + 1)]
    _keepouts(job, machine, prepared, inst, head_room)
    names = [f"{prepared[i].label} #{k}" for i, k in inst]
    heights = np.array([prepared[i].height_mm for i, _ in inst])
    sizes = np.array([prepared[i].fp.size for i, _ in inst])
    lay = job.layout
    choices = choose_strategy(lay.strategy, heights, sizes, machine, spacing_mm=lay.spacing_mm,
                              z_clearance_mm=lay.z_clearance_mm, layer_height_mm=lay.layer_height_mm,
                              names=names)
    return machine, prepared, inst, names, sizes, choices


def _pack_for(job: Job, machine: Machine, choice: StrategyChoice, prepared, inst, names, sizes, driver,
              threads: int, time_limit_s: float | None = None) -> Layout | str:
    """The layout packed for one strategy's collision regions, or why none was found
    (``time_limit_s``: this packing's share of the budget, default the stage's own limit)."""
    lay = job.layout
    key = "place" if len(inst) == 1 else "pack"
    cost = driver.cost(key) or driver.cost("pack") or pack_cost(job, machine)   # cost.pack: one part too
    m = lay.margin_mm
    grow = np.asarray(choice.growth_mm) + lay.spacing_mm / 2
    lo, hi, shift = _regions(prepared, inst, sizes, grow)
    csizes = hi - lo
    # the part (not its region) keeps the margin: widen the packing bed by the growth
    bed = (machine.bed.x_mm - 2 * m + 2 * grow[0], machine.bed.y_mm - 2 * m + 2 * grow[1])
    offset = np.array([m, m]) - grow
    problem = PackProblem(csizes, bed_mm=bed, margin_mm=0.0, cost=cost, names=tuple(names))
    if choice.name == "sequential" and choice.column_gap_mm is not None and not lay.keep_placement \
            and len(inst) > 1:
        if any(prepared[i].keepout is not None and not prepared[i].keepout.is_empty for i, _ in inst):
            return (f"{choice.name}: the one-by-one pack stage does not reserve room for the subtractive "
                    "head around carved parts; carve these parts on a layer-by-layer or band plate")
        return _sequential(job, machine, choice, prepared, inst, names, sizes, problem.cost, driver, threads,
                           time_limit_s)
    if lay.keep_placement:
        rc = np.array([(prepared[i].fp.rect_min + prepared[i].fp.rect_max) / 2 for i, _ in inst])
        chosen = _kept(problem, SolveOptions(time_limit_s=lay.time_limit_s, seed=lay.seed, threads=threads),
                       rc + shift - offset)
        driver.record(key, chosen, label=f"{key} ({choice.name}, placement kept from the file)")
    else:
        chosen = driver.solve(key, problem, label=f"{key} ({choice.name})", threads=threads,
                              time_limit_s=time_limit_s)
    if chosen.status.has_solution:
        return _assemble(job, machine, choice, prepared, inst, names, problem, chosen, offset, shift, driver)
    why = chosen.log.splitlines()[0] if chosen.log else chosen.stop_reason
    if lay.keep_placement and chosen.extra.get("violations"):
        why = "; ".join(map(str, chosen.extra["violations"][:2]))
        carved = sorted({prepared[i].label for i, _ in inst
                         if prepared[i].keepout is not None and not prepared[i].keepout.is_empty})
        if carved:
            why += f" (the regions of carved {', '.join(carved)} include the room the subtractive head needs)"
    return f"{choice.name}: {chosen.status.value} ({why})"


def _regions(prepared, inst, sizes, grow) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Each copy's collision region relative to its footprint rectangle's centre, (lo (n, 2),
    hi (n, 2), centre shift (n, 2)): the rectangle grown by ``grow``, and for a carved part
    also the bounds of its head keep-out (:attr:`PreparedPart.keepout`). The shift is the
    region's centre minus the rectangle's (nonzero when the keep-out is lopsided)."""
    lo = -np.asarray(sizes, float) / 2 - grow
    hi = np.asarray(sizes, float) / 2 + grow
    for n_idx, (i, _) in enumerate(inst):
        ko = prepared[i].keepout
        if ko is None or ko.is_empty:
            continue
        rc = (prepared[i].fp.rect_min + prepared[i].fp.rect_max) / 2
        b = np.asarray(ko.bounds, float)
        lo[n_idx] = np.minimum(lo[n_idx], b[:2] - rc)
        hi[n_idx] = np.maximum(hi[n_idx], b[2:] - rc)
    return lo, hi, (lo + hi) / 2


def _no_layout(job: Job, machine: Machine, n: int, tried: list[str]) -> UserError:
    lay = job.layout
    if lay.keep_placement:
        return UserError(f"the kept placement of the {n} parts leaves no room for any print strategy: "
                         + "; ".join(tried) + "; lay them out afresh (without keep_placement)")
    return UserError(f"the {n} parts do not fit on the {machine.bed.x_mm:g} x {machine.bed.y_mm:g} mm "
                     f"bed with spacing {lay.spacing_mm:g} mm and margin {lay.margin_mm:g} mm: " + "; ".join(tried))


def plan_layout(job: Job, progress: Callable | None = None, threads: int = 1, driver=None,
                head_room=None) -> Layout:
    """Run orientation, footprints, strategy and packing for a job; see the module doc. The
    layout is packed for the first strategy (best estimate) whose regions fit.

    driver : the run's :class:`~hybridfab.driver.Driver` (default: the job's); every orient and
        pack call goes through it and lands in its run log.
    head_room : {[[parts]] index: :class:`CarvePoses` or HeadRoomSpec, or a list of them}: parts carved in place;
        each copy's collision region also covers the XY region the subtractive head's bodies
        sweep below the tallest other part (:func:`part_keepout`), so no neighbour that could
        reach them is placed there. ``[[layout.head_room]]`` entries of the job add to it."""
    from hybridfab.driver import Driver

    advance = progress or (lambda n=1, description=None: None)
    driver = Driver.for_job(job) if driver is None else driver
    machine, prepared, inst, names, sizes, choices = _prepare(job, advance, driver, head_room)
    tried = []
    advance(0, "packing")
    for choice in choices:
        out = _pack_for(job, machine, choice, prepared, inst, names, sizes, driver, threads)
        if isinstance(out, Layout):
            advance(1)
            return out
        tried.append(out)
    raise _no_layout(job, machine, len(inst), tried)


def plan_layouts(job: Job, progress: Callable | None = None, threads: int = 1,
                 driver=None, head_room=None) -> tuple[list[Layout], dict[str, str]]:
    """One layout per strategy that can be feasible (each packed for its own collision regions,
    the orientation done once), best estimate first, and {strategy: why not} for the others
    (infeasible before packing, or no packing found). Strategies whose regions are the same share
    one packing (a copy of the layout names each). Raises UserError when none packs.
    ``head_room``: as :func:`plan_layout`.

    The packings share one time budget, the job's pack time limit (``[layout] time_limit_s`` or
    the stage's in ``[solvers]``; the largest of the stages used): each gets what is left of it
    divided by the packings still to run, never more than its own stage's limit, never less than
    a quarter of an even share. A packing that ends early (proven optimal, or proven infeasible)
    leaves its time to the next ones."""
    from hybridfab.driver import Driver

    advance = progress or (lambda n=1, description=None: None)
    driver = Driver.for_job(job) if driver is None else driver
    machine, prepared, inst, names, sizes, choices = _prepare(job, advance, driver, head_room)
    layouts, why, tried = [], {}, []
    packed: dict = {}     # the same regions pack the same way: (growth, column gap) -> Layout
    advance(0, "packing")
    keys = [_same_regions(c) for c in choices]
    todo = list(dict.fromkeys(keys))          # the distinct packings, in order
    limits = {k: driver.plan(_pack_key(job, c, len(inst))).time_limit_s for k, c in zip(keys, choices)}
    budget = max(limits.values(), default=0.0)
    t_start = time.perf_counter()
    for choice, same in zip(choices, keys):
        if same in packed:
            import dataclasses

            layouts.append(dataclasses.replace(packed[same], strategy=choice))
            continue
        left = len(todo) - todo.index(same)
        share = max((budget - (time.perf_counter() - t_start)) / left, budget / len(todo) / 4)
        out = _pack_for(job, machine, choice, prepared, inst, names, sizes, driver, threads,
                        time_limit_s=min(share, limits[same]))
        if isinstance(out, Layout):
            packed[same] = out
            layouts.append(out)
        else:
            why[choice.name] = out
            tried.append(out)
    if choices:
        for k, v in choices[0].alternatives.items():
            if isinstance(v, str):
                why.setdefault(k, v)
    if not layouts:
        raise _no_layout(job, machine, len(inst), tried)
    advance(1)
    return layouts, why


def _same_regions(choice: StrategyChoice) -> tuple:
    """What makes two strategies' packings the same: their growth, and a one-by-one column gap."""
    return (tuple(choice.growth_mm), choice.column_gap_mm if choice.name == "sequential" else None)


def _pack_key(job: Job, choice: StrategyChoice, n: int) -> str:
    """The driver stage that packs ``choice``'s layout of ``n`` parts (as :func:`_pack_for` picks it)."""
    if n == 1:
        return "place"
    if choice.name == "sequential" and choice.column_gap_mm is not None and not job.layout.keep_placement:
        return "sequential"
    return "pack"


def _kept(problem: PackProblem, opts, centres: np.ndarray) -> Result:
    """The placement the files give (no optimisation); checked by the pack problem as any."""
    from solvers.base import Raw, Solver

    class _Kept(Solver):
        stage, name = "pack", "kept"

        def _solve(self, p, options, ctx):
            from solvers.result import Status

            return Raw(Status.FEASIBLE, solution=np.asarray(centres, dtype=float), stop_reason="kept placement")

    return _Kept().solve(problem, opts)


def column_centres(sizes, order, gap_mm: float, bed_mm, margin_mm: float) -> np.ndarray | None:
    """Part centres (bed frame) of a one-by-one column: the parts along Y in print ``order``,
    ``gap_mm`` apart (part edge to part edge), centred on the bed in X and Y; None when the
    column is deeper or wider than the bed inside the margin."""
    S = np.asarray(sizes, dtype=float)
    depth = float(S[:, 1].sum() + gap_mm * (len(S) - 1))
    if depth > bed_mm[1] - 2 * margin_mm + 1e-9 or S[:, 0].max() > bed_mm[0] - 2 * margin_mm + 1e-9:
        return None
    c = np.zeros((len(S), 2))
    c[:, 0] = bed_mm[0] / 2
    y = (bed_mm[1] - depth) / 2
    for k in order:
        c[k, 1] = y + S[k, 1] / 2
        y += S[k, 1] + gap_mm
    return c


def sequential_problem(job: Job, machine: Machine, sizes, heights, names) -> SequentialPackProblem:
    """The one-by-one pack problem of a plate: footprints, heights, the machine's head boxes, the
    bed less the margin. ``spacing_mm`` is kept on top of what the head requires: it is the
    boxes' xy margin when larger than the plan's (the plan checks with its own, smaller one)."""
    lay = job.layout
    boxes = tuple(ClearanceBox(b.name, b.z_min_mm, b.x_min_mm, b.x_max_mm, b.y_min_mm, b.y_max_mm, b.spans_x)
                  for b in machine.head.boxes)
    # "time": the XY travel time grows with the longer axis move (equal axis limits): chebyshev
    cost = lay.metric if lay.metric in ("manhattan", "chebyshev", "euclidean") else "chebyshev"
    return SequentialPackProblem(np.asarray(sizes, float), np.asarray(heights, float), boxes,
                                 bed_mm=(machine.bed.x_mm, machine.bed.y_mm), edge_mm=lay.margin_mm,
                                 spacing_mm=lay.spacing_mm, margin_mm=max(job.plan.xy_margin_mm, lay.spacing_mm),
                                 z_clearance_mm=lay.z_clearance_mm, cost=cost, names=tuple(names))


def _sequential(job, machine, choice, prepared, inst, names, sizes, cost, driver, threads,
                time_limit_s: float | None = None) -> Layout | str:
    """The one-by-one layout of a plate with parts above a head box: the sequential pack stage
    chooses positions and print order together (``[solvers] sequential``, default CP-SAT then
    the column heuristic); the layout keeps its order. Its regions are grown by half the least
    gap the stage keeps between any two parts (beyond the spacing), so they do not overlap."""
    import dataclasses

    heights = [prepared[i].height_mm for i, _ in inst]
    sp = sequential_problem(job, machine, sizes, heights, names)
    chosen = driver.solve("sequential", sp, label=f"pack ({choice.name}: positions and print order together)",
                          threads=threads, time_limit_s=time_limit_s)
    if not chosen.status.has_solution:
        attempts = driver.log.calls[-1].attempts if driver.log.calls else [chosen]
        proof = next((a for a in attempts if a.status.value == "infeasible"), chosen)
        why = proof.log.splitlines()[0] if proof.log else proof.stop_reason
        return f"{choice.name}: {proof.status.value} ({proof.solver}: {why})"
    sol = chosen.solution
    g = max(0.0, (sp.guaranteed_gap_mm() - job.layout.spacing_mm) / 2)
    choice = dataclasses.replace(choice, growth_mm=(g, g), order=tuple(int(k) for k in sol.order))
    grow = np.array([g, g]) + job.layout.spacing_mm / 2
    csizes = np.asarray(sizes, float) + 2 * grow
    m = job.layout.margin_mm
    bed = (machine.bed.x_mm - 2 * m + 2 * grow[0], machine.bed.y_mm - 2 * m + 2 * grow[1])
    offset = np.array([m, m]) - grow
    pack = PackProblem(csizes, bed_mm=bed, margin_mm=0.0, cost=cost, names=tuple(names))
    res = dataclasses.replace(chosen, solution=np.asarray(sol.centres, float) - offset)
    # the stage's centres are the footprint rectangles' own (no keep-out shifts their regions)
    out = _assemble(job, machine, choice, prepared, inst, names, pack, res, offset, np.zeros(2), driver)
    out.tour = list(choice.order)
    return out


def _assemble(job, machine, choice, prepared, inst, names, problem, res, offset, region_shift, driver) -> Layout:
    centres = np.asarray(res.solution) + offset - region_shift      # the footprint rectangles' centres
    parts = []
    for n_idx, (i, k) in enumerate(inst):
        prep = prepared[i]
        rc = (prep.fp.rect_min + prep.fp.rect_max) / 2
        shift = centres[n_idx] - rc
        M = np.eye(4)
        M[:3, :3] = prep.rotation * prep.scale
        M[:3, 3] = [shift[0], shift[1], -prep.z_min_mm]
        rmin = prep.fp.rect_min + shift
        rmax = prep.fp.rect_max + shift
        cmin, cmax = collision_rect(rmin, rmax, np.asarray(choice.growth_mm), job.layout.spacing_mm)
        room = None
        if prep.keepout is not None and not prep.keepout.is_empty:
            b = np.asarray(prep.keepout.bounds, float) + np.r_[shift, shift]
            room = tuple(b.tolist())
            cmin, cmax = np.minimum(cmin, b[:2]), np.maximum(cmax, b[2:])
        parts.append(PlacedPart(name=prep.label, mesh=prep.path, copy=k, spec=i, transform=M,
                                footprint=prep.fp.outline + shift,
                                min_rect=(*rmin.tolist(), *rmax.tolist()),
                                collision_rect=(*cmin.tolist(), *cmax.tolist()),
                                height_mm=prep.height_mm, head_room=room))
    tour = list(range(len(parts)))
    if isinstance(problem.cost_fn, TourCost) and len(parts) > 1:
        tour = [int(t) for t in problem.cost_fn.tour(res.solution)[0]]
    warnings = [f"{p.label}: {w}" for p in prepared for w in p.warnings]
    stages = ("orient", "pack", "sequential")
    return Layout(machine=machine, strategy=choice, parts=parts, prepared=prepared,
                  results=driver.log.results(stages=stages), result_parts=driver.log.result_parts(stages=stages),
                  tour=tour, pack_problem=problem, pack_result=res, warnings=warnings, driver=driver)


def write_plate(layout: Layout, out_dir: Path) -> tuple[Path, Path]:
    """DIR/plate.3mf (one object per copy, placed) and DIR/plate.stl (all copies merged)."""
    import trimesh

    out_dir = Path(out_dir)
    meshes = layout.placed_meshes()
    scene = trimesh.Scene()
    for name, m in meshes:
        scene.add_geometry(m, geom_name=name, node_name=name)
    p3 = out_dir / "plate.3mf"
    p3.write_bytes(scene.export(file_type="3mf"))
    ps = out_dir / "plate.stl"
    trimesh.util.concatenate([m for _, m in meshes]).export(ps)
    return p3, ps


__all__ = ["CarvePoses", "Layout", "PlacedPart", "part_keepout", "orient_problem", "plan_layout", "plan_layouts", "write_plate"]

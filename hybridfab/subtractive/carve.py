"""The carving job: part mesh + logo -> 5-axis G-code, path CSV, JSON summary and report.

Data flow (DESIGN.md)::

    part mesh (+ pose) + image/SVG -> reachable patch -> flattening -> 2D paths -> ordering (tsp)
        -> map into the flattened plane -> back to 3D (barycentric) -> tool axis -> IK -> G-code

The job file (TOML) holds the keys of :class:`hybridfab.config.carve.CarveJob`; paths are relative
to the file.
"""

from __future__ import annotations

import csv
import json
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from hybridfab.config.carve import CarveJob, carve_driver
from hybridfab.errors import UserError
from solvers.result import jsonable


def resolve_placement(job: CarveJob):
    """(job with mesh, mesh_scale and pose from its ``[part]``, the PlacedPart or None)."""
    import dataclasses

    from hybridfab.subtractive.placement import read_placed_part

    if job.part is None:
        return job, None
    if job.pose is not None:
        raise UserError("give either pose or a placed part ([part] / --layout), not both")
    placed = read_placed_part(job.part.layout, job.part.name, job.part.copy)
    if job.mesh_scale != 1.0 and abs(job.mesh_scale - placed.scale) > 1e-9 * placed.scale:
        raise UserError(f"mesh_scale = {job.mesh_scale:g} but {placed.label} was laid out at scale "
                        f"{placed.scale:g}; drop mesh_scale (the layout's scale is used)")
    pose = tuple(tuple(float(v) for v in row) for row in placed.pose)
    return dataclasses.replace(job, mesh=job.mesh or placed.mesh, mesh_scale=placed.scale, pose=pose), placed


@dataclass
class Toolpath:
    """The whole sequence of tool-tip targets: carving points and the transitions between them.

    logo (n, 2), part (n, 3) -- the surface point (carve) or the lifted point (transition) in
    the part frame; axis (n, 3) -- the surface normal the point was placed along (part frame);
    tip (n, 3) -- tool-tip target in the machine frame (carve points at depth); axis_machine
    (n, 3) -- that normal in the machine frame (what the IK is asked for); kinds (n,) -- how
    the tool moves into each point; carve (n,) bool; commanded (n, 3) -- the tool axis the
    program really commands (forward kinematics of its joints: the normal except where the
    pole hold and ramp tilt it), in the part frame; None until the joints are known.
    """

    logo: np.ndarray
    part: np.ndarray
    axis: np.ndarray
    tip: np.ndarray
    axis_machine: np.ndarray
    kinds: list
    carve: np.ndarray
    commanded: np.ndarray | None = None


def build_toolpath(mapped, depth_mm: float, safe_mm: float, pose, frame_offset) -> Toolpath:
    """Plunge along the tool axis to depth, carve, retract along it, travel over a clearance
    plane ``safe_mm`` above the patch's top, approach the next start."""
    from hybridfab.kinematics import to_machine_frame

    P, N, L, ids = mapped.points, mapped.normals, mapped.logo, mapped.path
    Pm, Nm = to_machine_frame(P, N, pose, frame_offset)
    z_clear = float(Pm[:, 2].max() + safe_mm)
    starts = np.flatnonzero(np.r_[True, ids[1:] != ids[:-1]])
    ends = np.r_[starts[1:] - 1, len(P) - 1]
    logo, part, axis, tip, axm, kinds = [], [], [], [], [], []

    def add(lg, pp, ax, tp, axm_, kind):
        logo.append(lg)
        part.append(pp)
        axis.append(ax)
        tip.append(tp)
        axm.append(axm_)
        kinds.append(kind)

    R = np.eye(3) if pose is None else np.asarray(pose, float)[:3, :3]
    for s, e in zip(starts, ends):
        up = Pm[s] + safe_mm * Nm[s]
        up_part = P[s] + safe_mm * N[s]
        clear = np.array([up[0], up[1], max(z_clear, up[2])])
        add(L[s], up_part + R.T @ (clear - up), N[s], clear, Nm[s], "clear")
        add(L[s], up_part, N[s], up, Nm[s], "approach")
        for i in range(s, e + 1):
            add(L[i], P[i], N[i], Pm[i] - depth_mm * Nm[i], Nm[i], "plunge" if i == s else "carve")
        up = Pm[e] + safe_mm * Nm[e]
        up_part = P[e] + safe_mm * N[e]
        clear = np.array([up[0], up[1], max(z_clear, up[2])])
        add(L[e], up_part, N[e], up, Nm[e], "retract")
        add(L[e], up_part + R.T @ (clear - up), N[e], clear, Nm[e], "clear")
    kinds_arr = np.array(kinds)
    return Toolpath(np.array(logo), np.array(part), np.array(axis), np.array(tip), np.array(axm),
                    kinds, np.isin(kinds_arr, ("plunge", "carve")))


def _flatten_chain(job: CarveJob):
    from hybridfab.driver import DEFAULT_CHAINS
    from solvers import solvers_for

    if job.flatten_solver is None:
        known = set(solvers_for("flatten"))
        chain = [n for n in DEFAULT_CHAINS["flatten"] if n in known]
        if not chain:
            raise UserError("no flattening solver is registered; install the flatten stage")
        return chain
    return [job.flatten_solver] if isinstance(job.flatten_solver, str) else list(job.flatten_solver)


class _BedFrame:
    """The part's rigid pose on the bed (identity when None): part frame <-> bed frame."""

    def __init__(self, pose):
        from hybridfab.kinematics import rigid_pose

        self.r, self.t = rigid_pose(pose)
        self.identity = pose is None

    def to_bed(self, pts):
        return pts if self.identity else pts @ self.r.T + self.t

    def back_points(self, pts):
        return pts if self.identity else (pts - self.t) @ self.r

    def back_dirs(self, dirs):
        return dirs if self.identity else dirs @ self.r

    def back(self, tp: Toolpath) -> Toolpath:
        import dataclasses

        return dataclasses.replace(tp, part=self.back_points(tp.part), axis=self.back_dirs(tp.axis),
                                   commanded=None if tp.commanded is None else self.back_dirs(tp.commanded))

    def back_mapped(self, m):
        import dataclasses

        return dataclasses.replace(m, points=self.back_points(m.points), normals=self.back_dirs(m.normals))

    def back_patch(self, p):
        import dataclasses

        cn = None if p.corner_normals is None else self.back_dirs(p.corner_normals)
        return dataclasses.replace(p, vertices=self.back_points(p.vertices), normals=self.back_dirs(p.normals),
                                   point=self.back_points(p.point[None])[0],
                                   normal=self.back_dirs(p.normal[None])[0], notes=list(p.notes),
                                   corner_normals=cn)


def _check_solver_names(job: CarveJob) -> None:
    """Misspelt solver names fail before any work (the ordering would otherwise fall back to
    nearest neighbour quietly, and the flattening fail only after the patch is built)."""
    from solvers import UnknownSolver, solver_class

    checks = [("tsp", job.order_solver, "order_solver")] if job.order_solver else []
    if job.flatten_solver is not None:
        checks += [("flatten", n, "flatten_solver") for n in _flatten_chain(job)]
    for stage, name, key in checks:
        try:
            solver_class(stage, name)
        except UnknownSolver as exc:
            raise UserError(f"{key}: {exc}") from None


@dataclass
class CarveOutput:
    summary: dict
    gcode: str
    toolpath: Toolpath
    patch: object
    ordered: object
    mapped: dict = field(default_factory=dict)
    joints: np.ndarray | None = None


def run_job(job: CarveJob, progress=None, *, surface=None, printed=None, head_check: bool = True) -> CarveOutput:
    """Plan the carving (no files written): see :func:`write_outputs`.

    surface : the printed part's surface (a closed trimesh in the bed frame, e.g.
    :func:`hybridfab.subtractive.as_printed.as_printed_mesh` of its sliced toolpath): the
    artwork is laid out on the mesh (patch, flattening, projection: the designed surface, whose
    normals are smooth) and every point then moved along its normal onto ``surface``, so that the
    groove is ``depth_mm`` deep along the tool axis from the surface that was printed; the tool
    axis stays the mesh's normal (the stepped surface's own normals flip between vertical and
    horizontal from one layer to the next). ``job.surface = "mesh"`` keeps the program on the
    mesh (``surface`` is then only measured).
    printed : the part's sliced toolpath (bed frame): ``summary["depth"]`` reports the depth
    along the commanded tool axis against its beads
    (:func:`~hybridfab.subtractive.as_printed.bead_depth`) for the as-printed mapping and for
    the mapping onto the mesh, side by side.
    head_check : check the head's bodies against the parts on this program (:func:`check_head`);
    False when the caller checks the program it really writes (``hybridfab plan`` checks each
    carving's program, with the moves from the previous carving, once, on its own lines).
    """
    from hybridfab.gcode.five_axis import GcodeSettings, move_time_min, write_gcode
    from hybridfab.kinematics import HeadGeometry, check_limits, fk, ik_path
    from hybridfab.machine import load_machine
    from hybridfab.mesh import load_mesh
    from hybridfab.subtractive.image import load_paths
    from hybridfab.subtractive.ordering import nearest_neighbour, order_paths, order_problem
    from hybridfab.subtractive.patch import default_radius_mm, extract_patch, flatten_patch
    from hybridfab.subtractive.projection import length_errors, project

    step = progress or (lambda *a, **k: None)
    _check_solver_names(job)
    if job.surface == "as-printed" and surface is None:
        raise UserError("surface = \"as-printed\" needs the printed part: carve a placed part of a plan "
                        "(hybridfab carve --layout plan.json --part NAME), or pass surface= and printed= "
                        "to run_job; surface = \"mesh\" carves the mesh")
    timings = {}
    t0 = time.perf_counter()
    machine = load_machine(job.machine)
    head = HeadGeometry.from_machine(machine)
    sub = machine.subtractive
    job, placed = resolve_placement(job)
    loaded = load_mesh(job.mesh, scale=job.mesh_scale)
    mesh = loaded.mesh
    # Reachability, the default placement and the orthogonal drop are about the machine's +Z, so
    # the surface work happens in the bed frame; the outputs go back to the part frame below.
    frame = _BedFrame(job.pose)
    vertices_bed = frame.to_bed(np.asarray(mesh.vertices, float))
    at_bed = None if job.at is None else frame.to_bed(np.asarray(job.at, float)[None])[0]
    timings["load_s"] = time.perf_counter() - t0
    step(1, "logo -> paths")

    t = time.perf_counter()
    text = None
    if job.text:
        from hybridfab.subtractive.text import expand_text, text_paths

        text = expand_text(job.text, copy=placed.copy if placed is not None else 1,
                           part=placed.name if placed is not None else Path(job.mesh).stem)
        logo = text_paths(text, job.height_mm, font=job.font)
    else:
        logo = load_paths(job.image, job.width_mm, mode=job.paths, threshold=job.threshold,
                          invert=job.invert, simplify_mm=job.simplify_mm)
    timings["image_s"] = time.perf_counter() - t
    t = time.perf_counter()
    driver = carve_driver(job)
    ordered = order_paths(logo, driver=driver)
    nn = order_problem(logo)
    nn_penup = float(nn.objective(nearest_neighbour(nn)))
    timings["order_s"] = time.perf_counter() - t
    step(1, "patch + flattening")

    t = time.perf_counter()
    if job.patch_radius_mm is not None:
        radii = [job.patch_radius_mm or None]
    else:
        r0 = default_radius_mm(logo.size_mm)
        radii = [r0, 1.5 * r0, None]   # widen the patch if the logo does not fit
    for k, radius in enumerate(radii):
        patch = extract_patch(vertices_bed, np.asarray(mesh.faces), at_bed, sub.tilt_max_deg, radius)
        t_flat = time.perf_counter()
        patch = flatten_patch(patch, driver=driver)
        timings["flatten_s"] = time.perf_counter() - t_flat
        step(1, "projection")
        mapped, metrics = {}, {}
        try:
            for method in (job.projection, *({"flatten", "orthogonal"} - {job.projection})):
                try:
                    mapped[method] = project(ordered.polylines, patch, method, angle_deg=job.angle_deg,
                                             spacing_mm=job.spacing_mm)
                    metrics[method] = length_errors(mapped[method], job.spacing_mm)
                except UserError as exc:
                    if method == job.projection:
                        raise
                    metrics[method] = {"method": method, "error": str(exc)}
        except UserError as exc:
            if "does not fit" in str(exc) and k + 1 < len(radii):
                continue
            raise
        break
    timings["patch_flatten_projection_s"] = time.perf_counter() - t
    step(1, "kinematics + G-code")

    t = time.perf_counter()
    chosen = mapped[job.projection]
    mappings = {"stl": chosen}
    surface_info = {"mapped_onto": "mesh", "reason": "no printed surface given" if surface is None
                    else "surface = \"mesh\""}
    if surface is not None and job.surface != "mesh":
        mappings["as_printed"], surface_info = _onto_surface(chosen, surface, job)
    elif surface is not None:         # the program stays on the mesh; the other mapping is only measured
        try:
            mappings["as_printed"], info = _onto_surface(chosen, surface, job)
            surface_info["as_printed_offset_mm"] = info["offset_mm"]
        except UserError as exc:
            surface_info["as_printed_error"] = str(exc)
    use = "as_printed" if surface is not None and job.surface != "mesh" else "stl"
    timings["surface_s"] = time.perf_counter() - t
    t = time.perf_counter()

    def program(m):
        tp_ = build_toolpath(m, job.depth_mm, sub.safe_height_mm, None, sub.frame_offset_mm)
        ik_ = ik_path(tp_.tip, tp_.axis_machine, head.offset_mm, pole_deg=job.pole_deg, ramp_deg=job.ramp_deg,
                      max_rate_deg_mm=job.max_c_rate_deg_mm)
        import dataclasses

        return dataclasses.replace(tp_, commanded=fk(ik_.joints, head.offset_mm)[1]), ik_

    tp, ik = program(mappings[use])
    b_word, c_word = sub.rotary_axes
    check_limits(ik.joints, head, names=("X", "Y", "Z", c_word, b_word), tip=tp.tip)
    settings = GcodeSettings(tuple(sub.rotary_axes), job.feed_mode, sub.feed_carve_mm_min,
                             sub.feed_plunge_mm_min, sub.spindle_rpm, sub.c_modulo)
    art = f"text {text!r}" if text is not None else Path(job.image).name
    size = (f"cap height {job.height_mm:g} mm, {job.font} font" if text is not None else f"width {job.width_mm:g} mm")
    header = [f"hybridfab carve: {art} on {Path(job.mesh).name}, machine {machine.name}".replace("(", "[").replace(")", "]"),
              f"{job.projection} projection, {size}, depth {job.depth_mm:g} mm along the tool axis from the "
              f"{'printed layers' if use == 'as_printed' else 'mesh'}",
              f"joints: X Y Z of the carriage, {b_word} = theta_y and {c_word} = theta_z in degrees"]
    gcode = write_gcode(ik.joints, tp.tip, tp.kinds, settings, header)
    timings["kinematics_gcode_s"] = time.perf_counter() - t
    t = time.perf_counter()
    if head_check:
        checked = check_head(gcode, machine, job, placed, vertices_bed, np.asarray(mesh.faces))
    else:
        checked = {"checked_against": None, "contacts": None,
                   "note": "not checked here: the caller checks the program it writes"}
    timings["head_check_s"] = time.perf_counter() - t
    depth = None
    if printed is not None:
        t = time.perf_counter()
        depth = _depth_report(mappings, use, tp, program, printed, job, sub.frame_offset_mm)
        timings["depth_report_s"] = time.perf_counter() - t

    tp, patch, mapped = frame.back(tp), frame.back_patch(patch), {k: frame.back_mapped(v) for k, v in mapped.items()}
    q = ik.joints
    dc = np.degrees(np.abs(np.diff(q[:, 3]))) if len(q) > 1 else np.zeros(1)
    summary = {
        "mesh": str(job.mesh), "image": str(job.image) if text is None else f"text {text!r}",
        "text": text, "machine": machine.name,
        "job": {k: v for k, v in asdict(job).items()},
        "logo": {"mode": logo.mode, "size_mm": list(logo.size_mm), "polylines": len(logo.polylines),
                 "notes": logo.notes},
        "point_count": int(len(tp.tip)),
        "carve_point_count": int(tp.carve.sum()),
        "carve_length_mm": ordered.carve_mm,
        "carve_length_3d_mm": metrics[job.projection]["length_3d_mm"],
        "penup_length_mm": ordered.penup_mm,
        "penup_nearest_neighbour_mm": nn_penup,
        "lifts": ordered.lifts,
        "order_solver": ordered.solver, "order_note": ordered.note, "order_result": ordered.result,
        "projection": job.projection,
        "projection_metrics": metrics,
        "patch": {"faces": int(len(patch.faces)), "vertices": int(len(patch.vertices)),
                  "placement_point": patch.point.tolist(), "placement_normal": patch.normal.tolist(),
                  "radius_mm": radius, "notes": patch.notes},
        "flattening": patch.flatten,
        "run_log": driver.to_dict(),
        "ik": {
            "min": {"X": float(q[:, 0].min()), "Y": float(q[:, 1].min()), "Z": float(q[:, 2].min()),
                    b_word: float(np.degrees(q[:, 4].min())), c_word: float(np.degrees(q[:, 3].min()))},
            "max": {"X": float(q[:, 0].max()), "Y": float(q[:, 1].max()), "Z": float(q[:, 2].max()),
                    b_word: float(np.degrees(q[:, 4].max())), c_word: float(np.degrees(q[:, 3].max()))},
            "max_c_step_deg": float(dc.max()),
            "max_axis_error_deg": float(ik.axis_error_deg.max()),
            "pole_ramps": len(ik.ramps),
        },
        "head_check": checked,
        "surface": surface_info,
        "depth": depth,
        "estimated_time_min": move_time_min(tp.tip, tp.kinds, settings, sub.feed_travel_mm_min),
        "mesh_warnings": loaded.warnings,
        "placement": None if placed is None else {
            "source": placed.source, "part": placed.label, "scale": placed.scale,
            "pose": placed.pose.tolist()},
        "timings_s": timings,
    }
    return CarveOutput(summary, gcode, tp, patch, ordered, mapped, q)


def _onto_surface(mapped, surface, job: CarveJob):
    """The mapped points moved along their normals onto ``surface`` (bed frame); (MappedPath,
    summary entry). A point whose normal line does not leave the surface within the reach is an
    error: the printed part is not where the mesh is."""
    import dataclasses

    from hybridfab.subtractive.as_printed import snap_to_surface

    reach = SNAP_REACH_MM
    pts, t = snap_to_surface(mapped.points, mapped.normals, surface, reach_mm=reach)
    lost = ~np.isfinite(t)
    if lost.any():
        k = int(np.flatnonzero(lost)[0])
        raise UserError(f"{int(lost.sum())} of {len(t)} carve points have no printed surface within {reach:g} mm "
                        f"along their tool axis, the first at {np.round(mapped.points[k], 3).tolist()} (bed frame): "
                        f"the printed part is not where the mesh is (other slicing settings?); "
                        f"surface = \"mesh\" (--surface mesh) carves the mesh")
    info = {"mapped_onto": "as-printed",
            "offset_mm": {"min": float(t.min()), "max": float(t.max()), "mean": float(t.mean()),
                          "mean_abs": float(np.abs(t).mean())},
            "axis": "the mesh's normal at the mapped point (smooth); the position from the printed surface",
            "surface_faces": int(len(surface.faces)), "reach_mm": reach}
    return dataclasses.replace(mapped, points=pts), info


#: how far along the tool axis the printed surface is looked for from the mesh's surface (mm)
SNAP_REACH_MM = 2.0


def _depth_report(mappings: dict, use: str, tp: Toolpath, program, printed, job: CarveJob, frame_offset) -> dict:
    """The depth along the commanded tool axis against the printed beads, per mapping."""
    from hybridfab.subtractive.as_printed import Beads, bead_depth, depth_stats

    beads = Beads.of(printed)
    off = np.asarray(frame_offset, float)
    out = {"requested_mm": job.depth_mm, "program": "as_printed" if use == "as_printed" else "stl",
           "as_printed": None, "stl": None,
           "measure": "along the commanded tool axis from the tip to where it leaves the printed beads"}
    for name, m in mappings.items():
        t = tp if name == use else program(m)[0]
        c = t.carve
        d = bead_depth(t.tip[c] - off, t.commanded[c], beads)
        out[name] = depth_stats(d, job.depth_mm)
    return out


def check_head(gcode: str, machine, job: CarveJob, placed, vertices_bed, faces) -> dict:
    """The head's bodies (tool, holder, spindle) against the parts, on the program as written:
    every placed part of the layout when the job names one (``[part]``), else the job's own
    part at its pose. A UserError naming the first contact's line, body and part: an unsafe
    program is not written."""
    from hybridfab.gcode.head_collision import check_program, load_placed_meshes, placed_mesh
    from hybridfab.gcode.parser import parse_gcode

    sub = machine.subtractive
    if placed is not None:
        parts = load_placed_meshes(placed.source, sub.frame_offset_mm)
        against = f"every placed part of {Path(placed.source).name}"
    else:
        parts = [placed_mesh(Path(job.mesh).stem, vertices_bed + np.asarray(sub.frame_offset_mm, float), faces)]
        against = "the carved part only (no layout named: its neighbours are unknown)"
    res = check_program(parse_gcode(gcode), machine, parts, depth_mm=job.depth_mm)
    if res.contacts:
        c = res.contacts[0]
        more = f" ({len(res.contacts)} contacts in all)" if len(res.contacts) > 1 else ""
        raise UserError(f"unsafe program not written: line {c.line}: {c.message()}{more}; move the part or "
                        f"the carving (at, width_mm), or leave room around the part in the layout")
    return {"checked_against": against, "parts": res.parts, "samples": res.samples,
            "margin_mm": res.margin_mm, "cutting_end_mm": res.cutting_end_mm, "contacts": 0,
            "note": res.note}


#: path.csv's columns
PATH_CSV_COLUMNS = ("u", "v", "x", "y", "z", "nx", "ny", "nz", "normal_x", "normal_y", "normal_z", "carve")


def write_path_csv(path: Path, tp: Toolpath) -> None:
    """One row per toolpath point (part frame, 12 significant digits): ``u,v`` the logo-plane
    point, ``x,y,z`` the surface point (or the lifted transition point), ``nx,ny,nz`` the tool
    axis the program commands (after the pole hold and ramp), ``normal_x..z`` the surface normal
    the point was placed along, ``carve`` 1 while cutting."""
    axis = tp.axis if tp.commanded is None else tp.commanded
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(PATH_CSV_COLUMNS)
        for lg, p, a, n, c in zip(tp.logo, tp.part, axis, tp.axis, tp.carve):
            w.writerow([f"{x:.12g}" for x in (*lg, *p, *a, *n)] + [int(c)])


def write_outputs(out: CarveOutput, out_dir: Path, *, report: bool = True) -> dict:
    """Write carve.gcode, path.csv, carve.json and (optionally) report.html + PNGs."""
    from hybridfab.output import output_dir

    out_dir = output_dir(out_dir)
    (out_dir / "carve.gcode").write_text(out.gcode)
    write_path_csv(out_dir / "path.csv", out.toolpath)
    files = {"gcode": "carve.gcode", "path": "path.csv", "summary": "carve.json"}
    if report:
        t = time.perf_counter()
        from hybridfab.subtractive.plots import write_report

        files.update(write_report(out, out_dir))
        out.summary["timings_s"]["report_s"] = time.perf_counter() - t
    out.summary["files"] = files
    (out_dir / "carve.json").write_text(json.dumps(jsonable(out.summary), indent=1))
    return files

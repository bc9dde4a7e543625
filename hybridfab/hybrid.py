"""The hybrid job: print the plate, then carve the printed parts where they stand.

``hybridfab plan`` on a job whose parts carry ``[[parts.carve]]`` tables runs the print plan
(:func:`hybridfab.additive.plan.run_plan`: layout, slicing, sequencing, G-code, verify), then
every carving on every placed copy, in the subtractive machine frame (the placed part's pose
from the plan plus the profile's ``frame_offset_mm``)::

    plan.json (placed parts) -> per copy and carving: the carve pipeline on the placed part
        -> order of the carvings (tsp stage, from where printing ended)
        -> moves between carvings (retract, rise above everything printed, tool upright,
           travel, tilt, descend) at the start of each program
        -> head check of every program against every placed part -> times (the estimator)
        -> DIR/carve/NAME-COPY-K.ngc + .path.csv, DIR/run.json, DIR/hybrid.gcode, plan.json["hybrid"]

It joins the additive and the subtractive processes, so it sits with the entry points; neither
process imports the other.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from hybridfab.errors import UserError

#: clearance kept above the tallest printed part by the head's lowest body between carvings, mm
CLEARANCE_MM = 10.0
#: largest rotary step while the head turns with the tip held still, deg (joint-space
#: interpolation moves the tip off its place by at most |d| (1 - cos(step / 2)): 0.15 mm at
#: 5 deg with the hybrid gantry's 156 mm tool-tip offset)
TURN_STEP_DEG = 5.0


def has_carvings(job) -> bool:
    return any(p.carve for p in job.parts)


def hybrid_settings(machine):
    """The profile's ``[hybrid]`` table; a UserError when the machine has no subtractive head."""
    from hybridfab.machine import Hybrid

    if machine.subtractive is None:
        raise UserError(f"the job carves parts ([[parts.carve]]) but machine {machine.name!r} has no "
                        f"subtractive head; use a hybrid profile such as hybrid-gantry, or remove the carvings")
    if machine.hybrid is None:
        return Hybrid(controller="separate"), (f"machine {machine.name!r} has no [hybrid] table: the heads are "
                                               f"switched by hand (controller = \"separate\"), 30 s counted per switch")
    return machine.hybrid, None


@dataclass
class Carving:
    """One carving of one placed copy, and what the carve pipeline made of it."""

    name: str                     # NAME-COPY-K
    part: str                     # the part's name (its label in the plan)
    copy: int
    index: int                    # K, 1-based within the part
    part_index: int               # index into the plan's placed parts
    job: object                   # the CarveJob run on the placed part
    out: object = None            # CarveOutput
    joints: np.ndarray | None = None     # (n, 5) the program's rows, moves from the previous carving first
    tips: np.ndarray | None = None
    kinds: list = field(default_factory=list)
    travel_rows: int = 0          # rows of the move from the previous carving
    gcode: str = ""
    body: str = ""                # the program without the switch code
    time_s: float = 0.0
    head_check: dict = field(default_factory=dict)
    file: str = ""


# -- the carvings on the placed parts ------------------------------------------------------------


def carvings_of(job, layout, plan_json: Path) -> list[Carving]:
    """Every carving of every placed copy, named NAME-COPY-K, each a CarveJob on the plan's
    placed part (its pose, mesh and scale from ``plan_json``)."""
    from hybridfab.config.carve import PartRef

    out = []
    for i, p in enumerate(layout.parts):
        spec = job.parts[p.spec]
        for k, c in enumerate(spec.carve, 1):
            ref = PartRef(layout=str(plan_json), name=p.name, copy=p.copy)
            cjob = c.carve_job(machine=job.machine, part=ref)
            out.append(Carving(f"{p.name}-{p.copy}-{k}", p.name, p.copy, k, i, cjob))
    return out


def carve_placed(cjob, printed, progress=None):
    """The carve pipeline on one placed part. ``printed``: the part's PartToolpath as sliced and
    placed (bed frame), for the as-printed surface. The head is not checked here: the plan
    checks each program as it writes it (:func:`head_check`, the .ngc's own line numbers)."""
    from hybridfab.subtractive.as_printed import as_printed_mesh
    from hybridfab.subtractive.carve import run_job

    # The groove is cut into the surface the printer made (the part's own beads), not the STL;
    # the summary reports both mappings' depths against the printed beads. ``surface = "mesh"``
    # keeps the program on the STL (the printed surface is then only measured).
    return run_job(cjob, progress, surface=as_printed_mesh(printed), printed=printed, head_check=False)


#: the surface reserved for the head around a carving reaches this far past the artwork's half
#: diagonal, beyond the tool's radius, mm
HEAD_ROOM_MARGIN_MM = 2.0


def artwork_size_mm(spec, carve) -> tuple[float, float]:
    """(w, h) of one ``[[parts.carve]]`` entry's artwork as the carve pipeline loads it; for a
    text the largest over the part's copies (each copy carves its own string)."""
    from hybridfab.subtractive.image import load_paths
    from hybridfab.subtractive.text import expand_text, text_paths

    job = carve.carve_job(mesh=spec.mesh)
    if not job.text:
        logo = load_paths(job.image, job.width_mm, mode=job.paths, threshold=job.threshold,
                          invert=job.invert, simplify_mm=job.simplify_mm)
        return tuple(float(x) for x in logo.size_mm)
    sizes = [text_paths(expand_text(job.text, copy=k, part=spec.label), job.height_mm, font=job.font).size_mm
             for k in range(1, spec.copies + 1)]
    return float(max(s[0] for s in sizes)), float(max(s[1] for s in sizes))


def carving_head_room(job, machine) -> dict:
    """The layout's ``head_room`` input for a job's carvings: {[[parts]] index: [HeadRoomSpec]},
    one entry per ``[[parts.carve]]`` table -- the reachable surface within the artwork's half
    diagonal plus the tool's radius and :data:`HEAD_ROOM_MARGIN_MM` of the carving's ``at``
    ("top" or a point in the mesh file's frame), to the carving's depth. The layout turns each
    into the poses the head may take there (:func:`hybridfab.additive.layout.head_room_poses`, in
    the mesh file's frame, after orienting the part) and keeps every neighbour out of the room
    the head's bodies need at those poses."""
    from hybridfab.config.job import HeadRoomSpec

    if not has_carvings(job):
        return {}
    hybrid_settings(machine)                          # a UserError without a subtractive head
    tool_r = machine.subtractive.bodies.tool_diameter_mm / 2
    room: dict[int, list] = {}
    for i, spec in enumerate(job.parts):
        for c in spec.carve:
            w, h = artwork_size_mm(spec, c)
            radius = 0.5 * math.hypot(w, h) + tool_r + HEAD_ROOM_MARGIN_MM
            at = c.at if isinstance(c.at, str) or c.at is None else tuple(float(x) / spec.scale for x in c.at)
            room.setdefault(i, []).append(HeadRoomSpec(part=spec.label, at=at or "top", radius_mm=radius,
                                                       depth_mm=float(c.depth_mm)))
    return room


# -- moves between carvings ------------------------------------------------------------------------


def body_drop_mm(machine, theta_z: np.ndarray, theta_y: np.ndarray) -> np.ndarray:
    """How far the head's bodies reach below the tool tip at each (theta_z, theta_y), mm >= 0."""
    from hybridfab.gcode.head_collision import body_corners, head_bodies
    from hybridfab.kinematics import rotation

    corners = np.vstack([body_corners(b) for b in head_bodies(machine.subtractive.bodies)])
    R = rotation(np.atleast_1d(theta_z), np.atleast_1d(theta_y))
    z = np.einsum("nj,kj->nk", R[:, 2, :], corners)
    return np.maximum(-z.min(axis=1), 0.0)


def _turn(tip, a0, a1, offset, step_deg: float = TURN_STEP_DEG) -> np.ndarray:
    """Joints turning the head from angles a0 to a1 ((theta_z, theta_y) rad) with the tip held
    at ``tip``, in steps of at most ``step_deg`` (a0 excluded, a1 included)."""
    from hybridfab.kinematics import rotation

    span = max(abs(a1[0] - a0[0]), abs(a1[1] - a0[1]))
    n = max(int(math.ceil(math.degrees(span) / step_deg)), 1)
    f = np.arange(1, n + 1) / n
    tz = a0[0] + f * (a1[0] - a0[0])
    ty = a0[1] + f * (a1[1] - a0[1])
    xyz = np.asarray(tip, float)[None] - rotation(tz, ty) @ np.asarray(offset, float)
    return np.c_[xyz, tz, ty]


def _at(tip, tz, ty, offset) -> np.ndarray:
    from hybridfab.kinematics import rotation

    return np.r_[np.asarray(tip, float) - rotation(tz, ty)[0] @ np.asarray(offset, float), tz, ty]


def travel_joints(q0: np.ndarray, q1: np.ndarray, machine, top_mm: float,
                  clearance_mm: float = CLEARANCE_MM) -> np.ndarray:
    """Joints of the move from pose ``q0`` (where the last carving ended, its tool clear of the
    surface) to pose ``q1`` (where the next one starts), both (5,), q1 excluded: rise with the
    tool as it is until every body is ``clearance_mm`` above ``top_mm`` (the tallest printed
    part), turn the tool upright, travel at that height, turn to the next carving's axis, and
    descend (the move into q1). Rows after q0, none repeating the one before it."""
    from hybridfab.kinematics import fk

    off = machine.subtractive.tool_offset_mm
    (t0,), _ = fk(q0[None], off)
    (t1,), _ = fk(q1[None], off)
    a0, a1 = (float(q0[3]), float(q0[4])), (float(q1[3]), float(q1[4]))
    grid = np.linspace(0.0, 1.0, 19)
    drop0 = float(body_drop_mm(machine, np.full(19, a0[0]), a0[1] * grid).max())
    drop1 = float(body_drop_mm(machine, np.full(19, a1[0]), a1[1] * grid).max())
    z_up = top_mm + clearance_mm
    z = max(t0[2], t1[2], z_up + drop0, z_up + drop1)
    up0 = np.array([t0[0], t0[1], z])
    up1 = np.array([t1[0], t1[1], z])
    rows = [_at(up0, *a0, off)[None],                                  # rise, tool as it is
            _turn(up0, a0, (a0[0], 0.0), off),                         # tool upright
            _turn(up0, (a0[0], 0.0), (a1[0], 0.0), off),               # theta_z turned, upright
            _at(up1, a1[0], 0.0, off)[None],                           # travel
            _turn(up1, (a1[0], 0.0), a1, off)]                         # the next carving's axis
    q = np.vstack([np.asarray(q0, float)[None], *rows])
    keep = np.any(np.abs(np.diff(q, axis=0)) > 1e-9, axis=1)       # no row repeating the one before
    return q[1:][keep]


def _unwind_to(q: np.ndarray, theta_z: float) -> np.ndarray:
    """``q`` with theta_z shifted by the whole turns that bring its first row nearest ``theta_z``
    (a full turn of the C axis is the same pose)."""
    k = np.round((theta_z - q[0, 3]) / (2 * np.pi))
    out = q.copy()
    out[:, 3] += 2 * np.pi * k
    return out


# -- order ---------------------------------------------------------------------------------------


def order_carvings(carvings: list[Carving], start_xy, driver) -> tuple[list[int], dict]:
    """The carvings' order through the tsp stage: an open path from ``start_xy`` (where printing
    ended, machine frame) over the carvings, the cost of i -> j the XY distance from i's last
    pose to j's first (the moves between carvings travel at one height)."""
    from formulations.tsp import TourProblem

    n = len(carvings)
    if n == 1:
        return [0], {"solver": None, "note": "one carving"}
    entry = np.array([[*start_xy]] + [c.out.toolpath.tip[0, :2] for c in carvings])
    exit_ = np.array([[*start_xy]] + [c.out.toolpath.tip[-1, :2] for c in carvings])
    M = np.linalg.norm(exit_[:, None, :] - entry[None, :, :], axis=2)
    M[:, 0] = 0.0                          # the path ends anywhere: back to the start costs nothing
    np.fill_diagonal(M, 0.0)
    problem = TourProblem(matrix=M, closed=False, start=0, name="carving order")
    key = "tsp" if driver.enabled("tsp") else "order"
    res = driver.solve(key, problem, label="carving order (from where printing ended)")
    if not res.status.has_solution:
        raise UserError(f"the tsp stage found no order for the {n} carvings ({res.status.value}: "
                        f"{res.stop_reason}); set [solvers] tsp to another solver")
    tour = [int(t) for t in res.solution if int(t) != 0]
    listed = float(M[0, 1] + sum(M[i, i + 1] for i in range(1, n)))
    return [t - 1 for t in tour], {"solver": res.solver, "status": res.status.value, "travel_mm": res.objective,
                                   "listed_order_travel_mm": listed}


# -- programs ------------------------------------------------------------------------------------


def _header(c: Carving, machine) -> list[str]:
    j = c.job
    b_word, c_word = machine.subtractive.rotary_axes
    art = f"text {c.out.summary['text']!r}" if j.text else Path(j.image).name
    return [f"hybridfab plan: carving {c.name}, {art} on {c.part} copy {c.copy}, machine {machine.name}"
            .replace("(", "[").replace(")", "]"),
            f"{j.projection} projection, depth {j.depth_mm:g} mm, machine frame",
            f"joints: X Y Z of the carriage, {b_word} = theta_y and {c_word} = theta_z in degrees",
            f"rows 1..{c.travel_rows}: the move from where the previous step ended"]


def build_program(c: Carving, q_prev: np.ndarray, machine, top_mm: float) -> None:
    """Carving ``c``'s program: the move from ``q_prev`` (the previous carving's last pose, or
    the pose above where printing ended), then the carving; fills joints, tips, kinds, body."""
    from hybridfab.gcode.five_axis import GcodeSettings, write_gcode
    from hybridfab.kinematics import HeadGeometry, check_limits, fk

    sub = machine.subtractive
    q_carve = _unwind_to(c.out.joints, float(q_prev[3]))
    move = travel_joints(q_prev, q_carve[0], machine, top_mm)
    q = np.vstack([q_prev[None], move, q_carve])
    tips, _ = fk(q, sub.tool_offset_mm)
    n_move = 1 + len(move)
    kinds = ["clear"] * n_move + list(c.out.toolpath.kinds)
    b_word, c_word = sub.rotary_axes
    try:
        check_limits(q, HeadGeometry.from_machine(machine), names=("X", "Y", "Z", c_word, b_word), tip=tips)
    except UserError as exc:
        raise UserError(f"carving {c.name}: {exc}") from None
    settings = GcodeSettings(tuple(sub.rotary_axes), c.job.feed_mode, sub.feed_carve_mm_min,
                             sub.feed_plunge_mm_min, sub.spindle_rpm, sub.c_modulo)
    c.travel_rows = n_move
    c.joints, c.tips, c.kinds = q, tips, kinds
    c.body = write_gcode(q, tips, kinds, settings, _header(c, machine))


def head_check(c: Carving, text: str, machine, parts) -> dict:
    """The head's bodies against every placed part on the program as written; an unsafe program
    stops the plan with its line, body and part."""
    from hybridfab.gcode.head_collision import check_program
    from hybridfab.gcode.parser import parse_gcode

    res = check_program(parse_gcode(text), machine, parts, depth_mm=c.job.depth_mm)
    if res.contacts:
        k = res.contacts[0]
        where = ("the move from the previous carving" if k.line <= _last_travel_line(text, c.travel_rows)
                 else "the carving")
        more = f" ({len(res.contacts)} contacts in all)" if len(res.contacts) > 1 else ""
        raise UserError(f"carving {c.name}: unsafe program not written: line {k.line} ({where}): {k.message()}{more}; "
                        f"leave more room around {c.part} #{c.copy} ([layout] spacing_mm), carve elsewhere on it "
                        f"(another at), or make the carving smaller")
    return {"parts": len(res.parts), "samples": res.samples, "margin_mm": res.margin_mm,
            "cutting_end_mm": res.cutting_end_mm, "contacts": 0, "note": res.note}


def _last_travel_line(text: str, rows: int) -> int:
    """1-based line of the last motion row of the move from the previous carving."""
    seen = 0
    for i, line in enumerate(text.splitlines(), 1):
        if line.startswith(("G0 ", "G1 ")):
            seen += 1
            if seen == rows:
                return i
    return 0


def program_time_s(text: str, machine) -> float:
    """The estimator's time of a 5-axis program (G93 inverse-time feeds as commanded, rapids at
    the machine's limits), as ``hybridfab estimate`` gives it."""
    from hybridfab.gcode.estimate import estimate_parsed
    from hybridfab.gcode.parser import parse_gcode

    return float(estimate_parsed(parse_gcode(text), machine, use_file_limits=False).total_s)


def _strip_end(body: str) -> str:
    """A program's text without its end (M2): for joining into one program."""
    lines = body.rstrip("\n").splitlines()
    while lines and lines[-1].strip() in ("M2", "M30", "%"):
        lines.pop()
    return "\n".join(lines)


# -- the whole job -------------------------------------------------------------------------------


def _print_end(outcome, plate, offset) -> np.ndarray:
    """Where printing ended, in the subtractive machine frame: the last island of the last
    printed layer."""
    part, layer = outcome.schedule.sequence[-1]
    lay = plate.parts[part].layers[layer]
    isl = [i for i in lay.islands if i.paths]
    end = isl[-1].end if isl else np.array([0.0, 0.0, lay.z_mm])
    return np.asarray(end, float)[:3] + np.asarray(offset, float)


def run_hybrid(job, out_dir, *, compare: bool = False, quiet: bool = False, report=None,
               head_room: bool = True) -> dict:
    """``hybridfab plan`` on a job with carvings: the print plan, then the carvings; returns the
    plan.json dict with its ``hybrid`` entry. See the module doc for what is written.

    ``head_room``: lay the parts out with room for the head around every carving
    (:func:`carving_head_room`); False lays them out as a print-only plan (the head check of
    each program still refuses an unsafe one)."""
    from hybridfab.additive.plan import run_plan
    from hybridfab.driver import Driver
    from hybridfab.gcode.head_collision import load_placed_meshes
    from hybridfab.output import output_dir
    from hybridfab.progress import progress
    from hybridfab.subtractive.carve import write_path_csv

    machine = job.load_machine()
    hyb, note = hybrid_settings(machine)
    out = output_dir(out_dir)
    state: dict = {}
    room = carving_head_room(job, machine) if head_room else None
    data = run_plan(job, out, compare=compare, quiet=quiet, report=None, keep=state, head_room=room)
    layout, plate, outcome = state["layout"], state["plate"], state["outcome"]
    driver = state.get("driver") or Driver.for_job(job)
    plan_json = out / "plan.json"
    sub = machine.subtractive
    t0 = time.perf_counter()
    carvings = carvings_of(job, layout, plan_json)
    with progress("carving", total=len(carvings) + 1, quiet=quiet) as adv:
        for c in carvings:
            adv(0, f"carving {c.name}")
            try:
                c.out = carve_placed(c.job, plate.parts[c.part_index])
            except UserError as exc:
                raise UserError(f"carving {c.name}: {exc}") from None
            adv(1)
        adv(0, "order and head check")
        start = _print_end(outcome, plate, sub.frame_offset_mm)
        order, order_info = order_carvings(carvings, start[:2], driver)
        carvings = [carvings[k] for k in order]
        parts = load_placed_meshes(plan_json, sub.frame_offset_mm)
        top = max(float(p.vertices[:, 2].max()) for p in parts)
        z0 = top + CLEARANCE_MM + float(body_drop_mm(machine, np.zeros(1), np.zeros(1))[0])
        q_prev = _at(np.array([start[0], start[1], z0]), 0.0, 0.0, sub.tool_offset_mm)
        switch = hyb.switch_code("to_subtractive", sub.spindle_rpm) if hyb.controller == "one" else ""
        for k, c in enumerate(carvings):
            build_program(c, q_prev, machine, top)
            c.gcode = (switch + "\n" + c.body) if (k == 0 and switch) else c.body
            c.head_check = head_check(c, c.gcode, machine, parts)
            c.time_s = program_time_s(c.body, machine)
            q_prev = c.joints[-1]
        adv(1)
    carve_dir = output_dir(out / "carve")
    for c in carvings:
        c.file = f"carve/{c.name}.ngc"
        (carve_dir / f"{c.name}.ngc").write_text(c.gcode)
        write_path_csv(carve_dir / f"{c.name}.path.csv", c.out.toolpath)
    run = run_list(data, carvings, machine, hyb)
    (out / "run.json").write_text(json.dumps(run, indent=1))
    if hyb.controller == "one":
        (out / "hybrid.gcode").write_text(joined_program((out / "plate.gcode").read_text(), carvings, hyb, machine))
    data["hybrid"] = hybrid_entry(data, carvings, run, hyb, order_info, note, time.perf_counter() - t0,
                                  sub.frame_offset_mm)
    if note:
        data.setdefault("warnings", []).append(note)
    data["run_log"] = driver.to_dict()
    from hybridfab.additive.plan import _json_default

    plan_json.write_text(json.dumps(data, indent=1, default=_json_default))
    if report is not None:
        report(out / "report.html", data, outcome, plate, machine, state["footprints"], state["names"], layout)
    return data


def run_list(data: dict, carvings: list[Carving], machine, hyb) -> dict:
    """``run.json``: the programs in order with their head, DNC protocol, expected time and the
    manual step before each (a head change when each head has its own controller)."""
    programs = [{"name": "plate", "file": "plate.gcode", "head": "additive", "protocol": machine.dnc.protocol,
                 "expected_s": float(data["total_time_s"]), "manual_step": None}]
    for k, c in enumerate(carvings):
        step = hyb.manual_to_subtractive if (k == 0 and hyb.controller == "separate") else None
        programs.append({"name": c.name, "file": c.file, "head": "subtractive", "protocol": hyb.subtractive_protocol or machine.dnc.protocol,
                         "expected_s": c.time_s, "manual_step": step})
    switches = sum(1 for a, b in zip(programs, programs[1:]) if a["head"] != b["head"])
    total = sum(p["expected_s"] for p in programs) + switches * hyb.switch_s
    return {"version": 1, "machine": machine.name, "controller": hyb.controller, "programs": programs,
            "switches": switches, "switch_s": hyb.switch_s, "total_s": total}


def plate_for_joining(plate_gcode: str, machine) -> str:
    """The plate's program without the profile's end code (``[gcode] end``: on hybrid-gantry it
    switches the motors off, which would lose the position the carvings rely on); the head
    switch follows it instead."""
    text = plate_gcode.rstrip("\n")
    end = machine.gcode.end.strip("\n")
    if end.strip() and text.endswith(end):
        text = text[: len(text) - len(end)].rstrip("\n")
    return text


def joined_program(plate_gcode: str, carvings: list[Carving], hyb, machine) -> str:
    """The whole job as one program (one controller runs both heads): the plate (without its end
    code), the switch to the subtractive head, every carving in order (each without its program
    end), the end."""
    sub = machine.subtractive
    parts = [plate_for_joining(plate_gcode, machine), hyb.switch_code("to_subtractive", sub.spindle_rpm)]
    parts += [f"(--- {c.name} ---)\n" + _strip_end(c.body) for c in carvings]
    parts.append("M5\nM2")
    return "\n".join(parts) + "\n"


def _trace(c: Carving, offset, max_points: int = 300) -> list:
    """The carved points' XY in the bed frame, thinned to at most ``max_points`` (NaN rows
    between strokes), for the report's plan view."""
    tp = c.out.toolpath
    xy = np.where(tp.carve[:, None], tp.tip[:, :2] - np.asarray(offset, float)[:2], np.nan)
    step = max(int(math.ceil(len(xy) / max_points)), 1)
    keep = np.zeros(len(xy), bool)
    keep[::step] = True
    keep |= ~tp.carve | np.r_[~tp.carve[1:], True] | np.r_[True, ~tp.carve[:-1]]   # stroke ends
    return [None if not np.isfinite(p[0]) else [round(float(p[0]), 3), round(float(p[1]), 3)] for p in xy[keep]]


def hybrid_entry(data: dict, carvings: list[Carving], run: dict, hyb, order_info: dict, note, wall_s: float,
                 offset=(0.0, 0.0, 0.0)) -> dict:
    carve_s = float(sum(c.time_s for c in carvings))
    switch_s = run["switches"] * hyb.switch_s
    rows = []
    for c in carvings:
        s = c.out.summary
        rows.append({"name": c.name, "part": c.part, "copy": c.copy, "index": c.index, "file": c.file,
                     "path_csv": c.file.replace(".ngc", ".path.csv"), "time_s": c.time_s,
                     "depth_mm": c.job.depth_mm, "text": s.get("text"),
                     "image": None if c.job.text else c.job.image,
                     "carve_length_mm": s["carve_length_mm"], "points": s["point_count"],
                     "travel_rows": c.travel_rows, "start_tip_mm": c.tips[0].tolist(),
                     "first_cut_tip_mm": c.out.toolpath.tip[0].tolist(), "end_tip_mm": c.tips[-1].tolist(),
                     "head_check": c.head_check, "depth": s.get("depth"),
                     "trace_xy": _trace(c, offset),
                     "placement": s.get("placement")})
    return {"controller": hyb.controller, "print_s": float(data["total_time_s"]), "switch_s": switch_s,
            "carve_s": carve_s, "total_s": float(data["total_time_s"]) + switch_s + carve_s,
            "switches": run["switches"], "order": order_info, "carvings": rows,
            "files": {"run": "run.json", "hybrid_gcode": "hybrid.gcode" if hyb.controller == "one" else None},
            "note": note, "wall_time_s": wall_s}


def timeline_lines(h: dict) -> list[str]:
    """The job's timeline in a few lines (the plan summary)."""
    out = [f"hybrid job: print {h['print_s'] / 60:.2f} min, {h['switches']} head switch"
           f"{'es' if h['switches'] != 1 else ''} {h['switch_s'] / 60:.2f} min, {len(h['carvings'])} carving"
           f"{'s' if len(h['carvings']) != 1 else ''} {h['carve_s'] / 60:.2f} min, total {h['total_s'] / 60:.2f} min"]
    t = h["print_s"] + h["switch_s"]
    shown = h["carvings"][:6]
    for c in shown:
        out.append(f"  {t / 60:8.2f} min  {c['name']:<20} {c['time_s'] / 60:6.2f} min  {c['file']}")
        t += c["time_s"]
    if len(h["carvings"]) > len(shown):
        out.append(f"  ... {len(h['carvings']) - len(shown)} more carvings in plan.json")
    checked = [c["head_check"] for c in h["carvings"]]
    if checked:
        out.append(f"head check: {len(checked)} program{'s' if len(checked) != 1 else ''} against "
                   f"{checked[0]['parts']} placed part{'s' if checked[0]['parts'] != 1 else ''} "
                   f"(tool, holder, spindle; {sum(c['samples'] for c in checked)} samples): no contact")
    depths = [c["depth"] for c in h["carvings"] if c.get("depth")]
    if depths:
        def share(key):
            n = sum(d[key]["count"] for d in depths if d.get(key))
            w = sum((d[key]["within"] or 0.0) * d[key]["count"] for d in depths if d.get(key))
            return w / n if n else float("nan")
        out.append(f"groove depth along the tool axis, against the printed beads: {share('as_printed'):.1%} of "
                   f"carve points within 0.05 mm of the requested depth (mapped onto the STL: {share('stl'):.1%})")
    o = h.get("order") or {}
    if o.get("solver"):
        out.append(f"carving order: {o['solver']} ({o['status']}), travel {o['travel_mm']:.0f} mm "
                   f"(listed order {o['listed_order_travel_mm']:.0f} mm)")
    return out


__all__ = ["CLEARANCE_MM", "Carving", "body_drop_mm", "artwork_size_mm", "carve_placed", "carving_head_room",
           "carvings_of", "has_carvings", "hybrid_settings", "joined_program", "order_carvings", "run_hybrid",
           "run_list", "timeline_lines", "travel_joints"]

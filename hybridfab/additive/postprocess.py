"""Post-processing G-code in place, as PrusaSlicer, OrcaSlicer and SuperSlicer call a script.

The slicers' contract: each line of "Post-processing scripts" is run as a shell command with the
G-code's path added as the last argument (a temporary copy named ``*.gcode.pp`` when exporting
from the GUI, the output file itself from the command line). The script rewrites that file in
place and exits 0; a non-zero exit aborts the export and shows stderr. The print settings are in
the environment as ``SLIC3R_<KEY>`` (``SLIC3R_BED_SHAPE``, ``SLIC3R_EXTRUDER_CLEARANCE_RADIUS``,
...; per-extruder values are comma-separated).

:func:`postprocess_file` re-sequences a multi-part plate by band or sequential strategy (the
same import, safe moves, writer and verifier as ``hybridfab resequence``) and replaces the file
only when the new plan is verified, extrudes the same filament part by part and is faster;
otherwise the file stays as it is and the outcome says why.
"""

from __future__ import annotations

import dataclasses
import os
import re
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from hybridfab.errors import UserError
from hybridfab.machine import HeadBox, Machine

#: PrusaSlicer's gcode_flavor values that map onto our flavours (others keep the profile's)
_FLAVORS = {"marlin": "marlin", "marlin2": "marlin", "klipper": "klipper", "reprapfirmware": "reprap"}
STRATEGIES = ("auto", "band", "sequential")
#: extrusion totals may differ by the writer's rounding of E words (5 decimals), no more
_E_TOL_MM = 1e-3


class NotImprovable(Exception):
    """The plate cannot be improved safely; the message says why (the file is left alone)."""


@dataclass
class PostprocessOutcome:
    changed: bool
    message: str                         # one line: what was done, or why nothing was
    header: list[str] = field(default_factory=list)
    settings: list[str] = field(default_factory=list)   # the SLIC3R_* values that were used
    numbers: dict = field(default_factory=dict)


def _first_number(env: dict, key: str) -> float | None:
    raw = env.get(key)
    if raw is None or not raw.strip():
        return None
    try:
        v = float(raw.split(",")[0].strip().rstrip("%"))
    except ValueError:
        raise UserError(f"{key}={raw!r} is not a number") from None
    if not np.isfinite(v):
        raise UserError(f"{key}={raw!r} is not a finite number")
    return v


def parse_bed_shape(raw: str) -> tuple[float, float]:
    """``"0x0,250x0,250x210,0x210"`` -> (250, 210). Only a rectangle with its front-left corner at
    the origin maps onto the profile's bed frame; anything else raises :class:`NotImprovable`."""
    try:
        pts = np.array([[float(c) for c in p.split("x")] for p in raw.split(",") if p.strip()])
    except ValueError:
        raise UserError(f"SLIC3R_BED_SHAPE={raw!r} is not a list of XxY points") from None
    if pts.ndim != 2 or pts.shape[1] != 2 or len(pts) < 3:
        raise UserError(f"SLIC3R_BED_SHAPE={raw!r} is not a list of XxY points")
    xs, ys = np.unique(pts[:, 0]), np.unique(pts[:, 1])
    if len(pts) != 4 or len(xs) != 2 or len(ys) != 2:
        raise NotImprovable(f"the bed shape {raw} is not a rectangle (a circular or custom bed is "
                            "not supported)")
    if xs[0] != 0 or ys[0] != 0:
        raise NotImprovable(f"the bed shape {raw} does not start at 0x0 (an offset origin is not "
                            "supported)")
    return float(xs[1]), float(ys[1])


def _profile_clearance(machine: Machine) -> tuple[float | None, float]:
    """(radius, height) of the profile's head in PrusaSlicer's terms: the largest XY reach of a
    box starting at the tip, and the height of the lowest box that spans X."""
    reach = [max(abs(b.x_min_mm), abs(b.x_max_mm), abs(b.y_min_mm), abs(b.y_max_mm))
             for b in machine.head.boxes if not b.spans_x and b.z_min_mm == 0]
    return (max(reach) if reach else None), machine.gantry_clearance_mm


def machine_from_slicer(machine: Machine, env: dict) -> tuple[Machine, list[str], dict]:
    """The profile with the slicer's bed, print height, head clearance and flavour where the
    environment has them. Returns (machine, the settings used, move overrides)."""
    used: list[str] = []
    bed, axes, head, gcode, motion = machine.bed, machine.axes, machine.head, machine.gcode, machine.motion
    if env.get("SLIC3R_BED_SHAPE"):
        x, y = parse_bed_shape(env["SLIC3R_BED_SHAPE"])
        bed = dataclasses.replace(bed, x_mm=x, y_mm=y)
        axes = dataclasses.replace(axes, x_max_mm=x, y_max_mm=y)
        used.append(f"bed {x:g} x {y:g} mm")
    height = _first_number(env, "SLIC3R_MAX_PRINT_HEIGHT")
    if height is not None and height > 0:
        bed = dataclasses.replace(bed, z_mm=height)
        axes = dataclasses.replace(axes, z_max_mm=height)
        used.append(f"max print height {height:g} mm")
    radius = _first_number(env, "SLIC3R_EXTRUDER_CLEARANCE_RADIUS")
    clear_h = _first_number(env, "SLIC3R_EXTRUDER_CLEARANCE_HEIGHT")
    if radius is not None or clear_h is not None:
        r0, h0 = _profile_clearance(machine)
        r = radius if radius is not None else r0
        h = clear_h if clear_h is not None else h0
        if r is None or r <= 0 or not np.isfinite(h) or h <= 0:
            raise NotImprovable(f"the extruder clearance (radius {r}, height {h}) leaves no room "
                                "to check collisions")
        # PrusaSlicer's model of the head: a cylinder of the clearance radius around the nozzle
        # from the tip up, and the X gantry from the clearance height up; the boxes bound both
        head = dataclasses.replace(head, boxes=(
            HeadBox("extruder", 0.0, -r, r, -r, r),
            HeadBox("gantry", h, y_min_mm=-r, y_max_mm=r, spans_x=True)))
        used.append(f"extruder clearance radius {r:g} mm, height {h:g} mm")
    flavor = _FLAVORS.get(env.get("SLIC3R_GCODE_FLAVOR", "").strip().lower())
    if flavor:
        gcode = dataclasses.replace(gcode, flavor=flavor)
        used.append(f"flavour {flavor}")
    moves = {}
    for key, name in (("SLIC3R_TRAVEL_SPEED", "travel_speed_mm_s"), ("SLIC3R_RETRACT_LENGTH", "retract_mm"),
                      ("SLIC3R_RETRACT_SPEED", "retract_speed_mm_s")):
        v = _first_number(env, key)
        if v is not None and v > 0:
            moves[name] = v
            used.append(f"{key[7:].lower()} {v:g}")
    if "travel_speed_mm_s" in moves:
        motion = dataclasses.replace(motion, travel_speed_mm_s=moves["travel_speed_mm_s"])
    m = dataclasses.replace(machine, bed=bed, axes=axes, head=head, gcode=gcode, motion=motion)
    return m, used, moves


def _extruded_by_part(parsed) -> dict[str, float]:
    """Filament pushed while printing, per object label (mm of filament)."""
    from hybridfab.gcode.moves import Kind

    m = parsed.moves
    names = [o.base_name for o in parsed.objects]
    out: dict[str, float] = {}
    pr = (m.kind == Kind.PRINT) & (m.de > 0)
    for k in np.unique(m.part[pr]):
        key = names[int(k)] if 0 <= k < len(names) else "(unlabelled)"
        out[key] = out.get(key, 0.0) + float(m.de[pr & (m.part == k)].sum())
    return out


_M73 = re.compile(r"^M73\s+([PQ])(\d+)\s+([RS])(\d+)\s*(;.*)?$", re.I)


def retime_progress(text: str, parsed, estimate) -> tuple[str, int]:
    """Rewrite PrusaSlicer's ``M73 P<percent> R<minutes left>`` progress lines (and the silent
    mode's ``M73 Q S``) from our estimate of the re-ordered file: they travel with their blocks,
    so the slicer's values would jump back and forth. Returns (text, lines rewritten)."""
    lines = text.split("\n")
    if not any(ln.startswith(("M73", "m73")) for ln in lines):
        return text, 0
    m = parsed.moves
    total = float(estimate.total_s)
    done = np.cumsum(np.asarray(estimate.row_time_s, dtype=float))
    line_of_row = np.asarray(m.line, dtype=np.int64)        # 1-based source line of every row
    n = 0
    for i, ln in enumerate(lines):
        hit = _M73.match(ln.strip())
        if not hit:
            continue
        k = int(np.searchsorted(line_of_row, i + 1, side="left"))  # rows before this line have run
        elapsed = float(done[k - 1]) if k > 0 else 0.0
        pct = int(min(100, max(0, np.floor(100.0 * elapsed / total)))) if total > 0 else 100
        left = int(max(0, np.ceil((total - elapsed) / 60.0)))
        lines[i] = f"M73 {hit.group(1).upper()}{pct} {hit.group(3).upper()}{left}"
        n += 1
    return "\n".join(lines), n


def _write_atomic(path: Path, text: str) -> None:
    """Replace ``path`` by ``text``: a temporary file in the same folder, then a rename."""
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w", newline="") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        try:
            os.chmod(tmp, path.stat().st_mode & 0o7777)
        except OSError:
            pass
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def plan_postprocess(path: Path, machine: Machine, strategy: str, env: dict, check_cancel: int = 0):
    """Plan the file's plate; returns (outcome, new text or None). Raises UserError for errors."""
    from hybridfab.additive.gcode_import import import_gcode
    from hybridfab.additive.plan import StrategyImpossible, move_settings, plan_plate
    from hybridfab.config.plan import PlanSettings
    from hybridfab.gcode.estimate import estimate_parsed
    from hybridfab.gcode.parser import parse_gcode
    from hybridfab.gcode.plan_writer import slicer_states

    if strategy not in STRATEGIES:
        raise UserError(f"unknown strategy {strategy!r}; use one of {', '.join(STRATEGIES)}")
    try:
        machine, used, moves = machine_from_slicer(machine, env)
    except NotImprovable as exc:
        return PostprocessOutcome(False, f"file left unchanged: {exc}"), None
    original = path.read_text(errors="replace")
    parsed0 = parse_gcode(original)
    plate = import_gcode(parsed0)
    states = slicer_states(plate)      # by layer object: still right after parts are left out
    printed = [p for p in plate.parts if p.extruded_mm > 0]
    if len(printed) < 2:
        return PostprocessOutcome(False, f"file left unchanged: {len(printed)} printed part(s), nothing "
                                  "to re-sequence", settings=used), None
    plate.parts = printed
    plate.sequence = None
    names = [p.name for p in plate.parts]
    footprints = [p.footprint() for p in plate.parts]
    heights = [p.height_mm for p in plate.parts]
    plan = PlanSettings(flavor=machine.gcode.flavor)
    ms = dataclasses.replace(move_settings(plan, None, machine), **moves)
    allowed = ("band", "sequential")
    try:
        outcome = plan_plate(plate, machine, footprints, names, heights, plan, ms, requested=strategy,
                             allowed=allowed, states=states)
    except StrategyImpossible as exc:
        return PostprocessOutcome(False, f"file left unchanged: {exc}", settings=used), None
    s, verdict = outcome.schedule, outcome.verdict
    if verdict is None or not verdict.ok:
        first = str(verdict.violations[0]) if verdict is not None and verdict.violations else "not run"
        return PostprocessOutcome(False, f"file left unchanged: the verifier rejected the {s.label} plan "
                                  f"({verdict.summary() if verdict else 'no verdict'}; first: {first})",
                                  settings=used), None
    parsed1 = parse_gcode(outcome.gcode)
    before, after = _extruded_by_part(parsed0), _extruded_by_part(parsed1)
    e0, e1 = sum(before.values()), sum(after.values())
    if abs(e0 - e1) > _E_TOL_MM * max(1, len(before)):
        return PostprocessOutcome(False, f"file left unchanged: the {s.label} plan extrudes {e1:.3f} mm of "
                                  f"filament, the slicer's file {e0:.3f} mm", settings=used), None
    t0 = estimate_parsed(parsed0, machine, use_file_limits=True)
    t1 = estimate_parsed(parsed1, machine, use_file_limits=True)
    numbers = {"strategy": s.label, "transitions_before": t0.transitions, "transitions_after": t1.transitions,
               "transition_s_before": t0.transition_s, "transition_s_after": t1.transition_s,
               "total_s_before": t0.total_s, "total_s_after": t1.total_s,
               "extruded_mm_before": e0, "extruded_mm_after": e1}
    if t1.total_s >= t0.total_s:
        return PostprocessOutcome(False, f"file left unchanged: the {s.label} plan is not faster "
                                  f"(estimated {t1.total_s / 60:.2f} min against {t0.total_s / 60:.2f} min)",
                                  settings=used, numbers=numbers), None
    cancel_line = []
    if check_cancel > 0:
        from hybridfab.gcode.exclude import check_exclusions
        from hybridfab.gcode.verify import PartFootprint

        parts = [PartFootprint(n, np.asarray(f.exterior.coords)[:-1]) for n, f in zip(names, footprints)
                 if not f.is_empty and f.geom_type == "Polygon"]
        checks = check_exclusions(outcome.gcode, machine, parts, max_parts=min(check_cancel, len(names)))
        failed = [c for c in checks if not c.ok]
        if failed:
            c = failed[0]
            return PostprocessOutcome(False, f"file left unchanged: with {', '.join(c.cancelled)} cancelled the "
                                      f"rest fails the verifier ({c.verdict.summary()})", settings=used,
                                      numbers=numbers), None
        cancel_line = [f"cancel-object check: {len(checks)} sets of up to {check_cancel} parts cancelled, "
                       "the rest verified each time"]
    header = [
        f"hybridfab postprocess: {s.label} plan ({outcome.reason})",
        f"inter-part transitions: {t1.transitions} in {t1.transition_s:.1f} s "
        f"(the slicer's file: {t0.transitions} in {t0.transition_s:.1f} s)",
        f"estimated total: {t1.total_s / 60:.2f} min (the slicer's file: {t0.total_s / 60:.2f} min)",
        f"filament extruded: {e1:.3f} mm (the slicer's file: {e0:.3f} mm)",
        f"verifier: {verdict.summary()}",
        *cancel_line,
        f"settings from the slicer: {', '.join(used) or 'none (machine profile ' + machine.name + ')'}",
    ]
    body, retimed = retime_progress(outcome.gcode, parsed1, t1)
    if retimed:
        header.append(f"progress (M73): {retimed} lines re-timed for the new order")
    text = "".join(f"; {h}\n" for h in header) + body
    msg = (f"{s.label}: {t0.transitions} -> {t1.transitions} inter-part transitions, "
           f"{t0.total_s / 60:.2f} -> {t1.total_s / 60:.2f} min, verified")
    return PostprocessOutcome(True, msg, header, used, numbers), text


def postprocess_file(path, machine: Machine, *, strategy: str = "auto", env: dict | None = None,
                     check_cancel: int = 0) -> PostprocessOutcome:
    """Re-sequence the G-code at ``path`` in place (atomically) when that is safe and faster."""
    p = Path(path)
    if not p.is_file():
        raise UserError(f"G-code file {str(p)!r} not found")
    outcome, text = plan_postprocess(p, machine, strategy, dict(os.environ) if env is None else env,
                                     check_cancel)
    if text is not None:
        _write_atomic(p, text)
    return outcome


__all__ = ["NotImprovable", "PostprocessOutcome", "machine_from_slicer", "parse_bed_shape", "postprocess_file"]

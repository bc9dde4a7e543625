"""The verifier's checks: each reads a parsed file and appends violations (:class:`Violation`) to ``out``.

``check_limits`` (soft limits, extrusion inside the bed), ``check_extrusion`` (retraction balance,
cross-section, retraction length) and ``check_collisions`` (head boxes and nozzle against the
height map of :mod:`hybridfab.gcode.heightmap`). ``verifier`` is the
:class:`~hybridfab.gcode.verify.Verifier` whose options they use.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from hybridfab.gcode.heightmap import MAX_PER_MOVE, _blocks, _Dilations, _Grid
from hybridfab.gcode.moves import Kind, ParsedGCode
from hybridfab.machine import HeadBox

if TYPE_CHECKING:
    from hybridfab.gcode.verify import PartFootprint, Verdict, Verifier

#: tolerances of the checks (mm)
LIMIT_TOL_MM = 1e-3
HEIGHT_TOL_MM = 1e-3


@dataclass(frozen=True)
class Violation:
    line: int
    kind: str
    message: str

    def __str__(self) -> str:
        return f"line {self.line}: {self.kind}: {self.message}"


def check_limits(verifier: Verifier, parsed: ParsedGCode, out: list[Violation]) -> None:
    m = parsed.moves
    motion = m.kind != Kind.OTHER
    names = "XYZ"
    for axis, (lo, hi) in enumerate(verifier.machine.limits):
        v = m.end[:, axis]
        bad = motion & ((v < lo - LIMIT_TOL_MM) | (v > hi + LIMIT_TOL_MM))
        for r in np.flatnonzero(bad)[: verifier.max_violations]:
            out.append(Violation(int(m.line[r]), "soft_limit",
                                 f"{names[axis]}={v[r]:.3f} outside the machine's "
                                 f"{names[axis]} travel [{lo:g}, {hi:g}] mm"))
    bed = verifier.machine.bed
    pr = m.kind == Kind.PRINT
    for pts in (m.start, m.end):
        bad = pr & ((pts[:, 0] < -LIMIT_TOL_MM) | (pts[:, 0] > bed.x_mm + LIMIT_TOL_MM) |
                    (pts[:, 1] < -LIMIT_TOL_MM) | (pts[:, 1] > bed.y_mm + LIMIT_TOL_MM))
        for r in np.flatnonzero(bad)[: verifier.max_violations]:
            out.append(Violation(int(m.line[r]), "outside_bed",
                                 f"extrusion at X{pts[r, 0]:.3f} Y{pts[r, 1]:.3f} is off the "
                                 f"{bed.x_mm:g} x {bed.y_mm:g} mm bed"))

def check_extrusion(verifier: Verifier, parsed: ParsedGCode, out: list[Violation]) -> None:
    m = parsed.moves
    d = verifier.machine.extrusion
    fil_area = math.pi * (d.filament_diameter_mm / 2) ** 2
    max_area = verifier.max_area_factor * d.nozzle_diameter_mm ** 2
    pr = m.kind == Kind.PRINT
    length = m.length_mm
    with np.errstate(divide="ignore", invalid="ignore"):
        area = np.where(pr & (length > 1e-6), m.de * fil_area / length, 0.0)
    for r in np.flatnonzero(area > max_area)[: verifier.max_violations]:
        out.append(Violation(int(m.line[r]), "extrusion",
                             f"bead cross-section {area[r]:.3f} mm² exceeds {max_area:.3f} mm² "
                             f"({verifier.max_area_factor:g} x nozzle²): over-extrusion"))
    for r in np.flatnonzero(m.de < -verifier.max_retract_mm)[: verifier.max_violations]:
        out.append(Violation(int(m.line[r]), "extrusion",
                             f"retraction of {-m.de[r]:.2f} mm in one move "
                             f"(> {verifier.max_retract_mm:g} mm)"))
    # retraction state: negative E on non-print rows must be restored before printing
    # (only the first printing row after a run of non-printing rows can be reached retracted)
    rows = np.flatnonzero((m.de != 0) & (m.kind != Kind.OTHER))
    is_print = m.kind[rows] == Kind.PRINT
    des, lines = m.de[rows].tolist(), m.line[rows]
    pending, last = 0.0, -2
    checks = []
    for t in np.flatnonzero(~is_print).tolist():
        if t != last + 1:              # printing rows lie between: the first one checks
            if last >= 0:
                checks.append((last + 1, pending))
            pending = 0.0
        pending = max(pending - des[t], 0.0)  # over-priming is not a collision risk
        last = t
    if last >= 0 and last + 1 < len(rows):
        checks.append((last + 1, pending))
    for t, pend in checks:
        if pend > 0.05:
            out.append(Violation(int(lines[t]), "extrusion",
                                 f"printing while retracted by {pend:.2f} mm "
                                 f"(retract not balanced by an unretract)"))
            if len(out) > 4 * verifier.max_violations:
                return

def check_collisions(verifier: Verifier, parsed: ParsedGCode, parts: list[PartFootprint] | None,
                out: list[Violation], verdict: Verdict) -> None:
    from hybridfab.gcode import _verify_kernels as kern

    m = parsed.moves
    grid = _Grid(verifier.machine, verifier.cell_mm)
    names = [o.name for o in parsed.objects]
    part_masks = _part_masks(grid, parts, names) if parts else {}
    blocks = _blocks(parsed)
    verdict.blocks = int(blocks[-1] + 1) if len(blocks) else 0
    boxes = list(verifier.machine.head.boxes)
    tip = HeadBox(name="nozzle tip", z_min_mm=0.0)
    start, end = np.ascontiguousarray(m.start, dtype=float), np.ascontiguousarray(m.end, dtype=float)
    part_of = np.ascontiguousarray(m.part, dtype=np.int32)
    motion = (m.kind != Kind.OTHER) & (np.linalg.norm(end - start, axis=1) > 0)
    is_print = m.kind == Kind.PRINT
    zlow_all = np.minimum(start[:, 2], end[:, 2])
    step = verifier.cell_mm / 2
    bounds = np.flatnonzero(np.diff(blocks)) + 1
    starts = np.r_[0, bounds]
    # per block: its motion rows, its lowest motion and its printing rows, as slices of two lists
    motion_rows = np.flatnonzero(motion)
    print_rows = np.flatnonzero(is_print)
    mot_cut = np.searchsorted(motion_rows, np.r_[starts, len(m)])
    pr_cut = np.searchsorted(print_rows, np.r_[starts, len(m)])
    zlow_min = np.full(len(starts), np.inf)
    has = mot_cut[1:] > mot_cut[:-1]
    if motion_rows.size:
        zlow_min[has] = np.minimum.reduceat(zlow_all[motion_rows], mot_cut[:-1][has])
    pr_top = np.full(len(starts), -np.inf)
    has_pr = pr_cut[1:] > pr_cut[:-1]
    if print_rows.size:
        pr_top[has_pr] = np.maximum.reduceat(end[print_rows, 2], pr_cut[:-1][has_pr])
    dilations = _Dilations(grid)
    lowest_box = min([0.0] + [bx.z_min_mm for bx in boxes])
    hmax = 0.0
    reported: set[int] = set()
    hits_pos = np.empty(0, dtype=np.int64)
    hits_pts = np.empty((0, 4))
    for b_i in range(len(starts)):
        sel = motion_rows[mot_cut[b_i]:mot_cut[b_i + 1]]
        if len(sel) and hmax > 0 and zlow_min[b_i] + lowest_box < hmax:
            zlow = zlow_all[sel]
            for box in [tip] + boxes:
                if not zlow_min[b_i] + box.z_min_mm < hmax - HEIGHT_TOL_MM:
                    continue
                cand = sel[zlow + box.z_min_mm < hmax - HEIGHT_TOL_MM]
                dmap = grid.h if box is tip else dilations.get(box)
                if dmap.ndim == 1:
                    dmap = dmap.reshape(-1, 1)
                if len(hits_pos) < len(cand):
                    hits_pos = np.empty(len(cand), dtype=np.int64)
                    hits_pts = np.empty((len(cand), 4))
                nh = kern.first_hits(start, end, cand, step, MAX_PER_MOVE, dmap, box.spans_x, grid.x0,
                                     grid.y0, grid.cell, box.z_min_mm, HEIGHT_TOL_MM, hits_pos, hits_pts)
                for ri, (x, y, z, under) in zip(hits_pos[:nh].tolist(), hits_pts[:nh].tolist()):
                    r = int(cand[ri])
                    if r in reported:
                        continue
                    reported.add(r)
                    owner = _owner_name(grid, box, (x, y), z, names, parts)
                    kind = "travel_through_part" if box is tip else "head_collision"
                    what = "the nozzle" if box is tip else f"head box {box.name!r} " \
                        f"({box.z_min_mm:g} mm above the tip)"
                    out.append(Violation(int(m.line[r]), kind,
                                         f"{what} at X{x:.1f} Y{y:.1f} Z{z:.2f} "
                                         f"passes over printed material {under:.2f} mm high"
                                         f"{owner}"))
                    if len(out) >= 4 * verifier.max_violations:
                        verdict.truncated = True
                        return
        pr = print_rows[pr_cut[b_i]:pr_cut[b_i + 1]]
        if len(pr):
            # one block prints one part (a block ends where the part changes)
            grid.raise_moves(start, end, pr, step, part_of)
            p = int(part_of[pr[0]])
            mask = part_masks.get(p)
            if mask is not None:
                grid.raise_footprint(mask[0], mask[1], mask[2], float(pr_top[b_i]), p)
            hmax = grid.hmax
    verdict.max_height_mm = hmax

def _part_masks(grid: _Grid, parts: list[PartFootprint], names: list[str]) -> dict[int, tuple]:
    """{object index: (mask of the footprint's cells over its bounding box, first row, first column)}."""
    from matplotlib.path import Path as MplPath

    ys = grid.y0 + (np.arange(grid.ny) + 0.5) * grid.cell
    xs = grid.x0 + (np.arange(grid.nx) + 0.5) * grid.cell
    masks = {}
    for fp in parts:
        idx = _match_label(fp.name, names)
        if idx is None:
            continue
        # only the cell centres inside the polygon's bounding box can be inside the polygon
        lo, hi = fp.polygon.min(axis=0), fp.polygon.max(axis=0)
        x0, x1 = np.searchsorted(xs, lo[0], "left"), np.searchsorted(xs, hi[0], "right")
        y0, y1 = np.searchsorted(ys, lo[1], "left"), np.searchsorted(ys, hi[1], "right")
        if x1 <= x0 or y1 <= y0:
            continue
        cx, cy = np.meshgrid(xs[x0:x1], ys[y0:y1])
        inside = MplPath(fp.polygon).contains_points(np.c_[cx.ravel(), cy.ravel()]).reshape(y1 - y0, x1 - x0)
        if inside.any():
            masks[idx] = (inside, int(y0), int(x0))
    return masks

def _owner_name(grid: _Grid, box: HeadBox, xy, z, names, parts) -> str:
    ya, yb = grid.window(box.y_min_mm, box.y_max_mm)
    iy, ix = grid.cells(np.asarray([xy]))
    iy, ix = int(iy[0]), int(ix[0])
    y0, y1 = max(iy + ya, 0), min(iy + yb + 1, grid.ny)
    if box.spans_x:
        x0, x1 = 0, grid.nx
    else:
        xa, xb = grid.window(box.x_min_mm, box.x_max_mm)
        x0, x1 = max(ix + xa, 0), min(ix + xb + 1, grid.nx)
    win = grid.h[y0:y1, x0:x1]
    if not win.size:
        return ""
    j = np.unravel_index(np.argmax(win), win.shape)
    p = int(grid.owner[y0 + j[0], x0 + j[1]])
    if 0 <= p < len(names):
        return f" (part {names[p]!r})"
    return ""


def _match_label(name: str, labels: list[str]) -> int | None:
    """Index of the G-code object label that names the plan's part ``name``."""
    if name in labels:
        return labels.index(name)
    for i, lab in enumerate(labels):
        base = lab.rsplit(" id:", 1)[0]
        if base == name or lab.replace(" ", "_") == name.replace(" ", "_"):
            return i
    return None

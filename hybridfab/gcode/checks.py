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

from hybridfab.gcode.heightmap import _blocks, _Dilations, _Grid, _samples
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
    m = parsed.moves
    grid = _Grid(verifier.machine, verifier.cell_mm)
    names = [o.name for o in parsed.objects]
    part_masks = _part_masks(grid, parts, names) if parts else {}
    blocks = _blocks(parsed)
    verdict.blocks = int(blocks[-1] + 1) if len(blocks) else 0
    boxes = list(verifier.machine.head.boxes)
    tip = HeadBox(name="nozzle tip", z_min_mm=0.0)
    motion = (m.kind != Kind.OTHER) & (np.linalg.norm(m.end - m.start, axis=1) > 0)
    step = verifier.cell_mm / 2
    bounds = np.flatnonzero(np.diff(blocks)) + 1
    starts = np.r_[0, bounds]
    ends = np.r_[bounds, len(m)]
    dilations = _Dilations(grid)
    hmax = 0.0
    reported: set[int] = set()
    for a, b in zip(starts, ends):
        sel = np.flatnonzero(motion[a:b]) + a
        if len(sel) and hmax > 0:
            zlow = np.minimum(m.start[sel, 2], m.end[sel, 2])
            for box in [tip] + boxes:
                cand = sel[zlow + box.z_min_mm < hmax - HEIGHT_TOL_MM]
                if not len(cand):
                    continue
                dmap = grid.h if box is tip else dilations.get(box)
                rows, xy, z = _samples(m.start[cand], m.end[cand], step)
                iy, ix = grid.cells(xy)
                under = dmap[iy] if box.spans_x else dmap[iy, ix]
                hit = under > z + box.z_min_mm + HEIGHT_TOL_MM
                if not np.any(hit):
                    continue
                first = {}
                for s in np.flatnonzero(hit):
                    first.setdefault(int(rows[s]), s)
                for ri, s in first.items():
                    r = int(cand[ri])
                    if r in reported:
                        continue
                    reported.add(r)
                    owner = _owner_name(grid, box, xy[s], z[s], names, parts)
                    kind = "travel_through_part" if box is tip else "head_collision"
                    what = "the nozzle" if box is tip else f"head box {box.name!r} " \
                        f"({box.z_min_mm:g} mm above the tip)"
                    out.append(Violation(int(m.line[r]), kind,
                                         f"{what} at X{xy[s, 0]:.1f} Y{xy[s, 1]:.1f} Z{z[s]:.2f} "
                                         f"passes over printed material {under[s]:.2f} mm high"
                                         f"{owner}"))
                    if len(out) >= 4 * verifier.max_violations:
                        verdict.truncated = True
                        return
        pr = np.flatnonzero(m.kind[a:b] == Kind.PRINT) + a
        if len(pr):
            rows, xy, z = _samples(m.start[pr], m.end[pr], step)
            part = m.part[pr][rows]
            grid.raise_to(xy, z, part)
            for p in np.unique(m.part[pr]):
                mask = part_masks.get(int(p))
                if mask is not None:
                    grid.raise_window(mask[0], mask[1], mask[2], float(m.end[pr][m.part[pr] == p, 2].max()),
                                      int(p))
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

"""An independent G-code verifier: it reads any FFF G-code (ours, PrusaSlicer's, Cura's) and
checks every move against the machine, without trusting the planner that made it.

What it tracks: a height map of the bed (cells of ``cell_mm``), raised by every extruding move
to the nozzle height of that move (the top of the bead), in file order. Optionally, part
footprints from a plan (``layout.json`` / ``plan.json``): once a part has material at height h,
its whole footprint counts as printed up to h (a part is a prism of its outline, which is what
the planner assumes, and covers sparse infill the beads miss).

What it checks, each violation with its line number:

``soft_limit``
    every motion inside the machine's soft limits (``Machine.limits``);
``outside_bed``
    every extruding move (purge lines included) inside the bed;
``head_collision``
    no head box (``Machine.head.boxes``: heater block, carriage, gantry beam spanning X) swept
    along a move comes below the printed height of material it passes over;
``travel_through_part``
    the nozzle tip itself never moves through printed material;
``extrusion``
    extrusion sane: no printing while retracted (retracts balanced by unretracts), no
    cross-section beyond a few nozzle widths, no retraction longer than ``max_retract_mm``.

Order matters: a move is checked against the material printed by earlier blocks. The file is
cut into blocks at every change of labelled part, layer or printing height; material printed
inside the current block is not an obstacle for that block (a nozzle never collides with the
layer it is printing). The resolution is one cell: features closer than ``cell_mm`` to a box's
edge are not told apart.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.ndimage import maximum_filter1d

from hybridfab.errors import UserError
from hybridfab.gcode.moves import Kind, ParsedGCode
from hybridfab.machine import HeadBox, Machine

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


@dataclass
class Verdict:
    """The verifier's answer: ``ok`` when no violation was found."""

    violations: list[Violation] = field(default_factory=list)
    moves_checked: int = 0
    blocks: int = 0
    max_height_mm: float = 0.0
    truncated: bool = False     # more violations than ``max_violations`` were found
    counts: dict = field(default_factory=dict)
    #: line numbers of commands read but not modelled (M999, an unknown G-code): not checked
    not_checked: list[int] = field(default_factory=list)
    #: what the check covered when it is not the whole FFF check (a 5-axis program)
    notes: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not self.violations

    def to_dict(self) -> dict:
        return {"ok": self.ok, "moves_checked": self.moves_checked, "blocks": self.blocks,
                "max_height_mm": self.max_height_mm, "counts": dict(self.counts),
                "truncated": self.truncated, "not_checked_lines": list(self.not_checked),
                "notes": list(self.notes),
                "violations": [{"line": v.line, "kind": v.kind, "message": v.message}
                               for v in self.violations]}

    def summary(self) -> str:
        if self.ok:
            text = (f"OK: {self.moves_checked} moves in {self.blocks} blocks checked, no violation "
                    f"(printed height up to {self.max_height_mm:.2f} mm)")
        else:
            kinds = ", ".join(f"{k} {n}" for k, n in sorted(self.counts.items()))
            text = f"FAILED: {sum(self.counts.values())} violation(s) ({kinds})"
        return text + "".join(f"; {n}" for n in self.notes) + self.not_checked_text()

    def not_checked_text(self) -> str:
        """``; NOT CHECKED: 2 line(s) not understood (lines 4, 9)`` or nothing."""
        n = self.not_checked
        if not n:
            return ""
        first = ", ".join(str(k) for k in n[:5]) + (f" and {len(n) - 5} more" if len(n) > 5 else "")
        return f"; NOT CHECKED: {len(n)} line(s) not understood, their effect unknown (line(s) {first})"


@dataclass(frozen=True)
class PartFootprint:
    """A part's outline in the bed frame, from a plan. ``polygon : (k, 2) float, mm``."""

    name: str
    polygon: np.ndarray


class _Grid:
    """The height map and which part raised each cell."""

    def __init__(self, machine: Machine, cell_mm: float):
        (x0, x1), (y0, y1), _ = machine.limits
        self.cell = float(cell_mm)
        self.x0 = min(x0, 0.0) - 1.0
        self.y0 = min(y0, 0.0) - 1.0
        self.nx = int(math.ceil((max(x1, machine.bed.x_mm) + 1.0 - self.x0) / self.cell)) + 1
        self.ny = int(math.ceil((max(y1, machine.bed.y_mm) + 1.0 - self.y0) / self.cell)) + 1
        self.h = np.zeros((self.ny, self.nx))
        self.owner = np.full((self.ny, self.nx), -1, dtype=np.int32)
        self.version = 0
        self._dirty: list[tuple[int, int, int, int, int]] = []   # (version, y0, y1, x0, x1), end exclusive
        self._mask_boxes: dict[int, tuple] = {}                  # id(mask) -> (mask, its bounding box)

    def _touched(self, iy: np.ndarray, ix: np.ndarray) -> None:
        self.version += 1
        self._dirty.append((self.version, int(iy.min()), int(iy.max()) + 1, int(ix.min()), int(ix.max()) + 1))

    def dirty_since(self, version: int) -> tuple[int, int, int, int] | None:
        """Bounding box (y0, y1, x0, x1; ends exclusive) of the cells raised after ``version``."""
        import bisect

        k = bisect.bisect_right(self._dirty, (version, math.inf))
        if k >= len(self._dirty):
            return None
        tail = self._dirty[k:]
        return (min(d[1] for d in tail), max(d[2] for d in tail), min(d[3] for d in tail),
                max(d[4] for d in tail))

    def cells(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        ix = np.clip(np.floor((xy[:, 0] - self.x0) / self.cell).astype(np.int64), 0, self.nx - 1)
        iy = np.clip(np.floor((xy[:, 1] - self.y0) / self.cell).astype(np.int64), 0, self.ny - 1)
        return iy, ix

    def raise_to(self, xy: np.ndarray, z: np.ndarray, part: np.ndarray) -> None:
        if not len(xy):
            return
        iy, ix = self.cells(xy)
        order = np.argsort(z, kind="stable")  # the highest write wins in fancy assignment
        iy, ix, z, part = iy[order], ix[order], z[order], part[order]
        higher = z > self.h[iy, ix]
        if not np.any(higher):
            return
        self.h[iy[higher], ix[higher]] = z[higher]
        self.owner[iy[higher], ix[higher]] = part[higher]
        self._touched(iy[higher], ix[higher])

    def raise_mask(self, mask: np.ndarray, z: float, part: int) -> None:
        bb = self._mask_boxes.get(id(mask))
        if bb is None:
            iy, ix = np.nonzero(mask)
            bb = self._mask_boxes[id(mask)] = (mask, (int(iy.min()), int(iy.max()) + 1, int(ix.min()),
                                                      int(ix.max()) + 1) if len(iy) else None)
        if bb[1] is None:
            return
        y0, y1, x0, x1 = bb[1]
        h = self.h[y0:y1, x0:x1]
        higher = mask[y0:y1, x0:x1] & (h < z)
        if np.any(higher):
            h[higher] = z
            self.owner[y0:y1, x0:x1][higher] = part
            iy, ix = np.nonzero(higher)
            self._touched(iy + y0, ix + x0)

    def window(self, lo_mm: float, hi_mm: float) -> tuple[int, int]:
        """Cell offsets [a, b] whose centres lie within [lo, hi] mm of a point's cell centre."""
        a = int(math.ceil(lo_mm / self.cell - 1e-9))
        b = int(math.floor(hi_mm / self.cell + 1e-9))
        return a, b


def _window_max(arr: np.ndarray, a: int, b: int, axis: int) -> np.ndarray:
    """out[i] = max(arr[i + a .. i + b]) along ``axis``; cells beyond the grid count as 0."""
    size = b - a + 1
    if size <= 0:
        return np.zeros_like(arr)
    pad = abs(a) + abs(b) + size
    widths = [(0, 0)] * arr.ndim
    widths[axis] = (pad, pad)
    padded = np.pad(arr, widths)
    # with origin 0, maximum_filter1d's window at j is [j - size//2, j - size//2 + size - 1]
    full = maximum_filter1d(padded, size=size, axis=axis, mode="constant", cval=0.0)
    c = pad + a + size // 2
    idx = [slice(None)] * arr.ndim
    idx[axis] = slice(c, c + arr.shape[axis])
    return full[tuple(idx)]


def _dilate(grid: _Grid, box: HeadBox) -> np.ndarray:
    """D[q] = max height under the box when the nozzle is over cell q (1-D over Y for spans_x)."""
    ya, yb = grid.window(box.y_min_mm, box.y_max_mm)
    if box.spans_x:
        rows = grid.h.max(axis=1)
        return _window_max(rows, ya, yb, axis=0)
    xa, xb = grid.window(box.x_min_mm, box.x_max_mm)
    return _window_max(_window_max(grid.h, ya, yb, axis=0), xa, xb, axis=1)


class _Dilations:
    """:func:`_dilate` of every head box, kept up to date where the grid was raised since."""

    def __init__(self, grid: _Grid):
        self.grid = grid
        self.maps: dict[str, list] = {}

    def get(self, box: HeadBox) -> np.ndarray:
        g = self.grid
        ent = self.maps.get(box.name)
        if ent is None or box.spans_x:      # a spanning box's map is 1-D: cheap to redo
            if ent is None or ent[0] != g.version:
                ent = self.maps[box.name] = [g.version, _dilate(g, box)]
            return ent[1]
        if ent[0] != g.version:
            r = g.dirty_since(ent[0])
            if r is not None:
                self._update(box, ent[1], r)
            ent[0] = g.version
        return ent[1]

    def _update(self, box: HeadBox, dmap: np.ndarray, r) -> None:
        """Recompute ``dmap`` on the cells whose box window meets the raised box ``r``."""
        g = self.grid
        ya, yb = g.window(box.y_min_mm, box.y_max_mm)
        xa, xb = g.window(box.x_min_mm, box.x_max_mm)
        y0, y1, x0, x1 = r
        qy0, qy1 = max(0, y0 - yb), min(g.ny, y1 - ya)     # affected outputs (end exclusive)
        qx0, qx1 = max(0, x0 - xb), min(g.nx, x1 - xa)
        if qy0 >= qy1 or qx0 >= qx1:
            return
        iy0, iy1 = max(0, qy0 + min(ya, 0)), min(g.ny, qy1 + max(yb, 0))   # their inputs
        ix0, ix1 = max(0, qx0 + min(xa, 0)), min(g.nx, qx1 + max(xb, 0))
        sub = _window_max(_window_max(g.h[iy0:iy1, ix0:ix1], ya, yb, axis=0), xa, xb, axis=1)
        dmap[qy0:qy1, qx0:qx1] = sub[qy0 - iy0:qy1 - iy0, qx0 - ix0:qx1 - ix0]


def _samples(start: np.ndarray, end: np.ndarray, step: float, max_per_move: int = 20000):
    """Points along each segment every ``step`` mm: (row index, xy (k, 2), z (k,))."""
    d = np.linalg.norm(end[:, :2] - start[:, :2], axis=1)
    k = np.clip(np.ceil(d / step).astype(np.int64) + 1, 2, max_per_move)  # both ends always
    rows = np.repeat(np.arange(len(start)), k)
    offs = np.arange(k.sum()) - np.repeat(np.cumsum(k) - k, k)
    t = offs / np.maximum(np.repeat(k, k) - 1, 1)
    p = start[rows] + (end[rows] - start[rows]) * t[:, None]
    return rows, p[:, :2], p[:, 2]


def _blocks(parsed: ParsedGCode) -> np.ndarray:
    """Block index of every row: a new block at each change of part, layer or print height."""
    m = parsed.moves
    n = len(m)
    if n == 0:
        return np.zeros(0, dtype=np.int64)
    pz = np.where(m.kind == Kind.PRINT, np.round(m.end[:, 2], 4), np.nan)
    # carry the last print height forward so travels stay in the block of the print before
    idx = np.where(~np.isnan(pz), np.arange(n), 0)
    np.maximum.accumulate(idx, out=idx)
    zcarry = pz[idx]
    zcarry[np.isnan(zcarry)] = -1.0
    change = np.zeros(n, dtype=bool)
    change[1:] = (m.part[1:] != m.part[:-1]) | (m.layer[1:] != m.layer[:-1]) | \
                 (zcarry[1:] != zcarry[:-1])
    return np.cumsum(change)


class Verifier:
    def __init__(self, machine: Machine, *, cell_mm: float = 0.5, max_violations: int = 200,
                 max_retract_mm: float = 20.0, max_area_factor: float = 8.0):
        if not cell_mm > 0:
            raise UserError(f"cell size must be positive, got {cell_mm}")
        self.machine = machine
        self.cell_mm = cell_mm
        self.max_violations = max_violations
        self.max_retract_mm = max_retract_mm
        self.max_area_factor = max_area_factor

    # -- the simple per-move checks --------------------------------------------------------------
    def _limits(self, parsed: ParsedGCode, out: list[Violation]) -> None:
        m = parsed.moves
        motion = m.kind != Kind.OTHER
        names = "XYZ"
        for axis, (lo, hi) in enumerate(self.machine.limits):
            v = m.end[:, axis]
            bad = motion & ((v < lo - LIMIT_TOL_MM) | (v > hi + LIMIT_TOL_MM))
            for r in np.flatnonzero(bad)[: self.max_violations]:
                out.append(Violation(int(m.line[r]), "soft_limit",
                                     f"{names[axis]}={v[r]:.3f} outside the machine's "
                                     f"{names[axis]} travel [{lo:g}, {hi:g}] mm"))
        bed = self.machine.bed
        pr = m.kind == Kind.PRINT
        for pts in (m.start, m.end):
            bad = pr & ((pts[:, 0] < -LIMIT_TOL_MM) | (pts[:, 0] > bed.x_mm + LIMIT_TOL_MM) |
                        (pts[:, 1] < -LIMIT_TOL_MM) | (pts[:, 1] > bed.y_mm + LIMIT_TOL_MM))
            for r in np.flatnonzero(bad)[: self.max_violations]:
                out.append(Violation(int(m.line[r]), "outside_bed",
                                     f"extrusion at X{pts[r, 0]:.3f} Y{pts[r, 1]:.3f} is off the "
                                     f"{bed.x_mm:g} x {bed.y_mm:g} mm bed"))

    def _extrusion(self, parsed: ParsedGCode, out: list[Violation]) -> None:
        m = parsed.moves
        d = self.machine.extrusion
        fil_area = math.pi * (d.filament_diameter_mm / 2) ** 2
        max_area = self.max_area_factor * d.nozzle_diameter_mm ** 2
        pr = m.kind == Kind.PRINT
        length = m.length_mm
        with np.errstate(divide="ignore", invalid="ignore"):
            area = np.where(pr & (length > 1e-6), m.de * fil_area / length, 0.0)
        for r in np.flatnonzero(area > max_area)[: self.max_violations]:
            out.append(Violation(int(m.line[r]), "extrusion",
                                 f"bead cross-section {area[r]:.3f} mm² exceeds {max_area:.3f} mm² "
                                 f"({self.max_area_factor:g} x nozzle²): over-extrusion"))
        for r in np.flatnonzero(m.de < -self.max_retract_mm)[: self.max_violations]:
            out.append(Violation(int(m.line[r]), "extrusion",
                                 f"retraction of {-m.de[r]:.2f} mm in one move "
                                 f"(> {self.max_retract_mm:g} mm)"))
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
                if len(out) > 4 * self.max_violations:
                    return

    # -- collisions with printed material ------------------------------------------------------
    def _collisions(self, parsed: ParsedGCode, parts: list[PartFootprint] | None,
                    out: list[Violation], verdict: Verdict) -> None:
        m = parsed.moves
        grid = _Grid(self.machine, self.cell_mm)
        names = [o.name for o in parsed.objects]
        part_masks = self._part_masks(grid, parts, names) if parts else {}
        blocks = _blocks(parsed)
        verdict.blocks = int(blocks[-1] + 1) if len(blocks) else 0
        boxes = list(self.machine.head.boxes)
        tip = HeadBox(name="nozzle tip", z_min_mm=0.0)
        motion = (m.kind != Kind.OTHER) & (np.linalg.norm(m.end - m.start, axis=1) > 0)
        step = self.cell_mm / 2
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
                        owner = self._owner_name(grid, box, xy[s], z[s], names, parts)
                        kind = "travel_through_part" if box is tip else "head_collision"
                        what = "the nozzle" if box is tip else f"head box {box.name!r} " \
                            f"({box.z_min_mm:g} mm above the tip)"
                        out.append(Violation(int(m.line[r]), kind,
                                             f"{what} at X{xy[s, 0]:.1f} Y{xy[s, 1]:.1f} Z{z[s]:.2f} "
                                             f"passes over printed material {under[s]:.2f} mm high"
                                             f"{owner}"))
                        if len(out) >= 4 * self.max_violations:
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
                        grid.raise_mask(mask, float(m.end[pr][m.part[pr] == p, 2].max()), int(p))
                hmax = max(hmax, float(grid.h.max()))
        verdict.max_height_mm = hmax

    @staticmethod
    def _part_masks(grid: _Grid, parts: list[PartFootprint], names: list[str]) -> dict[int, np.ndarray]:
        from matplotlib.path import Path as MplPath

        ys = grid.y0 + (np.arange(grid.ny) + 0.5) * grid.cell
        xs = grid.x0 + (np.arange(grid.nx) + 0.5) * grid.cell
        cx, cy = np.meshgrid(xs, ys)
        centres = np.c_[cx.ravel(), cy.ravel()]
        masks = {}
        for fp in parts:
            idx = _match_label(fp.name, names)
            if idx is None:
                continue
            inside = MplPath(fp.polygon).contains_points(centres).reshape(grid.ny, grid.nx)
            masks[idx] = inside
        return masks

    @staticmethod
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

    def verify(self, parsed: ParsedGCode, parts: list[PartFootprint] | None = None, *,
               placed: list | None = None, depth_mm: float | None = None) -> Verdict:
        """``parts``: footprints for an FFF program; ``placed``: the placed meshes
        (:func:`hybridfab.gcode.head_collision.load_placed_meshes`) a 5-axis program's head is
        checked against, with the groove ``depth_mm`` (default: the program's header)."""
        verdict = Verdict(moves_checked=int(np.sum(parsed.moves.kind != Kind.OTHER)))
        out: list[Violation] = []
        # a command the parser could not read is one the model left out: the controller may run
        # it (Marlin reads X300.0.1 as X300), so it is a violation, not a silent OK
        for w in parsed.unreadable:
            out.append(Violation(w.line, "unreadable", f"{w.message.removesuffix(' (ignored)')}: "
                                 f"{w.text.strip()[:60]!r}; the controller would not run what was checked"))
        verdict.not_checked = [w.line for w in parsed.not_modelled]
        if parsed.five_axis:
            from hybridfab.gcode import five_axis_check as fc

            out += fc.head_limit_violations(parsed, self.machine, self.max_violations, Violation)
            verdict.notes.append(fc.SCOPE_NOTE)
            if placed:
                hits, note = fc.head_collision_violations(parsed, self.machine, placed, Violation, depth_mm)
                out += hits
                verdict.notes.append(note)
            else:
                verdict.notes.append(fc.NO_PARTS_NOTE)
        else:
            self._limits(parsed, out)
            self._extrusion(parsed, out)
            self._collisions(parsed, parts, out, verdict)
        out.sort(key=lambda v: (v.line, v.kind))
        counts: dict[str, int] = {}
        for v in out:
            counts[v.kind] = counts.get(v.kind, 0) + 1
        verdict.counts = counts
        if len(out) > self.max_violations:
            verdict.truncated = True
        verdict.violations = out[: self.max_violations]
        return verdict


def _match_label(name: str, labels: list[str]) -> int | None:
    """Index of the G-code object label that names the plan's part ``name``."""
    if name in labels:
        return labels.index(name)
    for i, lab in enumerate(labels):
        base = lab.rsplit(" id:", 1)[0]
        if base == name or lab.replace(" ", "_") == name.replace(" ", "_"):
            return i
    return None


def load_parts(path: str | Path) -> list[PartFootprint]:
    """Footprints from a ``layout.json`` or ``plan.json`` (``parts[].name``, ``parts[].footprint``)."""
    p = Path(path)
    try:
        data = json.loads(p.read_text())
    except FileNotFoundError:
        raise UserError(f"parts file {str(p)!r} not found") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise UserError(f"{p}: not a JSON file ({exc})") from None
    if isinstance(data, dict) and "layout" in data and "parts" not in data:
        data = data["layout"]
    parts = data.get("parts") if isinstance(data, dict) else None
    if not isinstance(parts, list):
        raise UserError(f"{p}: expected a 'parts' list with 'name' and 'footprint' per part")
    out = []
    for i, part in enumerate(parts):
        try:
            poly = np.asarray(part["footprint"], dtype=float)
            name = str(part.get("label") or part["name"])
        except (KeyError, TypeError, ValueError):
            raise UserError(f"{p}: part {i} has no valid 'name' and 'footprint'") from None
        if poly.ndim != 2 or poly.shape[0] < 3 or poly.shape[1] != 2:
            raise UserError(f"{p}: part {i} footprint must be a list of at least 3 [x, y] points")
        out.append(PartFootprint(name, poly))
    return out


def verify_file(path: str | Path, machine: Machine, *, parts_path: str | Path | None = None,
                **options) -> tuple[Verdict, ParsedGCode]:
    from hybridfab.gcode.parser import parse_file

    parsed = parse_file(path)
    depth_mm = options.pop("depth_mm", None)
    if parsed.five_axis:
        placed = None
        if parts_path and machine.subtractive is not None:
            from hybridfab.gcode.head_collision import load_placed_meshes

            placed = load_placed_meshes(parts_path, machine.subtractive.frame_offset_mm)
        return Verifier(machine, **options).verify(parsed, placed=placed, depth_mm=depth_mm), parsed
    parts = load_parts(parts_path) if parts_path else None
    return Verifier(machine, **options).verify(parsed, parts), parsed

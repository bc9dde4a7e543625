"""The verifier's checks as plain numpy, the reference its compiled kernels must equal.

``check_collisions`` is the collision check written with whole-array numpy operations: every
move cut into points by ``_samples``, the height map raised by ``_Grid.raise_to`` and each head
box's map recomputed with scipy's running maximum over the cells a raise can change
(:class:`Dilations`; a spanning box's map in full, ``_dilate``). The overhang check's
reference is :func:`hybridfab.gcode.overhang._judge` with ``fast=False`` (cKDTree and numpy).
"""

from __future__ import annotations

import numpy as np

from hybridfab.gcode.checks import HEIGHT_TOL_MM, Violation, _owner_name, _part_masks
from hybridfab.gcode.heightmap import _blocks, _dilate, _Grid, _samples, _window_max
from hybridfab.gcode.moves import Kind
from hybridfab.machine import HeadBox


class Dilations:
    """:func:`_dilate` of every head box, recomputed where the grid was raised since."""

    def __init__(self, grid: _Grid):
        self.grid = grid
        self.maps: dict[str, list] = {}

    def get(self, box: HeadBox) -> np.ndarray:
        g = self.grid
        ent = self.maps.get(box.name)
        if ent is None or box.spans_x:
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
        g = self.grid
        ya, yb = g.window(box.y_min_mm, box.y_max_mm)
        xa, xb = g.window(box.x_min_mm, box.x_max_mm)
        y0, y1, x0, x1 = r
        qy0, qy1 = max(0, y0 - yb), min(g.ny, y1 - ya)     # outputs whose window meets r
        qx0, qx1 = max(0, x0 - xb), min(g.nx, x1 - xa)
        if qy0 >= qy1 or qx0 >= qx1:
            return
        iy0, iy1 = max(0, qy0 + min(ya, 0)), min(g.ny, qy1 + max(yb, 0))   # their inputs
        ix0, ix1 = max(0, qx0 + min(xa, 0)), min(g.nx, qx1 + max(xb, 0))
        sub = _window_max(_window_max(g.h[iy0:iy1, ix0:ix1], ya, yb, axis=0), xa, xb, axis=1)
        dmap[qy0:qy1, qx0:qx1] = sub[qy0 - iy0:qy1 - iy0, qx0 - ix0:qx1 - ix0]


def check_collisions(verifier, parsed, parts, out, verdict) -> None:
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
    dilations = Dilations(grid)
    hmax = 0.0
    reported: set[int] = set()
    for a, b in zip(np.r_[0, bounds], np.r_[bounds, len(m)]):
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
                first: dict[int, int] = {}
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
            grid.raise_to(xy, z, m.part[pr][rows])
            for p in np.unique(m.part[pr]):
                mask = part_masks.get(int(p))
                if mask is not None:
                    grid.raise_window(mask[0], mask[1], mask[2], float(m.end[pr][m.part[pr] == p, 2].max()),
                                      int(p))
            hmax = grid.hmax
    verdict.max_height_mm = hmax

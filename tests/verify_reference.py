"""The verifier's checks as plain numpy, the reference its compiled kernels must equal.

``check_collisions`` is the collision check written with whole-array numpy operations: every
move cut into points by ``_samples``, the height map raised by ``_Grid.raise_to`` and each head
box's map recomputed in full (``_dilate``) whenever the grid changed. The overhang check's
reference is :func:`hybridfab.gcode.overhang._judge` with ``fast=False`` (cKDTree and numpy).
"""

from __future__ import annotations

import numpy as np

from hybridfab.gcode.checks import HEIGHT_TOL_MM, Violation, _owner_name, _part_masks
from hybridfab.gcode.heightmap import _blocks, _dilate, _Grid, _samples
from hybridfab.gcode.moves import Kind
from hybridfab.machine import HeadBox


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
    maps: dict[str, tuple] = {}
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
                if box is tip:
                    dmap = grid.h
                else:
                    if box.name not in maps or maps[box.name][0] != grid.version:
                        maps[box.name] = (grid.version, _dilate(grid, box))
                    dmap = maps[box.name][1]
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

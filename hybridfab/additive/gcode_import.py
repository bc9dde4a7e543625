"""Split an external slicer's G-code back into the toolpath model, by part and layer.

``import_gcode(path_or_parsed)`` returns a :class:`~hybridfab.toolpath.Plate` whose
``sequence`` is the file's own block order, so that ``write_plate(plate, machine)`` reproduces
the same moves, and ``write_plate(plate, machine, sequence=...)`` re-orders whole blocks.

Parts come from the file's object labels (PrusaSlicer ``; printing object``, Cura ``;MESH:``,
``M486``, Klipper ``EXCLUDE_OBJECT_*``) or, when there are none or they cannot be trusted (one
label covering parts printed one after the other, as PrusaSlicer's sequential mode may write),
from footprints: connected regions of everything extruded. Layers come from
``;LAYER_CHANGE``/``;Z:`` or ``;LAYER:`` marks, else from the Z of the extrusions. Moves outside
any label (layer changes, travels between parts, the skirt) belong to the part printed next.
"""

from __future__ import annotations

from pathlib import Path as FsPath

import numpy as np

from formulations.tolerances import TOL
from hybridfab.gcode.moves import Kind, ParsedGCode
from hybridfab.gcode.parser import parse_file, parse_gcode
from hybridfab.toolpath import Island, Layer, PartToolpath, Path, Plate
from hybridfab.toolpath.features import Feature, feature_from_label

#: states the writer re-creates itself, so they are not kept as raw lines inside blocks
_ABSORBED = ("G90", "G91", "G92", "G20", "G21", "M82", "M83", "M486", "EXCLUDE_OBJECT")


def _is_closing_label(line: str) -> bool:
    s = line.strip()
    u = s.upper()
    return (s.startswith(";") and s.lstrip("; ").startswith("stop printing object")) or \
        u.startswith("M486 S-1") or u.startswith("EXCLUDE_OBJECT_END")


def _drop_closing_labels(lines: list[str]) -> list[str]:
    """The end code without the label that closed the file's last block (PrusaSlicer writes
    ``; stop printing object`` after the last move): the writer closes its own labels, and a
    second closing label would confuse cancel-object tools. Only lines before the end code's
    first command that is not a comment are looked at."""
    out, head = [], True
    for line in lines:
        code = line.split(";", 1)[0].strip()
        if head and _is_closing_label(line):
            continue
        if code and not _is_closing_label(line):
            head = False
        out.append(line)
    return out


def import_gcode(source, *, split: str = "auto", gap_mm: float = 1.0, name: str = "") -> Plate:
    """Import G-code (a path, G-code text, or a :class:`ParsedGCode`) into a :class:`Plate`.

    split : "auto" (labels when they can be trusted, else footprints), "labels" or "footprint"
    gap_mm : footprint split: extrusions closer than this belong to the same part
    name : the file's name when ``source`` is already parsed
    """
    if isinstance(source, ParsedGCode):
        parsed = source
    elif isinstance(source, FsPath) or (isinstance(source, str) and "\n" not in source):
        parsed, name = parse_file(source), str(source)
    else:
        parsed, name = parse_gcode(source), ""
    if split not in ("auto", "labels", "footprint"):
        raise ValueError(f"split must be 'auto', 'labels' or 'footprint', got {split!r}")
    m = parsed.moves
    warnings = [str(w) for w in parsed.warnings]
    prints = m.kind == Kind.PRINT
    part = m.part.astype(np.int64).copy()
    names = [o.base_name for o in parsed.objects]
    if len(set(names)) < len(names):
        names = [o.name for o in parsed.objects]
    use_labels = split == "labels" or (split == "auto" and _labels_trusted(parsed))
    if not use_labels:
        part, names = _footprint_parts(parsed, gap_mm)
        if split == "auto":
            warnings.append("object labels missing or ambiguous: parts split by footprint "
                            f"({len(names)} found)")
    layer, marked = _layers(parsed)
    # a row owns its (part, layer) if it is labelled (and, without layer marks, prints);
    # every other row belongs to the next row that owns one
    has = (part >= 0) & (marked | prints)
    body = np.flatnonzero(has)
    if not len(body):
        return Plate(parts=[], source=name, warnings=warnings + ["no extrusion found"])
    first_row, last_row = int(body[0]), int(body[-1])
    if parsed.layers:
        cand = np.flatnonzero(m.line >= parsed.layers[0].line)
        first_row = min(first_row, int(cand[0])) if len(cand) else first_row
    owner = np.where(has, part, -1)
    lay = np.where(has, layer, -1)
    nk, nl = -1, -1
    for r in range(last_row, first_row - 1, -1):
        if owner[r] >= 0:
            nk, nl = owner[r], lay[r]
        else:
            owner[r], lay[r] = nk, nl
    start_line = int(m.line[first_row])
    end_line = int(m.line[last_row])
    start_lines = parsed.lines[:start_line - 1]
    # a layer mark between the start code and the first row stays with the start code
    end_lines = _drop_closing_labels(parsed.lines[end_line:])

    parts = [PartToolpath(n, [], source=f"gcode:{name}" if name else "gcode") for n in names]
    layer_index: dict[tuple[int, int], int] = {}
    sequence: list[tuple[int, int]] = []
    heights = _layer_heights(parsed)
    r = first_row
    while r <= last_row:
        k, L = int(owner[r]), int(lay[r])
        s = r
        while r <= last_row and owner[r] == k and lay[r] == L:
            r += 1
        key = (k, L)
        z, h = _layer_z(parsed, m, L, s, r)
        if key in layer_index:
            warnings.append(f"part {names[k]!r} returns to layer z={z:.3f} at line {m.line[s]}: "
                            f"kept as a separate block")
        layer_index[key] = len(parts[k].layers)
        hh = heights.get(L, h)
        parts[k].layers.append(Layer(z_mm=z, height_mm=hh, islands=[Island(_paths(parsed, s, r, hh))],
                                     index=len(parts[k].layers)))
        sequence.append((k, layer_index[key]))
    return Plate(parts=parts, sequence=sequence, start_lines=start_lines, end_lines=end_lines,
                 relative_e=parsed.relative_e, start_position=tuple(m.start[first_row]),
                 end_e_register=float(m.e_register[last_row]), source=name, warnings=warnings,
                 explicit_travels=True)


def _labels_trusted(parsed: ParsedGCode) -> bool:
    """Labels are used when most extrusion is labelled and no label restarts from the bed
    (one label spanning several parts printed one by one)."""
    m = parsed.moves
    pr = m.kind == Kind.PRINT
    if not parsed.objects or not pr.any():
        return False
    if (m.part[pr] >= 0).mean() < 0.5:
        return False
    for k in range(len(parsed.objects)):
        z = m.end[pr & (m.part == k), 2]
        if len(z) > 1 and np.any(np.diff(z) < -2.0) and z.max() - z.min() > 2.0:
            # Z falls back by more than a few layers inside one label
            drops = np.flatnonzero(np.diff(z) < -2.0)
            if len(drops):
                return False
    return True


def _footprint_parts(parsed: ParsedGCode, gap_mm: float) -> tuple[np.ndarray, list[str]]:
    """Part of every row from connected regions of the extruded XY (a raster, for speed)."""
    from scipy import ndimage

    m = parsed.moves
    pr = np.flatnonzero(m.kind == Kind.PRINT)
    part = np.full(len(m), -1, dtype=np.int64)
    if not len(pr):
        return part, []
    feats = parsed.features()
    skirt = np.array([f in (Feature.SKIRT, Feature.WIPE_TOWER) for f in feats[pr]], dtype=bool)
    body = pr[~skirt] if (~skirt).any() else pr
    cell = max(gap_mm / 2, 0.25)
    a, b = m.start[body, :2], m.end[body, :2]
    n = np.maximum(1, np.ceil(np.hypot(*(b - a).T) / cell).astype(int))
    idx = np.repeat(np.arange(len(body)), n + 1)
    t = np.concatenate([np.linspace(0, 1, k + 1) for k in n])
    pts = a[idx] + (b - a)[idx] * t[:, None]
    lo = pts.min(axis=0) - 2 * cell
    ij = np.floor((pts - lo) / cell).astype(int)
    grid = np.zeros(ij.max(axis=0) + 3, dtype=bool)
    grid[ij[:, 0], ij[:, 1]] = True
    grid = ndimage.binary_dilation(grid, iterations=1)
    lab, n_lab = ndimage.label(grid)
    comp = lab[ij[:, 0], ij[:, 1]]
    # each body row takes the component of its first sample
    row_comp = comp[np.r_[0, np.cumsum(n + 1)[:-1]]]
    # order the parts by their first appearance in the file
    order = {c: i for i, c in enumerate(dict.fromkeys(row_comp.tolist()))}
    part[body] = [order[c] for c in row_comp]
    names = [f"part{i}" for i in range(len(order))]
    return part, names


def _layers(parsed: ParsedGCode) -> tuple[np.ndarray, bool]:
    """Layer id of every row, and whether it comes from layer marks (else: a new id whenever
    the print Z changes, on print rows only)."""
    m = parsed.moves
    if parsed.layers and (m.layer[m.kind == Kind.PRINT] >= 0).all():
        return m.layer.astype(np.int64).copy(), True
    pr = m.kind == Kind.PRINT
    z = np.where(pr, np.round(m.end[:, 2], 4), np.nan)
    out = np.full(len(m), -1, dtype=np.int64)
    cur, last_z = -1, None
    for r in np.flatnonzero(pr):
        if last_z is None or abs(z[r] - last_z) > 1e-4:
            cur += 1
            last_z = z[r]
        out[r] = cur
    return out, False


def _layer_heights(parsed: ParsedGCode) -> dict[int, float]:
    return {mk.index: mk.height_mm for mk in parsed.layers if np.isfinite(mk.height_mm)}


def _layer_z(parsed, m, L, s, e) -> tuple[float, float]:
    rows = np.arange(s, e)
    pz = m.end[rows[m.kind[rows] == Kind.PRINT], 2]
    z = float(np.median(pz)) if len(pz) else float(m.end[e - 1, 2])
    if 0 <= L < len(parsed.layers) and np.isfinite(parsed.layers[L].z_mm) and parsed.layers[L].index == L:
        z = parsed.layers[L].z_mm
    h = m.height_mm[rows]
    h = h[np.isfinite(h)]
    return z, float(h[0]) if len(h) else float("nan")


def _paths(parsed: ParsedGCode, s: int, e: int, layer_height: float) -> list[Path]:
    """Rows [s, e) as paths: runs of extrusion of one label, runs of travel moves; other
    commands become the ``before`` lines of the next path."""
    m = parsed.moves
    labels = parsed.feature_labels
    out: list[Path] = []
    before: list[str] = []
    r = s
    while r < e:
        kind = m.kind[r]
        if kind == Kind.OTHER:
            text = parsed.lines[int(m.line[r]) - 1].strip()
            if not text.upper().startswith(_ABSORBED):
                before.append(text)
            r += 1
            continue
        is_print = kind == Kind.PRINT
        f = int(m.feature[r])
        q = r
        while q < e and m.kind[q] != Kind.OTHER and (m.kind[q] == Kind.PRINT) == is_print and \
                (not is_print or m.feature[q] == f):
            q += 1
        rows = np.arange(r, q)
        xyz = np.vstack([m.start[r], m.end[rows]])
        if is_print:
            label = labels[f] if f >= 0 else "Other"
            feat = feature_from_label(label) if f >= 0 else Feature.OTHER
            w = np.nan_to_num(m.width_mm[rows], nan=0.0)
            hh = m.height_mm[r]
            p = Path(xyz, m.de[rows], m.feed_mm_s[rows], feat, w,
                     float(hh) if np.isfinite(hh) else layer_height, label=label, before=tuple(before))
        else:
            p = Path(xyz, m.de[rows], m.feed_mm_s[rows], Feature.TRAVEL, 0.0, 0.0, before=tuple(before))
        before = []
        out.append(p)
        r = q
    if before:
        # trailing commands: keep them on an empty travel so nothing is lost
        pos = m.end[e - 1]
        out.append(Path(np.array([pos]), np.zeros(0), np.zeros(0), Feature.TRAVEL, 0.0, 0.0,
                        before=tuple(before)))
    return out


__all__ = ["import_gcode", "TOL"]

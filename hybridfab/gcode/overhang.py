"""The verifier's overhang check: extrusion that rests on nothing.

A point of an extrusion at height ``z`` (layer height ``h``, extrusion width ``w``) is
*supported* when some extrusion of the layer below -- any part, support material included --
passes within ``w/2 + h * tan(threshold)`` of it (``threshold`` from vertical, 45 deg by default:
a bead may stick out by its half width plus one layer height per layer). Points of the first
layer (``z - h`` at the bed) rest on the bed.

"The layer below" is every extrusion whose height lies between ``z - max(h, H) - gap`` and
``z - h/2``, ``H`` the file's usual layer height (the 95th percentile of the bead heights):
``gap`` (by default ``H``) covers support interfaces printed one contact distance below the part (PrusaSlicer's default
``support_material_contact_distance`` is 0.2 mm), support layers interleaved with the part's
(PrusaSlicer's unsynchronised support layers, whose layer mark only gives the small step from
the previous printed height) and parts of different layer heights resting on each other.

Where Z rises along the moves (spiral vase, more distinct heights than 2000 or one per 20
moves), heights are taken in steps of a quarter layer.

A bridge (``;TYPE:Bridge infill``, PrusaSlicer's and ours; also ``;TYPE:Support material
interface``, laid across the sparse support lines) is allowed to span air when both ends of its
line are anchored (supported); a line is a run of consecutive bridge moves going on
in the same direction (within ``BRIDGE_TURN_DEG``). A bridge line with a free end is a cantilever
and its unsupported part counts.

The measure: extrusion moves are cut into pieces of at most ``QUERY_STEP_MM``; a piece whose
midpoint is unsupported counts with its whole length. Distances are to the moves themselves:
those of the 4 samples of the layer below nearest to a point (samples every ``SAMPLE_STEP_MM``;
a raster settles the points right above material, the nearest samples of a height below the
others). Compiled (:mod:`hybridfab.gcode._verify_kernels`, the samples of each height in
buckets); the few points whose answer hangs on how a ``scipy.spatial.cKDTree`` breaks a tie
go through the tree, so the answer is the numpy reference's (``_judge(fast=False)``). A
plate of 100 parts (1.9M moves) takes about 5 s of CPU.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from hybridfab.gcode.moves import Kind, ParsedGCode
from hybridfab.toolpath.features import Feature, feature_from_label

SAMPLE_STEP_MM = 0.1     # spacing of the samples of the layer below
QUERY_STEP_MM = 0.2      # longest piece of a move judged by one point
BRIDGE_TURN_DEG = 10.0   # consecutive bridge moves turning more than this start a new line
#: features that may span air between two anchors: bridges, and support interfaces (laid across the
#: sparse lines of the support material below them)
BRIDGING = frozenset({Feature.BRIDGE_INFILL, Feature.SUPPORT_INTERFACE})
BED_FRACTION = 0.25      # a layer whose bottom (z - h) is within this many h of the bed rests on it


@dataclass
class OverhangReport:
    """What the overhang check found.

    unsupported_mm : length of extrusion (XY path, mm) resting on nothing
    extruded_path_mm : length of all extrusion judged (first layer included)
    lines : source line of every move with unsupported extrusion, in file order
    lengths_mm : unsupported length of each of ``lines``' moves
    excused_bridge_mm : bridge length over air with both ends anchored (allowed)
    by_feature : unsupported mm per ``;TYPE:`` label ("" for unlabelled moves)
    """

    threshold_deg: float
    unsupported_mm: float = 0.0
    extruded_path_mm: float = 0.0
    lines: list[int] = field(default_factory=list)
    lengths_mm: list[float] = field(default_factory=list)
    excused_bridge_mm: float = 0.0
    by_feature: dict = field(default_factory=dict)

    @property
    def moves(self) -> int:
        return len(self.lines)

    @property
    def fraction(self) -> float:
        return self.unsupported_mm / self.extruded_path_mm if self.extruded_path_mm > 0 else 0.0

    def summary(self, first: int = 5) -> str:
        return describe(self.to_dict(), first)

    def to_dict(self, first: int = 20) -> dict:
        return {"threshold_deg": self.threshold_deg, "unsupported_mm": round(self.unsupported_mm, 3),
                "extruded_path_mm": round(self.extruded_path_mm, 3), "fraction": self.fraction,
                "moves": self.moves, "first_lines": self.lines[:first],
                "excused_bridge_mm": round(self.excused_bridge_mm, 3),
                "by_feature": {k: round(v, 3) for k, v in sorted(self.by_feature.items())}}


def describe(d: dict, first: int = 5) -> str:
    """One line from :meth:`OverhangReport.to_dict` (plan.json's ``verdict.overhangs``)."""
    if not d["moves"]:
        return (f"overhangs: none (every extrusion within {d['threshold_deg']:g} deg of the layer below "
                f"or a bridge anchored at both ends)")
    shown = ", ".join(str(n) for n in d["first_lines"][:first])
    more = f", ... ({d['moves'] - first} more)" if d["moves"] > first else ""
    return (f"overhangs: {d['unsupported_mm']:.1f} mm of extrusion ({100 * d['fraction']:.2f} %) in "
            f"{d['moves']} moves rests on nothing (steeper than {d['threshold_deg']:g} deg from vertical, "
            f"no support below); first at lines {shown}{more}")


def _widths(parsed: ParsedGCode, rows: np.ndarray, h: np.ndarray, filament_mm: float,
            nozzle_mm: float) -> np.ndarray:
    """Extrusion width of ``rows``: the ``;WIDTH:`` label, else from the filament fed
    (cross-section / h + h (1 - pi/4), PrusaSlicer's rounded rectangle)."""
    m = parsed.moves
    w = m.width_mm[rows].copy()
    missing = ~np.isfinite(w) | (w <= 0)
    if missing.any():
        r = rows[missing]
        length = np.maximum(m.xy_length_mm[r], 1e-9)
        area = m.de[r] * math.pi * (filament_mm / 2) ** 2 / length
        hh = np.maximum(h[missing], 1e-6)       # a bead of no height (a file's odd Z): the clip below
        w[missing] = area / hh + hh * (1 - math.pi / 4)
    return np.clip(w, 0.25 * nozzle_mm, 4.0 * nozzle_mm)


def _layer_heights(parsed: ParsedGCode, rows: np.ndarray, z: np.ndarray) -> np.ndarray:
    """Bead height of every row: the ``;HEIGHT:`` label in effect (PrusaSlicer and ours write it;
    the height of a layer mark is only the step from the previous printed height, which
    interleaved support layers make small), else the step from the next lower printed height
    (the lowest height: itself, it rests on the bed)."""
    h = parsed.moves.height_mm[rows].copy()
    bad = ~np.isfinite(h) | (h <= 0)
    if bad.any():
        levels = np.unique(z)
        step = np.diff(np.r_[0.0, levels])
        h[bad] = step[np.searchsorted(levels, z[bad])]
    return h


def _pieces(a: np.ndarray, b: np.ndarray, step: float):
    """Cut segments a->b into n pieces of at most ``step``: (segment of each piece, its midpoint,
    its length)."""
    d = np.hypot(*(b - a).T)
    n = np.maximum(1, np.ceil(d / step).astype(np.int64))
    seg = np.repeat(np.arange(len(a)), n)
    k = np.arange(n.sum()) - np.repeat(np.cumsum(n) - n, n)
    t = (k + 0.5) / np.repeat(n, n)
    p = a[seg] + (b - a)[seg] * t[:, None]
    return seg, p, (d / n)[seg]


def _samples(a: np.ndarray, b: np.ndarray, step: float):
    """Points every ``step`` along segments a->b, both ends included: (segment, point)."""
    d = np.hypot(*(b - a).T)
    n = np.maximum(1, np.ceil(d / step).astype(np.int64)) + 1
    seg = np.repeat(np.arange(len(a)), n)
    k = np.arange(n.sum()) - np.repeat(np.cumsum(n) - n, n)
    t = k / np.repeat(n - 1, n)
    return seg, a[seg] + (b - a)[seg] * t[:, None]


def check_overhangs(parsed: ParsedGCode, *, threshold_deg: float = 45.0, gap_mm: float | None = None,
                    filament_mm: float = 1.75, nozzle_mm: float = 0.4) -> OverhangReport:
    """The overhang check of the module doc on a parsed file."""
    if not 0.0 <= threshold_deg < 90.0:
        raise ValueError(f"overhang threshold must be in [0, 90) degrees from vertical, got {threshold_deg}")
    report = OverhangReport(threshold_deg=threshold_deg)
    m = parsed.moves
    rows = np.flatnonzero((m.kind == Kind.PRINT) & (m.xy_length_mm > 1e-6) & (m.de > 0))
    if not len(rows):
        return report
    a, b = m.start[rows, :2], m.end[rows, :2]
    z = np.round(np.maximum(m.start[rows, 2], m.end[rows, 2]), 4)
    h = _layer_heights(parsed, rows, z)
    w = _widths(parsed, rows, h, filament_mm, nozzle_mm)
    reach = w / 2 + h * math.tan(math.radians(threshold_deg))      # per row
    typical = float(np.percentile(h, 95))
    gap = typical if gap_mm is None else float(gap_mm)
    if len(np.unique(z)) > max(2000, len(rows) // 20):
        # Z rising along the moves (spiral vase, non-planar): printed heights in steps of h/4
        step = typical / 4
        z = np.ceil(z / step - 1e-6) * step
    n = len(rows)
    ok, bad_len, report.extruded_path_mm = _judge(a, b, z, h, reach, typical, gap)
    nq = len(ok) - 2 * n
    end_ok = np.stack([ok[nq:nq + n], ok[nq + n:]], axis=1)
    bad_len = _excuse_bridges(parsed, rows, a, b, np.unique(z, return_inverse=True)[1], end_ok, bad_len, report)
    hit = np.flatnonzero(bad_len > 1e-9)
    report.unsupported_mm = float(bad_len[hit].sum())
    report.lines = [int(n) for n in m.line[rows[hit]]]
    report.lengths_mm = [float(x) for x in bad_len[hit]]
    labels = list(parsed.feature_labels) + [""]
    f = m.feature[rows[hit]]
    for lab, length in zip(f, bad_len[hit]):
        key = labels[lab]
        report.by_feature[key] = report.by_feature.get(key, 0.0) + float(length)
    return report


def _judge(a, b, z, h, reach, typical, gap, *, fast: bool = True, band: float | None = None):
    """The moves a->b cut into pieces of at most ``QUERY_STEP_MM``; the judged points are the
    piece midpoints, then both ends of every move (bridge anchors). Returns (whether each point
    is supported, each move's unsupported length, the total length). ``fast``: the compiled
    :func:`_supported_fast` (``band``: its doubt band, tests widen it), else the numpy
    :func:`_supported`; the same answer."""
    n = len(a)
    if not fast:
        q_seg, q_pt, q_len = _pieces(a, b, QUERY_STEP_MM)
        Q = np.vstack([q_pt, a, b])
        Q_row = np.r_[q_seg, np.arange(n), np.arange(n)]
        ok = _supported(Q, Q_row, a, b, z, h, reach, typical, gap)
        supported = ok[:len(q_seg)]
        bad = np.bincount(q_seg[~supported], weights=q_len[~supported], minlength=n)
        return ok, bad, float(q_len.sum())
    from hybridfab.gcode import _verify_kernels as kern

    a, b = np.ascontiguousarray(a, dtype=float), np.ascontiguousarray(b, dtype=float)
    d = np.hypot(*(b - a).T)                                  # as _pieces cuts them
    n_p = np.maximum(1, np.ceil(d / QUERY_STEP_MM).astype(np.int64))
    p_off = np.cumsum(n_p) - n_p
    piece_len = d / n_p
    ok = _supported_fast(a, b, z, h, reach, typical, gap, d, n_p, p_off, kern.BAND if band is None else band)
    bad = kern.unsupported_length(ok, n_p, p_off, piece_len)
    return ok, bad, float(np.repeat(piece_len, n_p).sum())


def _segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance from points ``p`` to segments a->b (row by row)."""
    d = b - a
    L2 = np.einsum("ij,ij->i", d, d)
    t = np.clip(np.einsum("ij,ij->i", p - a, d) / np.maximum(L2, 1e-18), 0.0, 1.0)
    return np.hypot(*(a + d * t[:, None] - p).T)


def _supported(Q, Q_row, a, b, z, h, limit, typical, gap) -> np.ndarray:
    """Whether each point ``Q`` (of row ``Q_row``) has extrusion of the layer below within
    ``limit[row]`` (exact distance to the moves).

    Every printed height is sampled once every ``SAMPLE_STEP_MM`` into a ``cKDTree`` and a raster
    (cells of diagonal within every limit). Per printed height: a point whose raster cell holds a
    sample of a height below is supported; the others take the nearest samples below within
    ``limit + SAMPLE_STEP_MM / 2`` and the exact distance to the moves they belong to.
    """
    from scipy.spatial import cKDTree

    ok = np.ones(len(Q), dtype=bool)
    step = SAMPLE_STEP_MM
    c = float(np.clip(0.99 * limit.min() / math.sqrt(2), 0.01, 2 * step))     # raster cell
    origin = np.vstack([a, b, Q]).min(axis=0) - 1.0

    def cells(p):
        return np.floor((p - origin) / c).astype(np.int64)

    levels, level_of = np.unique(z, return_inverse=True)
    r_order = np.argsort(level_of, kind="stable")
    r_bounds = np.searchsorted(level_of[r_order], np.arange(len(levels) + 1))
    cache: dict[int, tuple] = {}

    def level_samples(k):
        if k not in cache:
            rr = r_order[r_bounds[k]:r_bounds[k + 1]]
            seg, pts = _samples(a[rr], b[rr], min(step, c))
            cache[k] = (cells(pts), cKDTree(pts), rr[seg])
        return cache[k]

    Q_ij = cells(Q)
    q_level = level_of[Q_row]
    q_order = np.argsort(q_level, kind="stable")
    q_bounds = np.searchsorted(q_level[q_order], np.arange(len(levels) + 1))
    for j, zj in enumerate(levels):
        qq = q_order[q_bounds[j]:q_bounds[j + 1]]
        if not len(qq):
            continue
        hq = h[Q_row[qq]]
        hj = float(hq.min())
        if zj - hj <= BED_FRACTION * hj:
            continue                                              # on the bed
        lo = zj - max(float(hq.max()), typical) - gap - BED_FRACTION * hj
        hi = zj - 0.5 * hj
        k0, k1 = (int(k) for k in np.searchsorted(levels, [lo, hi], side="left"))
        for k in [k for k in cache if k < k0]:
            del cache[k]                                          # no later window reaches down there
        if k1 <= k0:
            ok[qq] = False
            continue
        below = [level_samples(k) for k in range(k0, k1)]
        qij = Q_ij[qq]
        i_lo, i_hi = qij.min(axis=0), qij.max(axis=0) + 1
        raster = np.zeros(tuple(i_hi - i_lo), dtype=bool)
        for ij, _, _ in below:
            inside = np.all((ij >= i_lo) & (ij < i_hi), axis=1)
            raster[ij[inside, 0] - i_lo[0], ij[inside, 1] - i_lo[1]] = True
        rest = qq[~raster[qij[:, 0] - i_lo[0], qij[:, 1] - i_lo[1]]]
        if not len(rest):
            continue
        lim = limit[Q_row[rest]]
        ok[rest] = _tree_found(Q[rest], lim, [(tree, srow) for _, tree, srow in below], a, b,
                               float(lim.max()) + step / 2)
    return ok


def _tree_found(P, lim, below, a, b, bound) -> np.ndarray:
    """Whether each point P (limit ``lim``) is within its limit of the move (a->b) of one of
    its 4 nearest samples within ``bound`` (and ``lim + SAMPLE_STEP_MM / 2``) of one of the
    heights ``below`` ([(cKDTree of the samples, their moves)], tried in order)."""
    step = SAMPLE_STEP_MM
    found = np.zeros(len(P), dtype=bool)
    for tree, srow in below:
        todo = np.flatnonzero(~found)
        if not len(todo):
            break
        kk = min(4, tree.n)
        d, idx = tree.query(P[todo], k=kk, distance_upper_bound=bound)
        d, idx = d.reshape(len(todo), kk), idx.reshape(len(todo), kk)
        for col in range(kk):
            hit = np.flatnonzero(d[:, col] <= lim[todo] + step / 2)
            if not len(hit):
                break
            r = srow[idx[hit, col]]
            near = _segment_distance(P[todo[hit]], a[r], b[r]) <= lim[todo[hit]]
            found[todo[hit[near]]] = True
    return found


def _supported_fast(a, b, z, h, limit, typical, gap, d, n_p, p_off, band) -> np.ndarray:
    """:func:`_supported` of the piece midpoints (``n_p`` pieces per move, move r's first at
    ``p_off[r]``, ``d`` the moves' lengths) and then both ends of every move, compiled
    (:mod:`hybridfab.gcode._verify_kernels`): the same points, samples, raster and comparisons,
    the samples of each height kept in buckets instead of a cKDTree. A point whose answer could
    hang on how cKDTree breaks a tie, or on round-off in a distance within ``band`` (relative)
    of its limit, is judged by the numpy code (:func:`_tree_found`) instead: the answer is the
    reference's, point for point."""
    from scipy.spatial import cKDTree

    from hybridfab.gcode import _verify_kernels as kern

    n = len(a)
    nq = int(n_p.sum())
    ok = np.ones(nq + 2 * n, dtype=bool)
    step = SAMPLE_STEP_MM
    c = float(np.clip(0.99 * limit.min() / math.sqrt(2), 0.01, 2 * step))     # raster cell
    px, py = kern.pieces_min(a, b, n_p)
    origin = np.minimum(np.minimum(a.min(axis=0), b.min(axis=0)), [px, py]) - 1.0
    ox, oy = float(origin[0]), float(origin[1])
    cell_a = np.floor((a - origin) / c).astype(np.int64)
    cell_b = np.floor((b - origin) / c).astype(np.int64)
    bucket = float(np.quantile(limit, 0.9)) + step / 2     # about one point's search square
    levels, level_of = np.unique(z, return_inverse=True)
    r_order = np.argsort(level_of, kind="stable")
    r_bounds = np.searchsorted(level_of[r_order], np.arange(len(levels) + 1))
    cache: dict[int, tuple] = {}
    trees: dict[int, object] = {}
    limit = np.ascontiguousarray(limit, dtype=float)

    def level_samples(k):
        if k not in cache:
            cache[k] = kern.level_samples(a, b, d, r_order[r_bounds[k]:r_bounds[k + 1]], min(step, c),
                                          ox, oy, c, bucket)
        return cache[k]

    for j, zj in enumerate(levels):
        rr = r_order[r_bounds[j]:r_bounds[j + 1]]
        hq = h[rr]
        hj = float(hq.min())
        if zj - hj <= BED_FRACTION * hj:
            continue                                              # on the bed
        lo = zj - max(float(hq.max()), typical) - gap - BED_FRACTION * hj
        hi = zj - 0.5 * hj
        k0, k1 = (int(k) for k in np.searchsorted(levels, [lo, hi], side="left"))
        for k in [k for k in cache if k < k0]:
            del cache[k]                                          # no later window reaches down there
            trees.pop(k, None)
        if k1 <= k0:
            kern.set_level(ok, n_p, p_off, rr, False)
            continue
        below = [level_samples(k) for k in range(k0, k1)]
        # a raster over the cells of the points (midpoints lie between the ends: one cell spare)
        lo_ij = np.minimum(cell_a[rr].min(axis=0), cell_b[rr].min(axis=0)) - 1
        hi_ij = np.maximum(cell_a[rr].max(axis=0), cell_b[rr].max(axis=0)) + 2
        raster = np.zeros(tuple(hi_ij - lo_ij), dtype=np.bool_)
        for smp in below:
            kern.mark_raster(raster, smp[2], int(lo_ij[0]), int(lo_ij[1]))
        rest_id, rest_xy, rest_lim = kern.settle_level(a, b, n_p, p_off, rr, limit, ox, oy, c, raster,
                                                       int(lo_ij[0]), int(lo_ij[1]), ok)
        if not len(rest_id):
            continue
        bound = float(rest_lim.max()) + step / 2
        state = np.zeros(len(rest_id), dtype=np.int8)
        for pts, srow, _, grid, head, order in below:
            kern.nearest_level(rest_xy, rest_lim, state, bound, step, band, a, b, pts, srow, grid, head, order)
            if not (state == 0).any():
                break
        ok[rest_id] = state == 1
        unsure = np.flatnonzero(state == -1)
        if len(unsure):
            for k in range(k0, k1):
                if k not in trees:
                    trees[k] = cKDTree(level_samples(k)[0])
            ok[rest_id[unsure]] = _tree_found(rest_xy[unsure], rest_lim[unsure],
                                              [(trees[k], level_samples(k)[1]) for k in range(k0, k1)],
                                              a, b, bound)
    return ok


def _excuse_bridges(parsed, rows, a, b, level_of, end_ok, bad_len, report) -> np.ndarray:
    """Zero the unsupported length of bridge lines (``BRIDGING`` features) anchored at both ends
    (module doc)."""
    m = parsed.moves
    lut = np.array([feature_from_label(s) in BRIDGING for s in parsed.feature_labels] + [False])
    bridge = lut[m.feature[rows]]
    if not bridge.any():
        return bad_len
    d = b - a
    ang = np.arctan2(d[:, 1], d[:, 0])
    cos_turn = math.cos(math.radians(BRIDGE_TURN_DEG))
    idx = np.flatnonzero(bridge)
    # a new line where the previous judged row is not the previous bridge row of the same level,
    # or the direction turns
    new = np.ones(len(idx), dtype=bool)
    if len(idx) > 1:
        same = (np.diff(idx) == 1) & (level_of[idx[1:]] == level_of[idx[:-1]]) & \
               (np.cos(np.diff(ang[idx])) >= cos_turn) & \
               np.all(np.abs(a[idx[1:]] - b[idx[:-1]]) < 1e-3, axis=1)
        new[1:] = ~same
    line_id = np.cumsum(new) - 1
    first = np.flatnonzero(new)
    last = np.r_[first[1:] - 1, len(idx) - 1]
    anchored = end_ok[idx[first], 0] & end_ok[idx[last], 1]
    excused = anchored[line_id]
    report.excused_bridge_mm = float(bad_len[idx[excused]].sum())
    out = bad_len.copy()
    out[idx[excused]] = 0.0
    return out

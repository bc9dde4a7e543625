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

A *bridge* may span air: a bead held at both ends. Along a *path* (consecutive extrusion moves of
one printed height, each starting where the previous one ended: the travel between two paths ends
one), a *stretch* is a maximal run of unsupported pieces (below). A stretch is a bridge, and its
length is excused (reported apart, per feature), when

- both of its ends are anchored: on each side it ends on a supported point of a move (a corner,
  or the path's end, resting on the layer below), or the path goes on straight over supported
  extrusion (a closed loop goes on through its seam); a stretch reaching a free end of the path
  is a cantilever;
- it is straight: the moves it runs along turn by at most ``BRIDGE_TURN_DEG`` in all (a curve
  or a U-turn over air is an overhang, however held its ends);
- it is at most ``bridge_span_mm`` long (the slicer's ``bridge_max_span_mm``, 10 mm by default),
  unless all of it is labelled a bridge (``;TYPE:Bridge infill``, PrusaSlicer's and ours; also
  ``;TYPE:Support material interface``, laid across the sparse support lines): the slicer printed
  those with bridge flow, speed and fan, and chose their span itself.

Every other unsupported piece counts: free ends, curves, long spans, a layer over nothing.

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
BRIDGE_TURN_DEG = 10.0   # a bridge's stretch over air turns at most this much (in all)
BRIDGE_MAX_SPAN_MM = 10.0   # the longest stretch over air of an unlabelled bridge (the slicer's default)
#: features labelled as bridging, with no limit on their span: bridges, and support interfaces
#: (laid across the sparse lines of the support material below them)
BRIDGING = frozenset({Feature.BRIDGE_INFILL, Feature.SUPPORT_INTERFACE})
BED_FRACTION = 0.25      # a layer whose bottom (z - h) is within this many h of the bed rests on it


@dataclass
class OverhangReport:
    """What the overhang check found.

    unsupported_mm : length of extrusion (XY path, mm) resting on nothing
    extruded_path_mm : length of all extrusion judged (first layer included)
    lines : source line of every move with unsupported extrusion, in file order
    lengths_mm : unsupported length of each of ``lines``' moves
    excused_bridge_mm : length over air of the bridges (module doc: allowed)
    by_feature : unsupported mm per ``;TYPE:`` label ("" for unlabelled moves)
    excused_by_feature : ``excused_bridge_mm`` per ``;TYPE:`` label
    """

    threshold_deg: float
    unsupported_mm: float = 0.0
    extruded_path_mm: float = 0.0
    lines: list[int] = field(default_factory=list)
    lengths_mm: list[float] = field(default_factory=list)
    excused_bridge_mm: float = 0.0
    by_feature: dict = field(default_factory=dict)
    excused_by_feature: dict = field(default_factory=dict)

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
                "by_feature": {k: round(v, 3) for k, v in sorted(self.by_feature.items())},
                "excused_by_feature": {k: round(v, 3) for k, v in sorted(self.excused_by_feature.items())}}


def describe(d: dict, first: int = 5) -> str:
    """One line from :meth:`OverhangReport.to_dict` (plan.json's ``verdict.overhangs``)."""
    ex = d.get("excused_bridge_mm", 0.0)
    if not d["moves"]:
        bridges = f", or one of {ex:.0f} mm of straight bridges anchored at both ends" if ex >= 0.5 else ""
        return f"overhangs: none (every extrusion within {d['threshold_deg']:g} deg of the layer below{bridges})"
    shown = ", ".join(str(n) for n in d["first_lines"][:first])
    more = f", ... ({d['moves'] - first} more)" if d["moves"] > first else ""
    bridges = f"; {ex:.0f} mm of straight bridges anchored at both ends allowed" if ex >= 0.5 else ""
    return (f"overhangs: {d['unsupported_mm']:.1f} mm of extrusion ({100 * d['fraction']:.2f} %) in "
            f"{d['moves']} moves rests on nothing (steeper than {d['threshold_deg']:g} deg from vertical, "
            f"no support below); first at lines {shown}{more}{bridges}")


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


def _piece_count(d: np.ndarray, step: float) -> np.ndarray:
    """Pieces of at most ``step`` per move of length ``d``, blind to float noise in the length: a
    move from x = 62.742 to 70.742 (8.000000000000007 in floats) is 40 pieces of 0.2 mm, as its
    translate 64.742 -> 72.742 (8.0), not 41, so translating a file does not change the measure."""
    return np.maximum(1, np.ceil(d / step - 1e-9).astype(np.int64))


def _pieces(a: np.ndarray, b: np.ndarray, step: float):
    """Cut segments a->b into n pieces of at most ``step``: (segment of each piece, its midpoint,
    its length)."""
    d = np.hypot(*(b - a).T)
    n = _piece_count(d, step)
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
                    filament_mm: float = 1.75, nozzle_mm: float = 0.4,
                    bridge_span_mm: float = BRIDGE_MAX_SPAN_MM) -> OverhangReport:
    """The overhang check of the module doc on a parsed file; ``bridge_span_mm``: the longest
    unsupported stretch of an unlabelled bridge (the slicer's ``bridge_max_span_mm``)."""
    if not 0.0 <= threshold_deg < 90.0:
        raise ValueError(f"overhang threshold must be in [0, 90) degrees from vertical, got {threshold_deg}")
    if not bridge_span_mm >= 0:
        raise ValueError(f"the longest bridge span must be >= 0 mm, got {bridge_span_mm}")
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
    ok, q_seg, q_len, report.extruded_path_mm = _judge(a, b, z, h, reach, typical, gap)
    nq = len(q_seg)
    end_ok = np.stack([ok[nq:nq + n], ok[nq + n:]], axis=1)
    bad_len = _excuse_bridges(parsed, rows, a, b, np.unique(z, return_inverse=True)[1], end_ok, q_seg, q_len,
                              ok[:nq], bridge_span_mm, report)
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
    is supported, the move of each piece, its length, the total length). ``fast``: the compiled
    :func:`_supported_fast` (``band``: its doubt band, tests widen it), else the numpy
    :func:`_supported`; the same answer."""
    n = len(a)
    if not fast:
        q_seg, q_pt, q_len = _pieces(a, b, QUERY_STEP_MM)
        Q = np.vstack([q_pt, a, b])
        Q_row = np.r_[q_seg, np.arange(n), np.arange(n)]
        ok = _supported(Q, Q_row, a, b, z, h, reach, typical, gap)
        return ok, q_seg, q_len, float(q_len.sum())
    from hybridfab.gcode import _verify_kernels as kern

    a, b = np.ascontiguousarray(a, dtype=float), np.ascontiguousarray(b, dtype=float)
    d = np.hypot(*(b - a).T)                                  # as _pieces cuts them
    n_p = _piece_count(d, QUERY_STEP_MM)
    p_off = np.cumsum(n_p) - n_p
    piece_len = d / n_p
    ok = _supported_fast(a, b, z, h, reach, typical, gap, d, n_p, p_off, kern.BAND if band is None else band)
    q_len = np.repeat(piece_len, n_p)
    return ok, np.repeat(np.arange(n), n_p), q_len, float(q_len.sum())


def _segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance from points ``p`` to segments a->b (row by row)."""
    d = b - a
    L2 = np.einsum("ij,ij->i", d, d)
    t = np.clip(np.einsum("ij,ij->i", p - a, d) / np.maximum(L2, 1e-18), 0.0, 1.0)
    return np.hypot(*(a + d * t[:, None] - p).T)


def _below(levels: np.ndarray, zj: float, hq: np.ndarray, typical: float, gap: float):
    """The printed heights ``levels[k0:k1]`` that are "the layer below" (module doc) of the
    extrusion at height ``zj`` whose bead heights are ``hq``; None when it rests on the bed."""
    hj = float(hq.min())
    if zj - hj <= BED_FRACTION * hj:
        return None
    lo = zj - max(float(hq.max()), typical) - gap - BED_FRACTION * hj
    hi = zj - 0.5 * hj
    k0, k1 = (int(k) for k in np.searchsorted(levels, [lo, hi], side="left"))
    return k0, k1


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
        window = _below(levels, zj, h[Q_row[qq]], typical, gap)
        if window is None:
            continue                                              # on the bed
        k0, k1 = window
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
        window = _below(levels, zj, h[rr], typical, gap)
        if window is None:
            continue                                              # on the bed
        k0, k1 = window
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


def _excuse_bridges(parsed, rows, a, b, level_of, end_ok, q_seg, q_len, supported, max_span_mm,
                    report) -> np.ndarray:
    """Unsupported length per row once the bridges of the module doc are excused; fills
    ``report.excused_bridge_mm`` and ``report.excused_by_feature``.

    q_seg, q_len, supported : row, length and verdict of every piece (file order)
    end_ok : (n, 2) whether each row's start and end points are supported
    """
    m = parsed.moves
    n = len(rows)
    bad = ~supported
    out = np.bincount(q_seg[bad], weights=q_len[bad], minlength=n)
    if not bad.any():
        return out
    # paths: consecutive judged rows of one printed height, each starting where the previous ended
    join = np.zeros(n, dtype=bool)
    join[1:] = (level_of[1:] == level_of[:-1]) & np.all(np.abs(a[1:] - b[:-1]) < 1e-3, axis=1)
    d = b - a
    ang = np.arctan2(d[:, 1], d[:, 0])
    turn = np.zeros(n)
    turn[1:] = np.abs((np.diff(ang) + math.pi) % (2 * math.pi) - math.pi)
    turn[~join] = 0.0
    cum_turn = np.cumsum(turn)                     # turning of the path up to the start of each row
    path = np.cumsum(~join) - 1
    path_start = ~join                             # the row begins a path
    path_end = np.r_[~join[1:], True]              # the row ends one
    # stretches: maximal runs of unsupported pieces along one path
    q_path = path[q_seg]
    bi = np.flatnonzero(bad)
    new = np.ones(len(bi), dtype=bool)
    new[1:] = (np.diff(bi) != 1) | (q_path[bi[1:]] != q_path[bi[:-1]])
    sid = np.cumsum(new) - 1
    f = bi[new]                                    # first piece of each stretch
    l = bi[np.r_[new[1:], True]]                   # its last piece
    r0, r1 = q_seg[f], q_seg[l]
    first_piece = np.searchsorted(q_seg, np.arange(n), side="left")
    last_piece = np.searchsorted(q_seg, np.arange(n), side="right") - 1
    # an end of the stretch is anchored where it ends on a supported point of a move (a corner
    # or the path's end resting on the layer below), or where the path goes on straight over
    # supported extrusion: within a move (maximal stretch: the next piece is supported) or past a
    # joint, whose turn then counts in the stretch's straightness
    at0, at1 = f == first_piece[r0], l == last_piece[r1]
    via0 = at0 & ~end_ok[r0, 0] & ~path_start[r0]          # anchored past the joint before r0
    via1 = at1 & ~end_ok[r1, 1] & ~path_end[r1]            # past the joint after r1
    free0 = at0 & ~end_ok[r0, 0] & path_start[r0]
    free1 = at1 & ~end_ok[r1, 1] & path_end[r1]
    turned = cum_turn[r1] - cum_turn[r0] + np.where(via0, turn[r0], 0.0) \
        + np.where(via1, turn[np.minimum(r1 + 1, n - 1)], 0.0)
    length = np.bincount(sid, weights=q_len[bi])
    lut = np.array([feature_from_label(s) in BRIDGING for s in parsed.feature_labels] + [False])
    labelled = np.bincount(sid, weights=~lut[m.feature[rows[q_seg[bi]]]]) == 0
    # a closed path (a loop ending where it started) goes on through its seam: a stretch at its
    # end and one at its start are one stretch, anchored at their far ends
    p_first = np.flatnonzero(path_start)
    p_last = np.r_[p_first[1:] - 1, n - 1]
    closed = (p_last > p_first) & np.all(np.abs(b[p_last] - a[p_first]) < 1e-3, axis=1)
    pa, pb = p_first[closed], p_last[closed]                  # loops: first and last row
    s_first = np.searchsorted(f, first_piece[pa])             # the stretch starting the loop, if any
    s_last = np.searchsorted(l, last_piece[pb])               # the stretch ending it
    ok = (s_first < len(f)) & (s_last < len(l))
    ok[ok] &= (f[s_first[ok]] == first_piece[pa[ok]]) & (l[s_last[ok]] == last_piece[pb[ok]]) \
        & (s_first[ok] != s_last[ok])
    sb, se = s_first[ok], s_last[ok]                          # sb continues se through the seam
    seam = np.abs((ang[pa[ok]] - ang[pb[ok]] + math.pi) % (2 * math.pi) - math.pi)
    inner = cum_turn[r1] - cum_turn[r0]
    turned[se] = turned[sb] = (inner[se] + np.where(via0[se], turn[r0[se]], 0.0) + seam + inner[sb]
                               + np.where(via1[sb], turn[np.minimum(r1[sb] + 1, n - 1)], 0.0))
    free0[sb], free1[se] = free0[se], free1[sb]
    length[se] = length[sb] = length[se] + length[sb]
    labelled[se] = labelled[sb] = labelled[se] & labelled[sb]
    straight = turned <= math.radians(BRIDGE_TURN_DEG) + 1e-9
    excused = ~free0 & ~free1 & straight & (labelled | (length <= max_span_mm + 1e-9))
    ex = bi[excused[sid]]
    report.excused_bridge_mm = float(q_len[ex].sum())
    labels = list(parsed.feature_labels) + [""]
    fe = m.feature[rows[q_seg[ex]]]
    per = np.bincount(np.where(fe < 0, len(labels) - 1, fe), weights=q_len[ex], minlength=len(labels))
    report.excused_by_feature = {labels[k]: float(v) for k, v in enumerate(per) if v > 0}
    keep = bi[~excused[sid]]
    return np.bincount(q_seg[keep], weights=q_len[keep], minlength=n)

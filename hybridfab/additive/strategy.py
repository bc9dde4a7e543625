"""Print strategy (thesis §3.4): layer by layer, part by part in height bands, or one by one.

``layer``
    every part rises one layer at a time; the nozzle is always at the top of the print, so no
    head box reaches a neighbour: collision regions are the rectangles plus spacing. Always
    possible; one inter-part move per part and layer.
``band``
    each part is printed band by band, band height ``dz``: while band k of one part is
    printed (nozzle from ``z_k`` to ``z_k + dz``), every other part is at most ``z_k + dz``
    tall, so a box can reach it only when its lowest point is less than ``dz`` (plus the
    vertical clearance) above the tip. Such boxes grow the collision regions; boxes spanning X
    (the gantry) cannot be avoided, so ``dz <= gantry clearance - z_clearance``. Candidate
    band heights are the non-spanning boxes' heights (minus the clearance, a box at exactly
    the band height never reaches) and the gantry's: each trades bigger regions for fewer bands.
``sequential``
    one part after another: while part j is printed, the earlier parts stand at full height. A
    finished part is safe when it is lower than a box's lowest point, or outside the region the
    box covers over j (the gantry spans X but covers only a band in Y): an order-dependent rule
    per pair (:func:`sequential_order`). Before positions are known, the parts taller than the
    gantry clearance must be able to stand apart along Y (their depths and ``column_gap_mm``
    gaps within the bed depth); the layout's sequential pack stage then chooses positions and
    print order together. Without such parts the boxes lower than the tallest earlier part grow
    the regions.

``choose_strategy`` estimates the inter-part travel time of each feasible strategy (a simple
model: moves of the average neighbour distance with the machine's travel trapezoid, plus the Z
moves), and ``auto`` takes the least; the reason names the numbers. The print-plan stage
refines the estimate from the real tour and slicing.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from hybridfab.additive.collision import head_growth_mm, reaching_boxes
from hybridfab.errors import UserError
from hybridfab.machine import HeadBox, Machine

STRATEGY_NAMES = ("layer", "band", "sequential")
Z_HOP_MM = 0.4


@dataclass(frozen=True)
class StrategyChoice:
    name: str
    growth_mm: tuple[float, float]           # head growth per side (x, y) of every region
    band_height_mm: float | None = None      # band strategy only
    band_heights_mm: tuple[float, ...] = ()  # tops of the bands (band strategy)
    boxes: tuple[str, ...] = ()              # head boxes the regions are grown by
    order: tuple[int, ...] = ()              # sequential: part print order (shortest first)
    estimate_s: float = 0.0                  # estimated inter-part travel time
    column_gap_mm: float | None = None       # sequential with parts above a box: Y column, this gap
    reason: str = ""
    alternatives: dict = field(default_factory=dict)  # name -> estimate_s or why infeasible

    def to_dict(self) -> dict:
        return {"name": self.name, "band_heights_mm": list(self.band_heights_mm),
                "band_height_mm": self.band_height_mm, "growth_mm": list(self.growth_mm),
                "boxes": list(self.boxes), "order": list(self.order),
                "estimate_s": self.estimate_s, "reason": self.reason,
                "column_gap_mm": self.column_gap_mm,
                "alternatives": self.alternatives}


def _move_time_s(d_mm: float, v: float, a: float) -> float:
    d = abs(d_mm)
    if d <= v * v / a:
        return 2 * math.sqrt(d / a)
    return d / v + v / a


class _Timer:
    def __init__(self, machine: Machine):
        m = machine.motion
        self.v_xy = min(m.travel_speed_mm_s, m.max_feed_mm_s.x, m.max_feed_mm_s.y)
        self.a_xy = min(m.accel_travel_mm_s2, m.max_accel_mm_s2.x, m.max_accel_mm_s2.y)
        self.v_z, self.a_z = m.max_feed_mm_s.z, m.max_accel_mm_s2.z

    def xy(self, d):
        return _move_time_s(d, self.v_xy, self.a_xy)

    def z(self, d):
        return _move_time_s(d, self.v_z, self.a_z)


def band_limit_mm(machine: Machine, z_clearance_mm: float = 1.0) -> float:
    """The tallest band: under the boxes spanning X (the gantry) less the vertical clearance,
    or the build height when nothing spans X. Not positive: no band is possible."""
    g = machine.gantry_clearance_mm
    return g - z_clearance_mm if math.isfinite(g) else float(machine.bed.z_mm)


def band_infeasible(machine: Machine, dz_mm: float, z_clearance_mm: float = 1.0, *, bboxes=None,
                    sizes_mm=None, spacing_mm: float = 0.0, margin_mm: float = 1.0, names=None) -> str:
    """'' when the parts may be printed in bands of ``dz_mm``, else why (one sentence).

    The one band rule, before and after placement: ``dz_mm`` must fit under the gantry
    (:func:`band_limit_mm`), and the head boxes that reach a neighbour at most ``dz_mm``
    higher than the tip (:func:`~hybridfab.additive.collision.reaching_boxes`) must miss every
    other part. On a placed plate (``bboxes``, rows x0, y0, x1, y1) each pair of parts must be
    farther apart than those boxes reach plus ``margin_mm``; before placement (``sizes_mm``)
    the parts' regions, grown per side by half that reach plus ``spacing_mm``, must fit on the
    bed (else no placement can keep them apart)."""
    limit = band_limit_mm(machine, z_clearance_mm)
    if limit <= 0:
        return (f"the gantry clearance {machine.gantry_clearance_mm:g} mm less the {z_clearance_mm:g} mm "
                f"vertical clearance leaves no room for a band")
    if dz_mm <= 0:
        return f"a band height must be positive, got {dz_mm:g} mm"
    boxes = reaching_boxes(machine.head.boxes, dz_mm, z_clearance_mm)
    if not boxes:
        return ""
    which = f"with {dz_mm:g} mm bands head box {'/'.join(b.name for b in boxes)}"
    if bboxes is not None:
        bb = np.asarray(bboxes, dtype=float)
        names = list(names) if names is not None else [f"part {i}" for i in range(len(bb))]
        rx = max(max(abs(b.x_min_mm), abs(b.x_max_mm)) for b in boxes) + margin_mm
        ry = max(max(abs(b.y_min_mm), abs(b.y_max_mm)) for b in boxes) + margin_mm
        for i in range(len(bb)):
            for j in range(i + 1, len(bb)):
                a, b = bb[i], bb[j]
                gx = max(b[0] - a[2], a[0] - b[2])
                gy = max(b[1] - a[3], a[1] - b[3])
                if gx <= rx and gy <= ry:
                    return (f"{which} reaches {max(rx, ry):.1f} mm (margin included): parts too close "
                            f"for bands, {names[i]} and {names[j]} are only {max(gx, gy):.1f} mm apart")
        return ""
    S = np.asarray(sizes_mm, dtype=float)
    usable = np.array([machine.bed.x_mm, machine.bed.y_mm], float)
    reg = S + 2 * head_growth_mm(boxes) + spacing_mm
    if (np.sum(np.prod(reg, axis=1)) <= np.prod(usable)
            and np.all((reg <= usable).all(axis=1) | (reg[:, ::-1] <= usable).all(axis=1))):
        return ""
    return f"{which} grows the parts' regions so that they do not fit on the bed"


def _band_options(machine: Machine, z_clearance_mm: float) -> list[tuple[float, list]]:
    """(band height, boxes that grow the regions) per candidate band height: the non-spanning
    boxes' heights less the clearance, and :func:`band_limit_mm`."""
    boxes = machine.head.boxes
    limit = machine.gantry_clearance_mm - z_clearance_mm
    cands = {b.z_min_mm - z_clearance_mm for b in boxes if not b.spans_x and b.z_min_mm > z_clearance_mm}
    cands.add(band_limit_mm(machine, z_clearance_mm))
    out = []
    for dz in sorted(c for c in cands if 0 < c <= limit + 1e-9):
        out.append((dz, reaching_boxes(boxes, dz, z_clearance_mm)))
    return out


@dataclass(frozen=True)
class SequentialConflict:
    """Finished part ``earlier`` meets head box ``box`` while part ``later`` is printed."""

    earlier: int
    later: int
    box: str
    z_min_mm: float


def _sweep(b: HeadBox, rect, margin_mm: float) -> tuple[float, float, float, float]:
    """xy region a head box covers while the nozzle is anywhere over ``rect`` (x0, y0, x1, y1)."""
    x0, y0, x1, y1 = rect
    if b.spans_x:
        return -math.inf, y0 + b.y_min_mm - margin_mm, math.inf, y1 + b.y_max_mm + margin_mm
    return (x0 + b.x_min_mm - margin_mm, y0 + b.y_min_mm - margin_mm,
            x1 + b.x_max_mm + margin_mm, y1 + b.y_max_mm + margin_mm)


def _overlap(a, b, tol: float = 1e-6) -> bool:
    """Rectangles (x0, y0, x1, y1) share more than a boundary (``tol`` mm of rounding)."""
    return a[0] < b[2] - tol and b[0] < a[2] - tol and a[1] < b[3] - tol and b[1] < a[3] - tol


def pair_conflict(i: int, j: int, heights_mm, bboxes, boxes, *, z_clearance_mm: float = 1.0,
                  margin_mm: float = 1.0) -> HeadBox | None:
    """The first head box that hits finished part ``i`` (full height) while part ``j`` is
    printed after it, or None when ``i`` is safe.

    While the nozzle is over j's rectangle at height z (from j's first layer, about 0, up), a
    box whose lowest point is ``z_min`` above the tip covers ``rect_j (+) box`` (the whole X
    for a box spanning X) from ``z + z_min`` up. It misses i when i is lower than
    ``z_min - z_clearance`` (the lowest nozzle height is the binding one) or when i's rectangle
    is outside that region (grown by ``margin_mm``). The travel into j is lifted above what it
    passes (:func:`travel_height_mm`), and its last, vertical leg lies over j's rectangle: it is
    covered by the same region."""
    H = np.asarray(heights_mm, dtype=float)
    bb = np.asarray(bboxes, dtype=float)
    tip = HeadBox(name="nozzle tip", z_min_mm=0.0)
    for b in (tip, *boxes):
        if H[i] <= b.z_min_mm - z_clearance_mm + 1e-9:
            continue
        if _overlap(bb[i], _sweep(b, bb[j], margin_mm)):
            return b
    return None


def travel_height_mm(p_rect, q_rect, heights_mm, bboxes, boxes, *, hop_mm: float = 1.0,
                     margin_mm: float = 1.0) -> float:
    """Lowest travel height from anywhere over ``p_rect`` to anywhere over ``q_rect`` above parts
    printed to ``heights_mm`` (0: not printed): every box swept over the two rectangles' bounding
    box clears every part it passes by ``hop_mm``. A bound of the plan's own travel height
    (:class:`~hybridfab.additive.transitions.Clearance` takes the real straight path)."""
    H = np.asarray(heights_mm, dtype=float)
    bb = np.asarray(bboxes, dtype=float)
    span = (min(p_rect[0], q_rect[0]), min(p_rect[1], q_rect[1]),
            max(p_rect[2], q_rect[2]), max(p_rect[3], q_rect[3]))
    need = 0.0
    tip = HeadBox(name="nozzle tip", z_min_mm=0.0)
    for b in (tip, *boxes):
        region = _sweep(b, span, margin_mm)
        for k in np.flatnonzero(H > 0):
            if _overlap(bb[k], region):
                need = max(need, float(H[k]) + hop_mm - b.z_min_mm)
    return need


def sequential_order(heights_mm, machine: Machine, z_clearance_mm: float, names, bboxes=None, *,
                     sizes_mm=None, margin_mm: float = 1.0, hop_mm: float = 1.0, prefer=None
                     ) -> tuple[np.ndarray, float, str]:
    """One by one: the print order, the tallest part printed before another (the head boxes
    reaching below it must clear the others), and why the strategy is impossible ('' if it is
    not). The one feasibility rule of the strategy for the layout's estimate and the plan.

    With the parts' rectangles ``bboxes`` ((n, 4) xmin, ymin, xmax, ymax in the bed frame) the
    rule is exact for the head boxes: for every pair printed in that order, :func:`pair_conflict`
    finds no box. A pair safe in one order only fixes that order; a pair safe in neither makes
    the plate infeasible (the reason names the pair and the box). The order is a topological
    order of those constraints, shortest part first among the free ones (then by Y), so the
    tallest parts go last; the travel between consecutive parts must stay below the machine's Z
    travel (:func:`travel_height_mm`). ``prefer`` (a print order, e.g. the layout's) is kept when
    every pair allows it.

    Without positions (the layout's estimate, before packing) the parts taller than the gantry
    clearance must stand apart along Y pairwise, with gaps of the boxes' Y reach
    (:func:`column_gap_mm`); ``sizes_mm`` ((n, 2)) says whether their column fits the bed depth
    (a necessary condition: the sequential pack stage decides).
    Without sizes either: every part but the last below the gantry clearance."""
    H = np.asarray(heights_mm, dtype=float)
    n = len(H)
    order = np.argsort(H, kind="stable")
    if n == 0:
        return order, 0.0, ""
    boxes = machine.head.boxes
    gantry = machine.gantry_clearance_mm
    limit = gantry - z_clearance_mm
    if bboxes is None:
        earlier = order[:-1]
        too_tall = [int(i) for i in earlier if H[i] > limit + 1e-9]
        top = float(H[earlier].max()) if len(earlier) else 0.0
        if not too_tall:
            return order, top, ""
        if sizes_mm is None:
            i = max(too_tall, key=lambda k: H[k])
            return order, float("nan"), (f"sequential printing needs every part but the last below the "
                                         f"gantry clearance {gantry:g} mm - {z_clearance_mm:g} mm of machine "
                                         f"{machine.name!r} unless the parts stand in a column along Y; "
                                         f"{names[i]} is {H[i]:.1f} mm tall")
        S = np.asarray(sizes_mm, dtype=float)
        gap = column_gap_mm(machine, top, z_clearance_mm, margin_mm)
        # the parts above the gantry clearance must stand apart along Y pairwise, whichever is
        # printed first (the others only keep clear of the finite boxes): a necessary condition
        tall = H > limit + 1e-9
        k = int(np.count_nonzero(tall))
        need = float(S[tall, 1].sum() + gap * (k - 1))
        if need > machine.bed.y_mm + 1e-9 or S[:, 0].max() > machine.bed.x_mm + 1e-9:
            i = max(too_tall, key=lambda k: H[k])
            return order, float("nan"), (f"{names[i]} is {H[i]:.1f} mm tall, above the gantry clearance "
                                         f"{gantry:g} mm - {z_clearance_mm:g} mm of machine {machine.name!r}: "
                                         f"the {k} parts above it must stand apart along Y (a column along Y) "
                                         f"with {gap:g} mm gaps, which needs {need:.1f} mm of the "
                                         f"{machine.bed.y_mm:g} mm bed depth")
        return order, top, ""
    bb = np.asarray(bboxes, dtype=float)
    kw = dict(z_clearance_mm=z_clearance_mm, margin_mm=margin_mm)
    before: list[set[int]] = [set() for _ in range(n)]     # parts that must be printed before k
    for a in range(n):
        for b in range(a + 1, n):
            ab = pair_conflict(a, b, H, bb, boxes, **kw)   # a finished while b is printed
            ba = pair_conflict(b, a, H, bb, boxes, **kw)
            if ab is not None and ba is not None:
                lo, hi = (a, b) if H[a] <= H[b] else (b, a)
                box = ab if lo == a else ba
                return order, float("nan"), (
                    f"{names[lo]} and {names[hi]} cannot be printed one after the other in either "
                    f"order: head box {box.name!r} ({box.z_min_mm:g} mm above the tip) reaches "
                    f"{names[lo]} ({H[lo]:.1f} mm tall) while {names[hi]} is printed; move them "
                    f"apart along Y")
            if ab is not None:
                before[a].add(b)
            elif ba is not None:
                before[b].add(a)
    import heapq

    # the order the layout chose (the sequential pack stage's tour), when every pair allows it
    pos = {int(k): r for r, k in enumerate(prefer)} if prefer is not None and len(prefer) == n else None
    if pos is not None and sorted(pos) == list(range(n)) and all(pos[b] < pos[k] for k in range(n) for b in before[k]):
        rank = [pos[k] for k in range(n)]
    else:
        rank = [0] * n
    key = [(rank[k], float(H[k]), float(bb[k, 1]), k) for k in range(n)]
    heap = [key[k] for k in range(n) if not before[k]]
    heapq.heapify(heap)
    done: list[int] = []
    waiting = {k: set(before[k]) for k in range(n)}
    while heap:
        *_, k = heapq.heappop(heap)
        done.append(k)
        for m in range(n):
            if k in waiting[m]:
                waiting[m].discard(k)
                if not waiting[m] and m not in done:
                    heapq.heappush(heap, key[m])
    if len(done) < n:
        rest = [k for k in range(n) if k not in done]
        a = rest[0]
        b = next(iter(waiting[a]))
        return order, float("nan"), (f"no one-by-one order exists: {names[a]} must be printed after "
                                     f"{names[b]} and, through the other parts, before it")
    order = np.array(done, dtype=int)
    Hs = np.zeros(n)
    z_max = machine.limits[2][1]
    for p, q in zip(order[:-1], order[1:]):
        Hs[p] = H[p]
        zt = travel_height_mm(bb[p], bb[q], Hs, bb, boxes, hop_mm=hop_mm, margin_mm=margin_mm)
        if zt > z_max + 1e-9:
            return order, float("nan"), (f"the travel from {names[p]} to {names[q]} must lift to "
                                         f"{zt:.1f} mm, above the {z_max:g} mm Z travel of machine "
                                         f"{machine.name!r}")
    return order, float(H[order[:-1]].max()) if n > 1 else 0.0, ""


def column_gap_mm(machine: Machine, top_mm: float, z_clearance_mm: float = 1.0,
                  margin_mm: float = 1.0) -> float:
    """Y gap between consecutive parts of a one-by-one column: the largest Y reach of the head
    boxes that reach below ``top_mm`` (the tallest part printed before another), plus the margin."""
    reach = [max(abs(b.y_min_mm), abs(b.y_max_mm)) for b in machine.head.boxes
             if b.z_min_mm < top_mm + z_clearance_mm]
    return (max(reach) + margin_mm) if reach else 0.0


def evaluate_strategies(heights_mm, sizes_mm, machine: Machine, *, spacing_mm: float,
                        z_clearance_mm: float = 1.0, layer_height_mm: float = 0.2,
                        names=None) -> dict[str, StrategyChoice | str]:
    """Every strategy as a :class:`StrategyChoice`, or a string saying why it is infeasible."""
    H = np.asarray(heights_mm, dtype=float)
    S = np.asarray(sizes_mm, dtype=float)
    n = len(H)
    names = list(names) if names is not None else [f"part {i}" for i in range(n)]
    t = _Timer(machine)
    usable = np.array([machine.bed.x_mm, machine.bed.y_mm], float)

    def fits(growth) -> bool:
        reg = S + 2 * np.asarray(growth) + spacing_mm
        return bool(np.sum(np.prod(reg, axis=1)) <= np.prod(usable)
                    and np.all((reg <= usable).all(axis=1) | (reg[:, ::-1] <= usable).all(axis=1)))

    def move_s(growth) -> float:
        # neighbours about one region apart: the mean side of a grown region
        reg = S + 2 * np.asarray(growth) + spacing_mm
        return t.xy(float(np.mean(np.sqrt(np.prod(reg, axis=1))))) if n > 1 else 0.0

    out: dict[str, StrategyChoice | str] = {}
    hop = 2 * t.z(Z_HOP_MM)
    # layer by layer: one move per part and layer
    moves = float(np.sum(np.ceil(H / layer_height_mm))) if n > 1 else 0.0
    est = moves * (move_s((0, 0)) + hop)
    out["layer"] = StrategyChoice("layer", (0.0, 0.0), estimate_s=est,
                                  reason=f"{moves:.0f} inter-part moves (one per part and layer)")
    # bands
    best = None
    why_band = band_infeasible(machine, band_limit_mm(machine, z_clearance_mm), z_clearance_mm, sizes_mm=S,
                               spacing_mm=spacing_mm)
    for dz, boxes in _band_options(machine, z_clearance_mm):
        g = head_growth_mm(boxes)
        why = band_infeasible(machine, dz, z_clearance_mm, sizes_mm=S, spacing_mm=spacing_mm)
        if why:
            why_band = why
            continue
        n_bands = np.ceil(H / dz)
        moves = float(np.sum(n_bands)) if n > 1 else 0.0
        est = moves * (move_s(g) + hop + t.z(dz))
        tops = tuple(float(min(dz * (k + 1), H.max())) for k in range(int(np.ceil(H.max() / dz))))
        c = StrategyChoice("band", (float(g[0]), float(g[1])), band_height_mm=float(dz),
                           band_heights_mm=tops, boxes=tuple(b.name for b in boxes), estimate_s=est,
                           reason=f"{moves:.0f} inter-part moves in {dz:g} mm bands")
        if best is None or c.estimate_s < best.estimate_s:
            best = c
    out["band"] = best if best is not None else why_band
    # one by one, shortest first (the tallest last: nothing is printed after it)
    order, top, why = sequential_order(H, machine, z_clearance_mm, names, sizes_mm=S)
    if why:
        out["sequential"] = why
    else:
        boxes = reaching_boxes(machine.head.boxes, top, z_clearance_mm)
        g = head_growth_mm(boxes)
        column = None
        if n > 1 and top > machine.gantry_clearance_mm - z_clearance_mm + 1e-9:
            # the gantry reaches the earlier parts: a column along Y in print order
            column = max(column_gap_mm(machine, top, z_clearance_mm), 2 * float(g[1]) + spacing_mm)
            tall = H > machine.gantry_clearance_mm - z_clearance_mm + 1e-9
            depth = float(S[tall, 1].sum() + column * (np.count_nonzero(tall) - 1))
        if column is not None and depth > machine.bed.y_mm + 1e-9:
            out["sequential"] = (f"the parts taller than the gantry clearance {machine.gantry_clearance_mm:g} mm "
                                 f"- {z_clearance_mm:g} mm must stand apart along Y (a column along Y) with "
                                 f"{column:g} mm gaps, which needs {depth:.1f} mm of the {machine.bed.y_mm:g} mm "
                                 f"bed depth")
        elif column is None and not fits(g):
            out["sequential"] = (f"sequential printing grows the regions by "
                                 f"{', '.join(b.name for b in boxes)} and they do not fit on the bed")
        else:
            est = sum(move_s(g) + t.z(float(H[i])) for i in order[:-1]) if n > 1 else 0.0
            where = (f"; the tall parts apart along Y (a column along Y) with {column:g} mm gaps, positions and "
                     f"order chosen by the sequential pack stage" if column is not None else "")
            out["sequential"] = StrategyChoice(
                "sequential", (float(g[0]), float(g[1])), boxes=tuple(b.name for b in boxes),
                order=tuple(int(i) for i in order), estimate_s=float(est), column_gap_mm=column,
                reason=f"{max(n - 1, 0)} inter-part moves (one per part){where}")
    return out


def choose_strategy(requested: str, heights_mm, sizes_mm, machine: Machine, *, spacing_mm: float,
                    z_clearance_mm: float = 1.0, layer_height_mm: float = 0.2,
                    names=None) -> list[StrategyChoice]:
    """The strategies to try, best first: only the requested one, or for ``auto`` every
    feasible one by estimated time. Raises UserError when the request is infeasible."""
    H = np.asarray(heights_mm, dtype=float)
    names = list(names) if names is not None else [f"part {i}" for i in range(len(H))]
    tall = np.nonzero(H > machine.bed.z_mm + 1e-9)[0]
    if len(tall):
        i = int(tall[0])
        raise UserError(f"{names[i]} is {H[i]:.1f} mm tall, above the {machine.bed.z_mm:g} mm build "
                        f"height of machine {machine.name!r}")
    all_s = evaluate_strategies(H, sizes_mm, machine, spacing_mm=spacing_mm,
                                z_clearance_mm=z_clearance_mm, layer_height_mm=layer_height_mm,
                                names=names)
    alts = {k: (round(v.estimate_s, 3) if isinstance(v, StrategyChoice) else v) for k, v in all_s.items()}
    if requested != "auto":
        if requested not in all_s:
            raise UserError(f"unknown strategy {requested!r}; use auto, {', '.join(STRATEGY_NAMES)}")
        c = all_s[requested]
        if isinstance(c, str):
            raise UserError(f"strategy {requested!r} is impossible: {c}")
        return [_with(c, f"requested; estimated inter-part travel {c.estimate_s:.1f} s ({c.reason})",
                      alts)]
    ok = sorted((v for v in all_s.values() if isinstance(v, StrategyChoice)), key=lambda c: c.estimate_s)
    summary = "; ".join(f"{k} {v:.1f} s" if isinstance(v, float) else f"{k} impossible ({v})"
                        for k, v in alts.items())
    out = []
    for c in ok:
        out.append(_with(c, f"auto: least estimated inter-part travel time among the feasible "
                            f"strategies ({c.reason}); estimates: {summary}", alts))
    return out


def _with(c: StrategyChoice, reason: str, alts: dict) -> StrategyChoice:
    from dataclasses import replace

    return replace(c, reason=reason, alternatives=alts)

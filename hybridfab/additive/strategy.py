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
    one part after another, shortest first: while part j is printed, the earlier parts stand at
    full height. Every box lower than the tallest earlier part grows the regions, and every
    part but the last must stay below the gantry clearance.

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
from hybridfab.machine import Machine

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
    reason: str = ""
    alternatives: dict = field(default_factory=dict)  # name -> estimate_s or why infeasible

    def to_dict(self) -> dict:
        return {"name": self.name, "band_heights_mm": list(self.band_heights_mm),
                "band_height_mm": self.band_height_mm, "growth_mm": list(self.growth_mm),
                "boxes": list(self.boxes), "order": list(self.order),
                "estimate_s": self.estimate_s, "reason": self.reason,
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


def _band_options(machine: Machine, z_clearance_mm: float) -> list[tuple[float, list]]:
    """(band height, boxes that grow the regions) per candidate band height."""
    boxes = machine.head.boxes
    limit = machine.gantry_clearance_mm - z_clearance_mm
    cands = {b.z_min_mm - z_clearance_mm for b in boxes if not b.spans_x and b.z_min_mm > z_clearance_mm}
    if math.isfinite(limit):
        cands.add(limit)
    else:
        cands.add(float(machine.bed.z_mm))
    out = []
    for dz in sorted(c for c in cands if 0 < c <= limit + 1e-9):
        out.append((dz, reaching_boxes(boxes, dz, z_clearance_mm)))
    return out


def sequential_order(heights_mm, machine: Machine, z_clearance_mm: float, names) -> tuple[np.ndarray, float, str]:
    """One by one, shortest first (the tallest last: nothing is printed after it): the order, the
    tallest part printed before another (the head boxes reaching below it must clear the
    others), and why the strategy is impossible ('' if it is not). The one feasibility rule of
    the strategy for both the layout's estimate and the plan's sequencing."""
    H = np.asarray(heights_mm, dtype=float)
    order = np.argsort(H, kind="stable")
    gantry = machine.gantry_clearance_mm
    limit = gantry - z_clearance_mm
    earlier = order[:-1]
    too_tall = [int(i) for i in earlier if H[i] > limit + 1e-9]
    if too_tall:
        i = max(too_tall, key=lambda k: H[k])
        return order, float("nan"), (f"sequential printing needs every part but the last below the gantry "
                                     f"clearance {gantry:g} mm - {z_clearance_mm:g} mm of machine "
                                     f"{machine.name!r}; {names[i]} is {H[i]:.1f} mm tall")
    return order, float(H[earlier].max()) if len(earlier) else 0.0, ""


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
    why_band = "no head box leaves room for a band (gantry clearance too low)"
    for dz, boxes in _band_options(machine, z_clearance_mm):
        g = head_growth_mm(boxes)
        if not fits(g):
            why_band = (f"with {dz:g} mm bands the regions grown by {', '.join(b.name for b in boxes)} "
                        f"do not fit on the bed")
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
    order, top, why = sequential_order(H, machine, z_clearance_mm, names)
    if why:
        out["sequential"] = why
    else:
        boxes = reaching_boxes(machine.head.boxes, top, z_clearance_mm)
        g = head_growth_mm(boxes)
        if not fits(g):
            out["sequential"] = (f"sequential printing grows the regions by "
                                 f"{', '.join(b.name for b in boxes)} and they do not fit on the bed")
        else:
            est = sum(move_s(g) + t.z(float(H[i])) for i in order[:-1]) if n > 1 else 0.0
            out["sequential"] = StrategyChoice(
                "sequential", (float(g[0]), float(g[1])), boxes=tuple(b.name for b in boxes),
                order=tuple(int(i) for i in order), estimate_s=float(est),
                reason=f"{max(n - 1, 0)} inter-part moves (one per part)")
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

"""Print-time estimation: the motion planner of :mod:`hybridfab.gcode.planner` over a move stream.

The core works on plain arrays (:func:`estimate_moves`): per row an XYZE delta, a feed rate,
a :class:`~hybridfab.gcode.moves.Kind`, a dwell, part and layer labels, and the limit-changing
commands (M201/M203/M204/M205) keyed by row. :func:`estimate_parsed` adapts a
:class:`~hybridfab.gcode.moves.ParsedGCode` and reads PrusaSlicer's configuration footer for the
limits when it is there. The breakdown: printing (extruding moves), travel, inter-part
transitions (the non-printing moves between printing in one part and printing in another),
other (dwell, heating) and -- when a minimum layer time is given -- the cooling slowdown: layers
shorter than it have their printing moves slowed (not below ``min_print_speed_mm_s``) until
they last that long, as a slicer's cooling logic does.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from hybridfab.gcode.moves import Kind, ParsedGCode
from hybridfab.gcode.planner import PlannerLimits, TimeMachine

_AXES = "XYZE"
#: commands after which the planner stops (PrusaSlicer's simulate_st_synchronize)
SYNC_CODES = frozenset({"G4", "M400", "M109", "M190", "M191", "M600", "M1", "M0"})
HEATING_CODES = frozenset({"M109", "M190", "M191"})


@dataclass
class Estimate:
    """The estimated print time and its breakdown (seconds)."""

    total_s: float
    print_s: float
    travel_s: float
    transition_s: float
    other_s: float
    cooling_s: float
    transitions: int
    layer_s: list = field(default_factory=list)
    part_print_s: dict = field(default_factory=dict)
    row_time_s: np.ndarray | None = None
    limits_source: str = ""
    limits: dict = field(default_factory=dict)
    reference_s: float | None = None       # the producer's own estimate, when the file has one

    def to_dict(self) -> dict:
        d = {k: getattr(self, k) for k in ("total_s", "print_s", "travel_s", "transition_s", "other_s",
                                            "cooling_s", "transitions", "limits_source", "limits",
                                            "reference_s")}
        d["layers"] = len(self.layer_s)
        d["part_print_s"] = {str(k): v for k, v in self.part_print_s.items()}
        if self.reference_s:
            d["vs_reference"] = self.total_s / self.reference_s - 1.0
        return d


def limits_from_machine(machine) -> PlannerLimits:
    """Planner limits from a :class:`hybridfab.machine.Machine` profile."""
    m = machine.motion
    return PlannerLimits(
        max_feed_mm_s=list(m.max_feed_mm_s.as_tuple()), max_accel_mm_s2=list(m.max_accel_mm_s2.as_tuple()),
        jerk_mm_s=list(m.jerk_mm_s.as_tuple()), accel_print_mm_s2=m.accel_print_mm_s2,
        accel_travel_mm_s2=m.accel_travel_mm_s2, accel_retract_mm_s2=m.accel_retract_mm_s2,
        min_travel_rate_mm_s=m.min_travel_rate_mm_s, min_extruding_rate_mm_s=m.min_extruding_rate_mm_s,
        corner_model=m.corner_model, junction_deviation_mm=m.junction_deviation_mm,
        square_corner_velocity_mm_s=m.square_corner_velocity_mm_s, minimum_cruise_ratio=m.minimum_cruise_ratio,
        cap_print_mm_s2=m.accel_print_mm_s2, cap_travel_mm_s2=m.accel_travel_mm_s2,
        cap_retract_mm_s2=m.accel_retract_mm_s2)


def _first(config: dict, key: str) -> float | None:
    v = config.get(key)
    if v is None or v == "":
        return None
    try:
        return float(str(v).split(",")[0])
    except ValueError:
        return None


def limits_from_prusa_config(config: dict, base: PlannerLimits) -> tuple[PlannerLimits, list[str]]:
    """Limits from PrusaSlicer's ``; machine_max_...`` footer (normal mode, the first value of each
    pair); returns the limits and the keys read. ``machine_limits_usage = ignore`` reads nothing."""
    lim = base.copy()
    if config.get("machine_limits_usage", "") == "ignore":
        return lim, []
    used = []

    def get(key):
        v = _first(config, key)
        if v is not None:
            used.append(key)
        return v

    for k, ax in enumerate("xyze"):
        for attr, key in (("max_feed_mm_s", f"machine_max_feedrate_{ax}"),
                          ("max_accel_mm_s2", f"machine_max_acceleration_{ax}"),
                          ("jerk_mm_s", f"machine_max_jerk_{ax}")):
            v = get(key)
            if v is not None:
                getattr(lim, attr)[k] = v
    for attr, cap, key, default in (
            ("accel_print_mm_s2", "cap_print_mm_s2", "machine_max_acceleration_extruding", 1500.0),
            ("accel_travel_mm_s2", "cap_travel_mm_s2", "machine_max_acceleration_travel", 1250.0),
            ("accel_retract_mm_s2", "cap_retract_mm_s2", "machine_max_acceleration_retracting", 1500.0)):
        v = get(key)
        if v is not None:
            setattr(lim, cap, v)
            setattr(lim, attr, v if v > 0 else default)
    for attr, key in (("min_travel_rate_mm_s", "machine_min_travel_rate"),
                      ("min_extruding_rate_mm_s", "machine_min_extruding_rate")):
        v = get(key)
        if v is not None:
            setattr(lim, attr, v)
    jd = get("machine_max_junction_deviation")
    if jd is not None and jd > 0:
        lim.corner_model = "junction_deviation"
        lim.junction_deviation_mm = jd
    elif used:
        lim.corner_model = "jerk"
    return lim, used


def _apply_command(lim: PlannerLimits, code: str, p: dict, *, envelope: bool, mm_min: bool) -> None:
    """M201/M203/M204/M205 as PrusaSlicer's GCodeProcessor applies them."""

    def capped(value, cap):
        return value if cap == 0 else min(value, cap)

    if code == "M204":
        if "S" in p:    # legacy: print and travel; with T also retract
            lim.accel_print_mm_s2 = capped(p["S"], lim.cap_print_mm_s2)
            lim.accel_travel_mm_s2 = capped(p["S"], lim.cap_travel_mm_s2 or lim.cap_print_mm_s2)
            if "T" in p:
                lim.accel_retract_mm_s2 = capped(p["T"], lim.cap_retract_mm_s2)
        else:
            if "P" in p:
                lim.accel_print_mm_s2 = capped(p["P"], lim.cap_print_mm_s2)
            if "R" in p:
                lim.accel_retract_mm_s2 = capped(p["R"], lim.cap_retract_mm_s2)
            if "T" in p:
                lim.accel_travel_mm_s2 = capped(p["T"], lim.cap_travel_mm_s2 or lim.cap_print_mm_s2)
        return
    if not envelope:
        return
    if code == "M201":
        for k, ax in enumerate(_AXES):
            if ax in p:
                lim.max_accel_mm_s2[k] = p[ax]
    elif code == "M203":
        for k, ax in enumerate(_AXES):
            if ax in p:
                lim.max_feed_mm_s[k] = p[ax] / 60.0 if mm_min else p[ax]
    elif code == "M205":
        for k, ax in enumerate(_AXES):
            if ax in p:
                lim.jerk_mm_s[k] = p[ax]
        if "S" in p:
            lim.min_extruding_rate_mm_s = p["S"]
        if "T" in p:
            lim.min_travel_rate_mm_s = p["T"]
        if "J" in p and p["J"] > 0:
            lim.corner_model = "junction_deviation"
            lim.junction_deviation_mm = p["J"]


def find_transitions(kind: np.ndarray, part: np.ndarray) -> np.ndarray:
    """(n,) int: for every row inside an inter-part transition the transition's index, else -1.

    A transition is the run of non-printing rows between a printing row of one part and the next
    printing row of another (both labelled).
    """
    kind = np.asarray(kind)
    part = np.asarray(part)
    out = np.full(kind.shape[0], -1, dtype=np.int64)
    pr = np.flatnonzero(kind == Kind.PRINT)
    if pr.size < 2:
        return out
    a, b = pr[:-1], pr[1:]
    sel = (part[a] != part[b]) & (part[a] >= 0) & (part[b] >= 0)
    for t, (i, j) in enumerate(zip(a[sel], b[sel])):
        out[i + 1:j] = t
    return out


def _cooling(times, kind, layer, feed, min_layer_time_s, min_speed) -> tuple[np.ndarray, float]:
    """Stretch printing rows of short layers (see the module docstring); new times, added s."""
    new = times.copy()
    added = 0.0
    if min_layer_time_s is None or min_layer_time_s <= 0:
        return new, 0.0
    lab = np.flatnonzero(layer >= 0)
    order = lab[np.argsort(layer[lab], kind="stable")]
    _, first = np.unique(layer[order], return_index=True)
    for rows in np.split(order, first[1:]):
        T = float(times[rows].sum())
        if T >= min_layer_time_s:
            continue
        pr = rows[kind[rows] == Kind.PRINT]
        if pr.size == 0:
            continue
        p = times[pr]
        kmax = np.maximum(1.0, feed[pr] / max(min_speed, 1e-9))
        need = min_layer_time_s - (T - p.sum())

        def stretched(k, p=p, kmax=kmax):
            return float(np.sum(p * np.minimum(k, kmax)))

        lo, hi = 1.0, float(kmax.max())
        if stretched(hi) <= need:
            k = hi
        else:
            for _ in range(60):
                mid = 0.5 * (lo + hi)
                lo, hi = (mid, hi) if stretched(mid) < need else (lo, mid)
            k = hi
        new[pr] = p * np.minimum(k, kmax)
        added += float(new[pr].sum() - p.sum())
    return new, added


def _row_actions(d, kind, dwell, codes, heating_s, travel_type, other):
    """Per row SKIP / SYNC / MOVE (see the reference loop), travel flags, and the other time."""
    from hybridfab.gcode.planner_fast import MOVE, SKIP, SYNC

    action = np.full(len(kind), MOVE, dtype=np.int64)
    travel = travel_type.copy()
    for i in np.flatnonzero(kind == int(Kind.OTHER)):
        code = codes[i]
        if code == "G28" and np.any(d[i, :3] != 0):
            travel[i] = True
            continue
        extra = float(dwell[i]) + (heating_s if code in HEATING_CODES else 0.0)
        if code in SYNC_CODES or extra > 0:
            action[i] = SYNC
            other[i] += extra
        else:
            action[i] = SKIP
    return action, travel


def _fast_times(d, feed, kind, dwell, codes, commands, limits, travel_type, other, *, envelope, mm_min,
                heating_s, lookahead):
    from hybridfab.gcode.planner_fast import limits_row, plan_times

    n = len(kind)
    action, travel = _row_actions(d, kind, dwell, codes, heating_s, travel_type, other)
    lim = limits.copy()
    table = [limits_row(lim)]
    changed = []
    for row in sorted(r for r in commands if 0 <= r < n):
        for code, params in commands[row]:
            _apply_command(lim, code, params, envelope=envelope, mm_min=mm_min)
        changed.append(row)
        table.append(limits_row(lim))
    lim_id = np.searchsorted(np.asarray(changed, dtype=np.int64), np.arange(n), side="right")
    return plan_times(d, feed, action, travel, lim_id, np.array(table), lookahead)


def _reference_times(d, feed, kind, dwell, codes, commands, limits, travel_type, other, *, envelope, mm_min,
                     heating_s, lookahead):
    n = len(kind)
    tm = TimeMachine(limits.copy(), lookahead=lookahead)
    dl = d.tolist()
    kl = kind.tolist()
    OTHER = int(Kind.OTHER)
    for i in range(n):
        for code, params in commands.get(i, ()):
            _apply_command(tm.limits, code, params, envelope=envelope, mm_min=mm_min)
        if kl[i] == OTHER:
            code = codes[i]
            if code == "G28" and any(dl[i][:3]):
                tm.add_move(i, tuple(dl[i]), float(feed[i]), True)
                continue
            extra = float(dwell[i]) + (heating_s if code in HEATING_CODES else 0.0)
            if code in SYNC_CODES or extra > 0:
                tm.synchronize()
                other[i] += extra
            continue
        tm.add_move(i, tuple(dl[i]), float(feed[i]), bool(travel_type[i]))
    tm.synchronize()
    times = np.zeros(n)
    for r, t in tm.times.items():
        times[r] += t
    return times


def estimate_moves(delta: np.ndarray, feed_mm_s: np.ndarray, kind: np.ndarray, limits: PlannerLimits, *,
                   dwell_s: np.ndarray | None = None, part: np.ndarray | None = None,
                   layer: np.ndarray | None = None, codes: np.ndarray | None = None,
                   commands: dict | None = None, envelope: bool = True, mm_min_feeds: bool = False,
                   heating_s: float = 0.0, min_layer_time_s: float | None = None,
                   min_print_speed_mm_s: float = 10.0, lookahead: str = "prusaslicer25",
                   engine: str = "fast") -> Estimate:
    """Estimate the time of a move stream.

    delta : (n, 4) float, mm -- XYZE change of every row (0 for command rows)
    feed_mm_s : (n,) float -- commanded feed rate
    kind : (n,) int -- :class:`Kind` (PRINT, TRAVEL, RETRACT, UNRETRACT, Z_MOVE, OTHER)
    dwell_s : (n,) float -- dwell of G4 rows;  part, layer : (n,) int labels (-1: none)
    codes : (n,) object -- the command word of each row ("G1", "M109", ...)
    commands : {row: [(code, params), ...]} -- limit-changing commands, applied before the row
    envelope : apply M201/M203/M205 (PrusaSlicer only does with machine_limits_usage =
        emit_to_gcode); M204 always applies
    heating_s : time added per heat-and-wait command (M109/M190): the planner cannot know it
    min_layer_time_s, min_print_speed_mm_s : simulate the cooling slowdown (None: off)
    engine : "fast" (the compiled planner of :mod:`hybridfab.gcode.planner_fast`) or "reference"
        (the pure-Python :class:`~hybridfab.gcode.planner.TimeMachine`); both give the same times
    """
    d = np.asarray(delta, dtype=float)
    n = d.shape[0]
    kind = np.asarray(kind)
    feed = np.asarray(feed_mm_s, dtype=float)
    dwell = np.zeros(n) if dwell_s is None else np.asarray(dwell_s, dtype=float)
    part = np.full(n, -1) if part is None else np.asarray(part)
    layer = np.full(n, -1) if layer is None else np.asarray(layer)
    codes = np.full(n, "G1", dtype=object) if codes is None else np.asarray(codes, dtype=object)
    commands = commands or {}
    other = np.zeros(n)
    travel_type = (d[:, 3] <= 0) & np.any(d[:, :3] != 0, axis=1)
    if engine == "reference":
        times = _reference_times(d, feed, kind, dwell, codes, commands, limits, travel_type, other,
                                 envelope=envelope, mm_min=mm_min_feeds, heating_s=heating_s, lookahead=lookahead)
    elif engine == "fast":
        times = _fast_times(d, feed, kind, dwell, codes, commands, limits, travel_type, other,
                            envelope=envelope, mm_min=mm_min_feeds, heating_s=heating_s, lookahead=lookahead)
    else:
        raise ValueError(f"unknown engine {engine!r}; known: fast, reference")
    times, cooling = _cooling(times, kind, layer, feed, min_layer_time_s, min_print_speed_mm_s)
    trans = find_transitions(kind, part)
    is_print = kind == Kind.PRINT
    in_trans = trans >= 0
    move = kind != Kind.OTHER
    layer_s = []
    if n and layer.max() >= 0:
        ok = layer >= 0
        layer_s = np.bincount(layer[ok], weights=(times + other)[ok], minlength=int(layer.max()) + 1).tolist()
    parts = {}
    if is_print.any():
        pp = part[is_print].astype(np.int64)
        lo = int(pp.min())
        sums = np.bincount(pp - lo, weights=times[is_print])
        parts = {int(p): float(sums[int(p) - lo]) for p in np.unique(pp)}
    total = float(times.sum() + other.sum())
    return Estimate(
        total_s=total, print_s=float(times[is_print].sum()) - cooling,
        travel_s=float(times[move & ~is_print & ~in_trans].sum()),
        transition_s=float(times[move & ~is_print & in_trans].sum()),
        other_s=float(other.sum() + times[~move].sum()), cooling_s=cooling,
        transitions=int(trans.max() + 1) if n and trans.max() >= 0 else 0,
        layer_s=layer_s, part_print_s=parts, row_time_s=times + other)


def estimate_parsed(parsed: ParsedGCode, machine=None, *, use_file_limits: bool = True, heating_s: float = 0.0,
                    cooling: bool = False, lookahead: str | None = None, engine: str = "fast") -> Estimate:
    """Estimate a parsed G-code program.

    Limits: PrusaSlicer's configuration footer when the file has one (and ``use_file_limits``),
    else ``machine``'s profile (the ``desktop`` profile when None). M201/M203/M204/M205 in the
    file apply as PrusaSlicer applies them. ``cooling`` simulates the minimum layer time of the
    machine profile (a slicer's G-code already carries it in its feed rates).
    """
    from hybridfab.machine import load_machine

    machine = load_machine("desktop") if machine is None else machine
    base = limits_from_machine(machine)
    source = f"machine profile {machine.name}"
    config = parsed.config or {}
    envelope = True
    if use_file_limits and config:
        lim, used = limits_from_prusa_config(config, base)
        if used:
            base = lim
            source = f"the file's PrusaSlicer configuration ({len(used)} machine_* keys)"
        usage = config.get("machine_limits_usage", "")
        envelope = usage in ("emit_to_gcode", "")
    m = parsed.moves
    d = np.zeros((len(m), 4))
    d[:, :3] = m.end - m.start
    d[:, 3] = m.de
    commands: dict = {}
    for c in parsed.commands:
        if c.code in ("M201", "M203", "M204", "M205"):
            commands.setdefault(int(c.row), []).append((c.code, dict(c.params)))
    flavor = config.get("gcode_flavor", "")
    if lookahead is None:
        lookahead = "prusaslicer25" if parsed.producer == "prusaslicer" else "marlin"
    est = estimate_moves(d, m.feed_mm_s, m.kind, base, dwell_s=m.dwell_s, part=m.part, layer=m.layer,
                         codes=m.code, commands=commands, envelope=envelope,
                         mm_min_feeds=flavor in ("reprap", "reprapfirmware"), heating_s=heating_s,
                         min_layer_time_s=machine.cooling.min_layer_time_s if cooling else None,
                         min_print_speed_mm_s=machine.cooling.min_print_speed_mm_s, lookahead=lookahead,
                         engine=engine)
    rotary = rotary_limits(machine) if parsed.rotary_deg is not None else None
    if parsed.move_time_s is not None:
        _five_axis_floor(est, parsed, rotary)
    est.limits_source = source
    est.limits = {"max_feed_mm_s": base.max_feed_mm_s, "max_accel_mm_s2": base.max_accel_mm_s2,
                  "jerk_mm_s": base.jerk_mm_s, "accel_print_mm_s2": base.accel_print_mm_s2,
                  "accel_travel_mm_s2": base.accel_travel_mm_s2, "accel_retract_mm_s2": base.accel_retract_mm_s2,
                  "corner_model": base.corner_model, "lookahead": lookahead}
    if rotary is not None:
        est.limits["rotary"] = {w: {"max_feed_deg_s": v, "max_accel_deg_s2": a} for w, (v, a) in rotary.items()}
    est.reference_s = parsed.estimated_time_s
    return est


def rotary_limits(machine) -> dict | None:
    """{word: (max speed deg/s, max acceleration deg/s^2)} of the profile's rotary axes (the
    ``[subtractive]`` table's ``rotary_axes``, ``rotary_feed_deg_s``, ``rotary_accel_deg_s2``),
    or None for a profile without a subtractive head."""
    sub = getattr(machine, "subtractive", None)
    if sub is None:
        return None
    return {w.upper(): (float(v), float(a))
            for w, v, a in zip(sub.rotary_axes, sub.rotary_feed_deg_s, sub.rotary_accel_deg_s2)}


def trapezoid_s(distance, v_max, a_max):
    """Time (s) to move ``distance`` from rest to rest at up to ``v_max`` and ``a_max``."""
    d = np.abs(np.asarray(distance, float))
    full = d >= v_max * v_max / a_max
    return np.where(full, d / v_max + v_max / a_max, 2.0 * np.sqrt(d / a_max))


def rotary_floor_s(delta_deg: np.ndarray, row_s: np.ndarray, v_max: float, a_max: float) -> np.ndarray:
    """The shortest time (N,) each row can take for one rotary axis turning ``delta_deg`` (N,)
    in it, given the rows' times so far ``row_s`` (N,).

    The axis turns a row at ``u = |delta| / max(row_s, |delta| / v_max)``, never faster than
    ``v_max``. A run is a stretch of consecutive rows turning it the same way (a row that does
    not turn it, or turns it back, ends the run: the axis stops there). The run's first row
    speeds the axis up from rest and its last slows it to rest, each ``u / (2 a_max)`` longer
    than turning at ``u`` throughout; a run of one row is a move from rest to rest (a 90 deg
    move alone at full speed: ``90 / v_max + v_max / a_max``; :func:`trapezoid_s`). A controller
    with look-ahead blends the rows of a run the same way."""
    d = np.asarray(delta_deg, float)
    ad = np.abs(d)
    moving = ad > 1e-12
    sign = np.where(moving, np.sign(d), 0.0)
    cruise = np.where(moving, np.maximum(ad / v_max, row_s), 0.0)
    u = np.divide(ad, cruise, out=np.zeros_like(ad), where=cruise > 0)
    prev = np.r_[0.0, sign[:-1]]
    nxt = np.r_[sign[1:], 0.0]
    ends = ((prev != sign).astype(float) + (nxt != sign).astype(float)) * moving
    floor = cruise + ends * u / (2.0 * a_max)
    alone = (ends == 2) & (cruise * cruise * a_max < ad)     # too short to reach u: a triangle
    return np.where(alone, 2.0 * np.sqrt(ad / a_max), floor)


def _five_axis_floor(est: Estimate, parsed: ParsedGCode, rotary: dict | None) -> None:
    """The times of an RS274/NGC 5-axis program's rows, as a controller runs them: no row is
    shorter than the planner's X/Y/Z(E) time, its G93 commanded duration (1 / F minutes), the
    time every rotary axis needs within its profile limits (:func:`rotary_floor_s`), or, for a
    G1 turning only rotary axes in G94 mode, its rotary length at F (degrees per minute, as
    LinuxCNC reads F on a rotary-only move). Rows are timed, then totals."""
    t = parsed.move_time_s
    rows = est.row_time_s
    floor = np.where(np.isfinite(t), t, 0.0)
    m = parsed.moves
    if rotary:
        rot = np.asarray(parsed.rotary_deg, float)
        drot = np.diff(np.vstack([np.zeros((1, 3)), rot]), axis=0)
        g94 = ~np.isfinite(t) & (m.code == "G1")
        xyz = np.linalg.norm(m.end - m.start, axis=1)
        pure = g94 & (xyz == 0) & np.any(drot != 0, axis=1) & (m.feed_mm_s > 0)
        if pure.any():
            floor[pure] = np.maximum(floor[pure], np.linalg.norm(drot[pure], axis=1) / m.feed_mm_s[pure])
        base = np.maximum(rows, floor)
        for k, word in enumerate("ABC"):
            if word in rotary and np.any(drot[:, k] != 0):
                floor = np.maximum(floor, rotary_floor_s(drot[:, k], base, *rotary[word]))
    sel = floor > rows
    if not sel.any():
        return
    add = np.zeros(len(rows))
    add[sel] = floor[sel] - rows[sel]
    est.row_time_s = rows + add
    extra = float(add.sum())
    is_print = parsed.moves.kind == Kind.PRINT
    est.total_s += extra
    est.print_s += float(add[is_print].sum())
    est.travel_s += float(add[~is_print].sum())


def estimate_file(path, machine=None, **options) -> Estimate:
    """Parse and estimate a G-code file (see :func:`estimate_parsed`)."""
    from hybridfab.gcode.parser import parse_file

    return estimate_parsed(parse_file(path), machine, **options)

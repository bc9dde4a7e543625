"""The look-ahead motion planner that times moves (PrusaSlicer's GCodeProcessor / Marlin).

One block per move. Each block gets a cruise speed and an acceleration from the per-axis limits
(PrusaSlicer's GCodeProcessor rules), an allowed entry (junction) speed from the corner model, and a
trapezoid after a reverse and a forward pass over the queued blocks. Like PrusaSlicer, the
passes run once more than ``REFRESH`` blocks are queued, and the last ``QUEUE`` blocks stay open
for the next round; a synchronising command (dwell, G92 without E, the end) flushes all.

Corner models:

``jerk``
    PrusaSlicer 2.5 / Marlin CLASSIC_JERK: every axis may change speed instantly by ``jerk_k``;
    the "safe" speed (entry from and exit to a stop) caps each axis at its jerk.
``junction_deviation``
    Marlin 2 / newer PrusaSlicer: ``v_j^2 = a_j JD s / (1 - s)`` with the half-angle sine ``s``
    (the centripetal speed on the circle passing within JD of the corner), the small-segment
    rule, and zero speed at a reversal.
``klipper``
    Klipper's square-corner velocity: ``JD = scv^2 (sqrt2 - 1) / a``, the same junction formula
    plus the centripetal limit of the approximating circle ``delta_v2 tan(θ/2) / 4`` of both
    moves, and ``minimum_cruise_ratio`` as a cap on each move's peak
    (``v_peak^2 <= (v_0^2 + v_1^2)/2 + (1 - mcr) a L``, the "accel to decel" form; Klipper's own
    smoothed look-ahead differs in detail).

Arithmetic is double precision (PrusaSlicer uses float: differences of ~1e-6 relative).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

#: PrusaSlicer's TimeProcessor::Planner::queue_size and refresh_threshold
QUEUE = 64
REFRESH = 4 * QUEUE
PREVIOUS_FEEDRATE_THRESHOLD = 1e-4
MIN_PLANNER_SPEED = 0.05   # Marlin's MINIMUM_PLANNER_SPEED (mm/s), entry after a reversal


@dataclass
class PlannerLimits:
    """The limits in effect for the next move (changed by M201/M203/M204/M205 as they come).

    max_feed_mm_s, max_accel_mm_s2, jerk_mm_s : [x, y, z, e]
    accel_print_mm_s2, accel_travel_mm_s2, accel_retract_mm_s2 : current accelerations
    """

    max_feed_mm_s: list
    max_accel_mm_s2: list
    jerk_mm_s: list
    accel_print_mm_s2: float = 1500.0
    accel_travel_mm_s2: float = 1500.0
    accel_retract_mm_s2: float = 1500.0
    min_travel_rate_mm_s: float = 0.0
    min_extruding_rate_mm_s: float = 0.0
    corner_model: str = "jerk"
    junction_deviation_mm: float = 0.013
    square_corner_velocity_mm_s: float = 5.0
    minimum_cruise_ratio: float = 0.5
    # caps M204 may not exceed (PrusaSlicer: machine_max_acceleration_extruding/_travel/_retracting)
    cap_print_mm_s2: float = 0.0
    cap_travel_mm_s2: float = 0.0
    cap_retract_mm_s2: float = 0.0

    def copy(self) -> PlannerLimits:
        import copy

        return copy.deepcopy(self)


class _Block:
    __slots__ = ("row", "distance", "accel", "cruise", "entry", "exit", "max_entry", "safe",
                 "nominal", "recalc", "acc_until", "dec_after", "peak")

    def trapezoid(self):
        a, L = self.accel, self.distance
        v0, v1, vc = self.entry, self.exit, self.cruise
        d_acc = max(0.0, (vc * vc - v0 * v0) / (2 * a))
        d_dec = max(0.0, (vc * vc - v1 * v1) / (2 * a))
        cruise_d = L - d_acc - d_dec
        if cruise_d < 0.0:
            d_acc = min(max((2 * a * L - v0 * v0 + v1 * v1) / (4 * a), 0.0), L)
            self.peak = math.sqrt(max(0.0, v0 * v0 + 2 * a * d_acc))
            self.acc_until = d_acc
            self.dec_after = d_acc
        else:
            self.peak = vc
            self.acc_until = d_acc
            self.dec_after = d_acc + cruise_d

    def time(self) -> float:
        a, v0, vp = self.accel, self.entry, self.peak
        t_acc = (math.sqrt(max(0.0, v0 * v0 + 2 * a * self.acc_until)) - v0) / a
        cruise_d = self.dec_after - self.acc_until
        t_cruise = cruise_d / vp if vp > 0 else 0.0
        d_dec = self.distance - self.dec_after
        t_dec = (vp - math.sqrt(max(0.0, vp * vp - 2 * a * d_dec))) / a
        return t_acc + t_cruise + t_dec


def _allowable(accel: float, target: float, distance: float) -> float:
    """Largest speed from which ``target`` is reachable within ``distance`` at ``accel``."""
    return math.sqrt(max(0.0, target * target + 2.0 * accel * distance))


@dataclass
class TimeMachine:
    """Times a stream of moves; ``add_move`` then ``flush``; ``times[row]`` holds each block's time.

    lookahead : "prusaslicer25" (forward then reverse pass, PrusaSlicer 2.5's kernels) or
        "marlin" (reverse then forward, Marlin's / PrusaSlicer 2.7's kernels)
    """

    limits: PlannerLimits
    lookahead: str = "prusaslicer25"
    times: dict = field(default_factory=dict)
    blocks: list = field(default_factory=list)
    _prev_feed: float = 0.0
    _prev_axis: tuple = (0.0, 0.0, 0.0, 0.0)
    _prev_safe: float = 0.0
    _prev_unit: tuple | None = None
    _prev_dist: float = 0.0
    _prev_accel: float = 0.0

    def __post_init__(self):
        if self.lookahead not in ("prusaslicer25", "marlin"):
            raise ValueError(f"unknown lookahead {self.lookahead!r}; known: prusaslicer25, marlin")

    # -- one move ------------------------------------------------------------------------------
    def add_move(self, row: int, d: tuple, feed_mm_s: float, travel: bool) -> None:
        """d : (dx, dy, dz, de) mm; ``travel``: PrusaSlicer's Travel type (moves without feeding)."""
        lim = self.limits
        dx, dy, dz, de = d
        sq = dx * dx + dy * dy + dz * dz
        if sq == 0.0 and de == 0.0:
            return
        distance = math.sqrt(sq) if sq > 0.0 else abs(de)
        inv = 1.0 / distance
        e_only = sq == 0.0
        feed = max(feed_mm_s, lim.min_travel_rate_mm_s if de == 0.0 else lim.min_extruding_rate_mm_s)
        axis = [feed * c * inv for c in d]
        factor = 1.0
        for k in range(4):
            av = abs(axis[k])
            if av != 0.0 and lim.max_feed_mm_s[k] != 0.0:
                factor = min(factor, lim.max_feed_mm_s[k] / av)
        cruise = factor * feed
        if factor < 1.0:
            axis = [v * factor for v in axis]
        accel = (lim.accel_travel_mm_s2 if travel else
                 lim.accel_retract_mm_s2 if e_only else lim.accel_print_mm_s2)
        for k in range(4):
            scale = abs(d[k]) * inv
            if accel * scale > lim.max_accel_mm_s2[k]:
                accel = lim.max_accel_mm_s2[k] / scale
        model = lim.corner_model
        safe = cruise
        if model == "jerk":
            for k in range(4):
                if abs(axis[k]) > lim.jerk_mm_s[k]:
                    safe = min(safe, lim.jerk_mm_s[k])
        else:
            safe = 0.0
        if model == "jerk":
            vj = self._jerk_junction(axis, cruise, safe)
        else:
            vj = self._jd_junction(d, inv, distance, cruise, accel, model)
        b = _Block()
        b.row, b.distance, b.accel, b.cruise = row, distance, accel, cruise
        v_allow = _allowable(accel, safe, distance)
        b.entry = min(vj, v_allow)
        b.exit = safe
        b.max_entry = vj
        b.safe = safe
        b.nominal = cruise <= v_allow
        b.recalc = True
        b.trapezoid()
        self._prev_feed, self._prev_axis, self._prev_safe = cruise, tuple(axis), safe
        self._prev_unit = tuple(c * inv for c in d)
        self._prev_dist, self._prev_accel = distance, accel
        self.blocks.append(b)
        if len(self.blocks) > REFRESH:
            self.calculate(QUEUE)

    def _jerk_junction(self, axis, cruise, safe) -> float:
        vj = safe
        prev_feed = self._prev_feed
        if self.blocks and prev_feed > PREVIOUS_FEEDRATE_THRESHOLD:
            larger = prev_feed > cruise
            smaller_factor = cruise / prev_feed if larger else prev_feed / cruise
            vj = cruise if larger else prev_feed
            v_factor, limited = 1.0, False
            for k in range(4):
                v_exit = self._prev_axis[k]
                v_entry = axis[k]
                if larger:
                    v_exit *= smaller_factor
                if limited:
                    v_exit *= v_factor
                    v_entry *= v_factor
                if v_exit > v_entry:
                    jerk = (v_exit - v_entry) if (v_entry > 0.0 or v_exit < 0.0) else max(v_exit, -v_entry)
                else:
                    jerk = (v_entry - v_exit) if (v_entry < 0.0 or v_exit > 0.0) else max(-v_exit, v_entry)
                j = self.limits.jerk_mm_s[k]
                if jerk > j:
                    v_factor *= j / jerk
                    limited = True
            if limited:
                vj *= v_factor
            threshold = vj * 0.99
            if self._prev_safe > threshold and safe > threshold:
                vj = safe
        return vj

    def _jd_junction(self, d, inv, distance, cruise, accel, model) -> float:
        lim = self.limits
        if not self.blocks or self._prev_unit is None:
            return 0.0
        u = [c * inv for c in d]
        p = self._prev_unit
        cos_t = -sum(a * b for a, b in zip(u, p))
        if cos_t > 0.999999:
            return MIN_PLANNER_SPEED
        if cos_t < -0.999999:   # straight on: limited by the nominal speeds only
            return min(cruise, self._prev_feed)
        ju = [a - b for a, b in zip(u, p)]
        n = math.sqrt(sum(c * c for c in ju))
        a_j = accel
        for k in range(4):
            c = abs(ju[k]) / n
            if c > 0:
                a_j = min(a_j, lim.max_accel_mm_s2[k] / c)
        s = math.sqrt(max(0.0, 0.5 * (1.0 - cos_t)))
        if model == "klipper":
            # klippy/toolhead.py: JD from the square corner velocity and the toolhead's max_accel,
            # the centripetal limits of both moves, and their cruise speeds
            jd = lim.square_corner_velocity_mm_s ** 2 * (math.sqrt(2.0) - 1.0) / lim.accel_print_mm_s2
            r_jd = s / (1.0 - s)
            cos_half = math.sqrt(max(0.0, 0.5 * (1.0 + cos_t)))
            tan_half = s / cos_half
            v2 = min(r_jd * jd * accel, r_jd * jd * self._prev_accel,
                     distance * accel * tan_half, self._prev_dist * self._prev_accel * tan_half,
                     cruise * cruise, self._prev_feed ** 2)
            return math.sqrt(max(0.0, v2))
        v2 = a_j * lim.junction_deviation_mm * s / (1.0 - s)
        if distance < 1.0 and cos_t < -0.7071:
            theta = math.acos(max(-1.0, min(1.0, -cos_t)))
            if theta > 0:
                v2 = min(v2, distance * a_j / theta)
        return min(math.sqrt(v2), cruise, self._prev_feed)

    # -- planning -------------------------------------------------------------------------------
    def _forward(self, prev: _Block, curr: _Block) -> None:
        if self.lookahead == "prusaslicer25":
            if not prev.nominal and prev.entry < curr.entry:
                v = min(curr.entry, _allowable(prev.accel, prev.entry, prev.distance))
                if curr.entry != v:
                    curr.entry = v
                    curr.recalc = True
        else:
            if not prev.nominal and prev.entry < curr.entry:
                v = _allowable(prev.accel, prev.entry, prev.distance)
                if v < curr.entry:
                    curr.entry = v
                    curr.recalc = True

    def _reverse(self, curr: _Block, nxt: _Block) -> None:
        if self.lookahead == "prusaslicer25":
            if curr.entry != curr.max_entry:
                if not curr.nominal and curr.max_entry > nxt.entry:
                    curr.entry = min(curr.max_entry, _allowable(curr.accel, nxt.entry, curr.distance))
                else:
                    curr.entry = curr.max_entry
                curr.recalc = True
        else:
            if curr.entry != curr.max_entry or nxt.recalc:
                v = curr.max_entry if curr.nominal else \
                    min(curr.max_entry, _allowable(curr.accel, nxt.entry, curr.distance))
                if curr.entry != v:
                    curr.entry = v
                    curr.recalc = True

    def calculate(self, keep: int = 0, extra_s: float = 0.0, extra_row: int | None = None) -> None:
        """Plan the queued blocks and commit all but the last ``keep`` of them."""
        bl = self.blocks
        if extra_s and extra_row is not None:
            self.times[extra_row] = self.times.get(extra_row, 0.0) + extra_s
        if not bl:
            return
        n = len(bl)
        if self.lookahead == "prusaslicer25":
            for i in range(n - 1):
                self._forward(bl[i], bl[i + 1])
            for i in range(n - 1, 0, -1):
                self._reverse(bl[i - 1], bl[i])
        else:
            for i in range(n - 1, 0, -1):
                self._reverse(bl[i - 1], bl[i])
            for i in range(n - 1):
                self._forward(bl[i], bl[i + 1])
        for i in range(n - 1):
            c, nx = bl[i], bl[i + 1]
            if c.recalc or nx.recalc:
                c.exit = nx.entry
                c.trapezoid()
                c.recalc = False
        last = bl[-1]
        last.exit = last.safe
        last.trapezoid()
        last.recalc = False
        mcr = self.limits.minimum_cruise_ratio if self.limits.corner_model == "klipper" else 0.0
        n_commit = n - keep
        for i in range(n_commit):
            b = bl[i]
            if mcr > 0:
                self._cap_peak(b, mcr)
            self.times[b.row] = self.times.get(b.row, 0.0) + b.time()
        del bl[:n_commit]

    @staticmethod
    def _cap_peak(b: _Block, mcr: float) -> None:
        v2 = 0.5 * (b.entry ** 2 + b.exit ** 2) + (1.0 - mcr) * b.accel * b.distance
        if b.peak * b.peak > v2 + 1e-12:
            vc = math.sqrt(v2)
            saved = b.cruise
            b.cruise = vc
            b.trapezoid()
            b.cruise = saved

    def synchronize(self, extra_s: float = 0.0, row: int | None = None) -> None:
        """Flush every queued block (a dwell, G92 without E, the end of the program)."""
        self.calculate(0, extra_s, row)

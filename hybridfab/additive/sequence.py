"""Sequencing (thesis §3.4): blocks of (part, layer range), their order, and the time it takes.

Strategies:

``layer``
    every height is a band one layer thick: all parts print their layer at that height;
``band``
    each part prints a range of layers (a band of height ``dz``) before the next part; ``dz`` is
    at most the head's clearance (the gantry beam's height above the tip, minus a vertical
    safety), and the scheduler also tries ``dz / m`` for the ``band_divisors`` m: shorter bands
    mean more moves but longer pauses between a small part's layers, i.e. less cooling slowdown;
``sequential``
    one part after another, in the order :func:`hybridfab.additive.strategy.sequential_order`
    gives (no head box reaches a finished part while a later one is printed).

Within a band the order of the parts is an open TSP path over the blocks, starting where the
previous band ended (so the direction alternates by itself where that helps): the TSP stage's
solver when the chosen plan has few bands, the fast exact/ILS path
(:func:`formulations.tsp.fast.shortest_tour`) otherwise. Arc costs: rest-to-rest XY travel time.

Cooling is modelled honestly: a part's layer may only start ``min_layer_time_s`` after its
previous layer started (everything printed in between counts); otherwise the previous layer is
slowed (printing rows at most down to the minimum print speed) -- this is what costs the band
strategy on small parts, and the total time counts it. ``auto`` picks the least total time.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from formulations.transition import rest_to_rest_time
from formulations.tsp.fast import shortest_tour, tour_length
from hybridfab.additive.layer_timing import LayerTiming
from hybridfab.additive.strategy import band_infeasible, band_limit_mm, sequential_order
from hybridfab.additive.transitions import Clearance, MoveSettings, MoveTimer, move_waypoints_many
from hybridfab.machine import Machine

STRATEGIES = ("layer", "band", "sequential")
#: a plan of more bands orders them with the fast evaluator only (one tsp solve per band of
#: several parts, each up to the stage's time limit, would dominate the plan's run time)
STAGE_MAX_BANDS = 40


@dataclass
class Schedule:
    """A complete print order with its moves and times.

    sequence : (part, layer) in print order;  band : band index of each item
    waypoints : per item the (4, 3) move into it (None for the first);  retract : per item
    move_s : per item the move's time, s;  inter : per item whether the move changes part
    factor : {(part, layer): cooling slowdown factor > 1}
    """

    strategy: str
    band_height_mm: float | None
    band_tops_mm: list[float]
    sequence: list[tuple[int, int]]
    band: list[int]
    waypoints: list
    retract: np.ndarray
    move_s: np.ndarray
    inter: np.ndarray
    factor: dict
    print_s: float
    cooling_s: float
    travel_s: float
    transition_s: float
    transitions: int
    part_s: list[float]
    results: list = field(default_factory=list)
    groups: list | None = None     # band with cooling groups: per band, the parts of each group

    @property
    def total_s(self) -> float:
        return self.print_s + self.cooling_s + self.travel_s + self.transition_s

    @property
    def label(self) -> str:
        if self.strategy == "band" and self.band_height_mm is not None:
            return f"band {self.band_height_mm:.3g} mm" + (", cooling groups" if self.groups is not None else "")
        if self.strategy == "sequential" and self.groups is not None:
            return "sequential, cooling groups"
        return self.strategy

    def summary(self) -> dict:
        return {"strategy": self.strategy, "label": self.label, "band_height_mm": self.band_height_mm,
                "band_heights_mm": [round(t, 4) for t in self.band_tops_mm],
                "print_s": self.print_s, "cooling_s": self.cooling_s, "travel_s": self.travel_s,
                "transition_s": self.transition_s, "transitions": self.transitions,
                "total_s": self.total_s, "blocks": int(1 + np.count_nonzero(np.diff(
                    [k for k, _ in self.sequence]) != 0)) if self.sequence else 0,
                "cooling_groups": self.groups}


# -- feasibility from the geometry ---------------------------------------------------------------
def strategy_options(bboxes, heights_mm, machine: Machine, *, names, z_clearance_mm: float = 1.0,
                     band_height_mm: float | None = None, divisors=(1, 2, 3),
                     xy_margin_mm: float = 1.0, min_band_mm: float = 0.0) -> dict:
    """name -> list of band heights (None for layer/sequential) to try, or a string saying why not."""
    H = np.asarray(heights_mm, dtype=float)
    bb = np.asarray(bboxes, dtype=float)
    out: dict = {"layer": [None]}
    n = len(H)
    dz_max = band_limit_mm(machine, z_clearance_mm)
    if band_height_mm is not None:
        dz_max = min(dz_max, band_height_mm)
    why = band_infeasible(machine, dz_max, z_clearance_mm, bboxes=bb, margin_mm=xy_margin_mm, names=names)
    cands = sorted({round(dz_max / d, 6) for d in divisors if dz_max / d > max(min_band_mm, 0.0)},
                   reverse=True)
    out["band"] = why if why else cands
    if n == 0:
        out["sequential"] = "no parts"
        return out
    _, _, why = sequential_order(H, machine, z_clearance_mm, names, bb, margin_mm=xy_margin_mm)
    out["sequential"] = why if why else [None]
    return out


# -- ordering ------------------------------------------------------------------------------------
class _Orderer:
    """Band orders: the tsp stage through the driver when asked (``use_stage``), else the fast
    evaluator :func:`~formulations.tsp.fast.shortest_tour` (Held-Karp / ILS on the small matrix)."""

    def __init__(self, timer: MoveTimer, driver):
        self.v = timer.path_v
        self.a = timer.path_a
        self.driver = driver
        self.tsp_solver = driver is not None and driver.enabled("tsp")
        self.results: list = []

    def order(self, starts: np.ndarray, ends: np.ndarray, cur, use_stage: bool, *, end: int | None = None,
              matrix: np.ndarray | None = None) -> tuple[list[int], float]:
        """(block order, its cost in s): an open path from ``cur`` over the blocks, ending at block
        ``end`` when given. Arc costs: rest-to-rest XY travel time, or ``matrix`` ((m + 1, m + 1),
        row 0 from ``cur``)."""
        m = len(starts)
        if m <= 1:
            return list(range(m)), 0.0
        if matrix is None:
            pts_from = np.vstack([cur[:2] if cur is not None else starts[0, :2], ends[:, :2]])
            d = np.linalg.norm(pts_from[:, None, :] - starts[None, :, :2], axis=2)
            D = np.zeros((m + 1, m + 1))
            D[:, 1:] = rest_to_rest_time(d, self.v, self.a)
        else:
            D = np.array(matrix, dtype=float)
        np.fill_diagonal(D, 0.0)
        e = None if end is None else end + 1
        if use_stage and m >= 2 and self.tsp_solver:
            from formulations.tsp import TourProblem

            n = len(self.driver.log.calls)
            res = self.driver.solve("tsp", TourProblem(matrix=D, closed=False, start=0, end=e,
                                                       name=f"band order ({m} parts)"))
            self.results.extend(self.driver.log.calls[n].attempts)
            if res.status.has_solution:
                tour = [int(t) for t in res.solution]
                return [t - 1 for t in tour if t != 0], float(tour_length(D, tour, closed=False))
        tour, cost = shortest_tour(D, closed=False, start=0, end=e)
        return [int(t) - 1 for t in tour if t != 0], float(cost)


class _BandCosts:
    """Move times between the blocks of one band (lifts over what stands along the way included).

    Arc i -> j: the ``stop`` time of the safe move from block i's end to block j's start, the
    other parts of the band taken at their band tops (as if printed already: a safe bound) and
    j at its height before the band; row 0: from where the previous band ended, every part of
    the band still at its height before the band.
    """

    def __init__(self, blocks, timings, z, H_before, clearance: Clearance, timer: MoveTimer, hop_mm: float):
        self.blocks, self.timings, self.clearance, self.timer, self.hop = blocks, timings, clearance, timer, hop_mm
        self.parts = [k for k, _ in blocks]
        self.starts = np.array([timings[k][js[0]].start for k, js in blocks])
        self.ends = np.array([timings[k][js[-1]].end for k, js in blocks])
        self.H_before = np.asarray(H_before, dtype=float)
        m = len(blocks)
        H_top = self.H_before.copy()
        for k, js in blocks:
            H_top[k] = max(H_top[k], float(z[k][js[-1]]))
        # every move i -> j at once: the others at their band tops, j at its height before
        ii, jj = np.nonzero(~np.eye(m, dtype=bool))
        H = np.repeat(H_top[None], len(ii), axis=0)
        pj = np.asarray(self.parts, dtype=int)[jj]
        H[np.arange(len(ii)), pj] = self.H_before[pj]
        W = np.zeros((m, m, 4, 3))
        W[ii, jj] = self._moves(self.ends[ii], self.starts[jj], H)
        t = timer.times(W.reshape(-1, 4, 3), np.ones(m * m, dtype=bool)).reshape(m, m)
        np.fill_diagonal(t, 0.0)
        self.inner = t

    def __getstate__(self):
        # sent back from a worker without the placement it was built on (the receiver has it
        # and puts it back with :meth:`rebind`): the clearance's outlines cost more to unpickle
        # than the matrices
        return {k: v for k, v in self.__dict__.items() if k not in ("timings", "clearance")}

    def rebind(self, timings, clearance: Clearance) -> None:
        """The placement this was built on, after unpickling."""
        self.timings, self.clearance = timings, clearance

    def _moves(self, P, Q, H) -> np.ndarray:
        """(K, 4, 3) safe moves P[k] -> Q[k] above heights H ((K, n) or (n,))."""
        req = self.clearance.required_many(P, Q, H, self.hop)
        return move_waypoints_many(P, Q, np.maximum(np.maximum(req, P[:, 2]), Q[:, 2]))

    def matrix(self, pos, prev_part) -> np.ndarray:
        """(m + 1, m + 1) cost matrix with row 0 from ``pos`` (None: the first block's start)."""
        m = len(self.blocks)
        D = np.zeros((m + 1, m + 1))
        D[1:, 1:] = self.inner
        if pos is None:
            d = np.linalg.norm(self.starts[:, :2] - self.starts[0, :2], axis=1)
            D[0, 1:] = rest_to_rest_time(d, self.timer.path_v, self.timer.path_a)
            return D
        W = self._moves(np.repeat(np.asarray(pos, dtype=float)[None], m, axis=0), self.starts, self.H_before)
        inter = np.array([k != prev_part for k in self.parts])
        t = self.timer.times(W, inter)
        same = ~inter
        if same.any():     # into the part the previous band ended on: its own travel
            d = np.linalg.norm(self.starts[same, :2] - np.asarray(pos)[:2], axis=1)
            t[same] = rest_to_rest_time(d, self.timer.path_v, self.timer.path_a)
        D[0, 1:] = t
        return D


def _band_orders(bands, timings, z, cur, orderer: _Orderer, use_stage: bool, clearance: Clearance,
                 timer: MoveTimer, hop_mm: float, beam: int = 8, memo: dict | None = None,
                 key=None) -> list[list[int]]:
    """Block order of every band, chosen over all bands at once (a dynamic programme on where
    each band ends): a band ends on a part that goes on in the next band (the band change is
    then no inter-part move) and its end is where the next band's path starts, so a band's
    order is chosen for the cost of the following ones too. Arc costs: :class:`_BandCosts`.

    memo, key : the programme's answer (before the tsp stage's pass) is kept in ``memo[key]``
        and reused: the caller guarantees that the same key means the same bands, timings,
        clearance and timer (the plain bands and the bands with cooling groups of one layout)"""
    if memo is not None and key in memo:
        out, costs = memo[key]
        out = [list(o) for o in out]
    else:
        out, costs = _band_programme(bands, timings, z, cur, orderer, clearance, timer, hop_mm, beam)
        if memo is not None:
            memo[key] = ([list(o) for o in out], costs)
    if use_stage and orderer.tsp_solver:
        # the chosen order once more through the TSP stage, same start and end per band
        for b, blocks in enumerate(bands):
            if b == 0:
                D = costs[0].matrix(cur, None)
            else:
                kp, jp = bands[b - 1][out[b - 1][-1]]
                D = costs[b].matrix(timings[kp][jp[-1]].end, kp)
            e = out[b][-1] if b + 1 < len(bands) else None
            order, _ = orderer.order(costs[b].starts, costs[b].ends, None, True, end=e, matrix=D)
            if sorted(order) == list(range(len(blocks))) and (e is None or order[-1] == e):
                out[b] = order
    return out


def _band_programme(bands, timings, z, cur, orderer: _Orderer, clearance: Clearance, timer: MoveTimer,
                    hop_mm: float, beam: int):
    """:func:`_band_orders`' dynamic programme: (order per band, the bands' :class:`_BandCosts`)."""
    n = len(timings)
    H = np.zeros(n)
    costs = []
    for blocks in bands:
        costs.append(_BandCosts(blocks, timings, z, H, clearance, timer, hop_mm))
        H = H.copy()
        for k, js in blocks:
            H[k] = max(H[k], float(z[k][js[-1]]))
    # states of band b: end block -> (cost so far, end block of band b - 1, order)
    history: list[dict] = []
    states: dict = {None: (0.0, None, None)}
    for b, blocks in enumerate(bands):
        bc = costs[b]
        if b + 1 < len(bands):
            nxt = {k for k, _ in bands[b + 1]}
            cands = [i for i, k in enumerate(bc.parts) if k in nxt] or list(range(len(blocks)))
        else:
            cands = [None]
        new: dict = {}
        for key, (c0, _, _) in sorted(states.items(), key=lambda kv: kv[1][0])[:beam]:
            if key is None:
                D = bc.matrix(cur, None)
            else:
                kp, jp = bands[b - 1][key]
                D = bc.matrix(timings[kp][jp[-1]].end, kp)
            for e in cands:
                order, c = orderer.order(bc.starts, bc.ends, None, False, end=e, matrix=D)
                last = order[-1]
                if last not in new or c0 + c < new[last][0]:
                    new[last] = (c0 + c, key, order)
        history.append(new)
        states = new
    key = min(states, key=lambda k: states[k][0])
    out = []
    for b in range(len(bands) - 1, -1, -1):
        _, prev, order = history[b][key]
        out.append(order)
        key = prev
    out.reverse()
    return out, costs


def descend_early(W: np.ndarray, clearance: Clearance, H: np.ndarray, hop_mm: float,
                  steps: int = 12) -> np.ndarray:
    """The move ``W`` (p, lifted p, lifted q, q) lowered as soon as nothing needs the height:
    p, lifted p, the first point r of the travel from which the straight way on to q needs no
    lift above q (:meth:`Clearance.required_mm` from r to q at most q's height), then straight
    down and across to q. Every box over that last leg is at least as high as over q, where
    nothing is reached, so the leg is safe; the height is only what the boxes require on the way.
    ``W`` unchanged when the travel is not above q or no such r exists (bisection on the travel,
    ``steps`` halvings; the required height only falls as r nears q)."""
    p, q = W[0], W[3]
    z_t = float(W[2, 2])
    if z_t <= q[2] + 1e-9 or np.hypot(*(q[:2] - p[:2])) < 1e-6:
        return W
    if clearance.required_mm(q, q, H, hop_mm) > q[2] + 1e-9:
        return W
    lo, hi = 0.0, 1.0            # r(hi) is safe
    for _ in range(steps):
        mid = (lo + hi) / 2
        r = p + (q - p) * mid
        if clearance.required_mm(r, q, H, hop_mm) <= q[2] + 1e-9:
            hi = mid
        else:
            lo = mid
    r = p[:2] + (q[:2] - p[:2]) * hi
    if hi >= 1.0 - 1e-9:
        return W
    out = W.copy()
    out[2] = [r[0], r[1], z_t]
    return out


def _bands(z: list[np.ndarray], live: list[np.ndarray], strategy: str, dz: float | None, order=None):
    """Bands as lists of blocks (part, [layer indices])."""
    n = len(z)
    if strategy == "sequential":
        return [[(k, list(np.flatnonzero(live[k])))] for k in order]
    if strategy == "layer":
        keys = sorted({round(float(v), 4) for k in range(n) for v in z[k][live[k]]})
        where = {key: i for i, key in enumerate(keys)}
        bands: list = [[] for _ in keys]
        for k in range(n):
            groups: dict = {}
            for j in np.flatnonzero(live[k]):
                groups.setdefault(where[round(float(z[k][j]), 4)], []).append(int(j))
            for b, js in groups.items():
                bands[b].append((k, js))
        return bands
    top = max(float(zz[lv].max()) for zz, lv in zip(z, live) if lv.any())
    n_b = int(np.ceil(top / dz - 1e-9))
    bands = [[] for _ in range(n_b)]
    for k in range(n):
        idx = np.flatnonzero(live[k])
        b_of = np.clip(np.ceil(z[k][idx] / dz - 1e-6).astype(int) - 1, 0, n_b - 1)
        for b in np.unique(b_of):
            bands[b].append((k, [int(j) for j in idx[b_of == b]]))
    return [b for b in bands if b]


def layer_lower_bound(timings, z, clearance: Clearance, machine: Machine, settings: MoveSettings
                      ) -> tuple[float, int]:
    """(s, moves): a proven lower bound on the total time of the ``layer`` schedule on this
    placement, whatever order its bands get, and on its inter-part moves -- without ordering.

    Total = printing + cooling + travel + transitions; cooling and travel are >= 0 and the
    printing is the same sum in any order. A band of m parts has m - 1 inter-part moves inside
    (each part one block), and each block but the first is entered from another block of the
    band: at least the cheapest such move into it, summed over the band's blocks, less the
    largest. A move from block i (part A) to block j is timed as the schedule times it
    (:class:`MoveTimer`, retract included) at a travel height no higher than the schedule's:
    the height the boxes require standing still over where i ends, with only A printed (to
    the end of its block), not below either end. The schedule's height is at least that (the
    swept region holds the boxes at the start; more printed parts only raise it), and the
    time grows with the height (the travel stays level, the lift and the descent get longer).
    """
    n = len(timings)
    live = [np.array([np.isfinite(t.start[0]) for t in tk], dtype=bool) for tk in timings]
    z = [np.asarray(zk, dtype=float) for zk in z]
    bands = _bands(z, live, "layer", None)
    timer = MoveTimer(machine, settings)
    total = float(sum(t.time_s for tk, lv in zip(timings, live) for t, ok in zip(tk, lv) if ok))
    moves = 0
    H = np.zeros(n)
    for blocks in bands:
        m = len(blocks)
        if m >= 2:
            parts = np.array([k for k, _ in blocks])
            ends = np.array([timings[k][js[-1]].end for k, js in blocks])
            starts = np.array([timings[k][js[0]].start for k, js in blocks])
            own = np.zeros((m, n))
            own[np.arange(m), parts] = [max(H[k], float(z[k][js[-1]])) for k, js in blocks]
            still = clearance.required_many(ends, ends, own, settings.z_hop_mm)
            ii, jj = np.nonzero(~np.eye(m, dtype=bool))
            zt = np.maximum(np.maximum(still[ii], ends[ii, 2]), starts[jj, 2])
            C = np.full((m, m), np.inf)
            C[ii, jj] = timer.times(move_waypoints_many(ends[ii], starts[jj], zt), np.ones(len(ii), dtype=bool))
            into = C.min(axis=0)
            total += float(into.sum() - into.max())
            moves += m - 1
        for k, js in blocks:
            H[k] = max(H[k], float(z[k][js[-1]]))
    return total, moves


def _moves_along(seq, timings, z, clearance: Clearance, settings: MoveSettings, n: int, start,
                 descend: bool, chunk: int = 2048):
    """The move into every item of ``seq`` (waypoints, retract, inter-part, has a move): from
    where the previous item ended (or ``start``), as high as the parts printed so far require
    (another part: a hop above them; the own part: above its last layer, the others as they
    stand), lowered early on one-by-one plans (``descend``: :func:`descend_early`). All moves
    of a chunk of items at once (:meth:`Clearance.required_many`), the heights before each item
    the running maximum of the layers printed."""
    N = len(seq)
    W = np.zeros((N, 4, 3))
    retract = np.zeros(N, dtype=bool)
    inter = np.zeros(N, dtype=bool)
    has_move = np.zeros(N, dtype=bool)
    if not N:
        return W, retract, inter, has_move
    ks = np.array([k for k, _ in seq], dtype=int)
    zs = np.array([z[k][j] for k, j in seq], dtype=float)
    Q = np.array([timings[k][j].start for k, j in seq], dtype=float)
    E = np.array([timings[k][j].end for k, j in seq], dtype=float)
    P = np.empty_like(Q)
    P[1:] = E[:-1]
    kp = np.empty(N, dtype=int)
    kp[1:] = ks[:-1]
    kp[0] = -1
    first = 0 if start is not None else 1
    if start is not None:
        P[0] = np.asarray(start, dtype=float)
    H_run = np.zeros(n)
    for c0 in range(0, N, chunk):
        c1 = min(N, c0 + chunk)
        M = np.zeros((c1 - c0 + 1, n))
        M[0] = H_run
        M[np.arange(1, c1 - c0 + 1), ks[c0:c1]] = zs[c0:c1]
        cum = np.maximum.accumulate(M, axis=0)
        H_before, H_run = cum[:-1], cum[-1]
        lo = max(c0, first)
        if lo >= c1:
            continue
        rows = np.arange(lo, c1)
        Hb = H_before[lo - c0:]
        same = kp[rows] == ks[rows]
        hop = np.where(same, 0.0, settings.z_hop_mm)
        req = clearance.required_many(P[rows], Q[rows], Hb, hop, skip=np.where(same, ks[rows], -1))
        # the own part only needs the nozzle above its last layer
        own = Hb[np.arange(len(rows)), ks[rows]]
        req = np.where(same, np.maximum(req, own), req)
        W[rows] = move_waypoints_many(P[rows], Q[rows], np.maximum(np.maximum(req, P[rows, 2]), Q[rows, 2]))
        if descend:
            for r in np.flatnonzero(~same):
                W[rows[r]] = descend_early(W[rows[r]], clearance, Hb[r], settings.z_hop_mm)
        has_move[rows] = True
        d = Q[rows, :2] - P[rows, :2]
        retract[rows] = ~same | (np.hypot(d[:, 0], d[:, 1]) >= settings.retract_min_travel_mm)
        inter[rows] = (kp[rows] >= 0) & ~same
    return W, retract, inter, has_move


def build_schedule(timings: list[list[LayerTiming]], z: list[np.ndarray], clearance: Clearance,
                   machine: Machine, settings: MoveSettings, *, strategy: str,
                   band_height_mm: float | None = None, cooling: bool = True,
                   min_layer_time_s: float | None = None, tsp_solver: str | None = None,
                   time_limit_s: float = 2.0, start=None, heights_mm=None, groups: bool = False,
                   driver=None, order=None, memo: dict | None = None) -> Schedule:
    """Order the layers of every part by ``strategy`` and time the result (see the module doc).

    groups : band strategy -- parts of a band may share their layers' cooling time
        (:mod:`hybridfab.additive.cooling_groups`); sequential -- runs of consecutive parts of
        the print order may be printed layer by layer among themselves
    order : sequential only -- the parts' print order (default: shortest first)
    memo : a dict shared by the calls on one placement (same timings, clearance, machine and
        settings): the band orders' programme is run once per band height and start
    driver : a :class:`~hybridfab.driver.Driver` whose tsp stage orders the bands (when there are
        at most ``STAGE_MAX_BANDS``); None with ``tsp_solver``: a driver of that one solver
        and ``time_limit_s``; neither: the fast evaluator only
    """
    if driver is None and tsp_solver:
        from hybridfab.driver import Driver, StagePlan

        driver = Driver({"tsp": StagePlan("tsp", (tsp_solver,), time_limit_s)})
    n = len(timings)
    timer = MoveTimer(machine, settings)
    live = [np.array([np.isfinite(t.start[0]) for t in tk], dtype=bool) for tk in timings]
    z = [np.asarray(zk, dtype=float) for zk in z]
    if strategy == "sequential" and order is None:
        H = np.asarray(heights_mm if heights_mm is not None else [zk.max() if len(zk) else 0 for zk in z])
        order = list(np.argsort(H, kind="stable"))
    bands = _bands(z, live, strategy, band_height_mm, order)
    orderer = _Orderer(timer, driver)
    use_stage = len(bands) <= STAGE_MAX_BANDS
    seq: list[tuple[int, int]] = []
    band_of: list[int] = []
    cur = None if start is None else np.asarray(start, dtype=float)
    planned = None
    t_min = machine.cooling.min_layer_time_s if min_layer_time_s is None else min_layer_time_s
    grouping = None
    if strategy == "band" and len(bands) > 1:
        planned = _band_orders(bands, timings, z, cur, orderer, use_stage, clearance, timer,
                               settings.z_hop_mm, memo=memo,
                               key=("band orders", band_height_mm, None if cur is None else tuple(cur)))
    if strategy == "band" and groups:
        from hybridfab.additive.cooling_groups import grouped_sequence

        seq, band_of, grouping = grouped_sequence(bands, timings, z, cur, orderer, timer,
                                                  t_min if cooling else 0.0, settings.z_hop_mm, planned)
    if strategy == "sequential" and groups and len(bands) > 1:
        from hybridfab.additive.cooling_groups import grouped_sequential

        seq, band_of, grouping = grouped_sequential(bands, timings, z, cur, orderer, timer,
                                                    t_min if cooling else 0.0, settings.z_hop_mm)
    for b, blocks in enumerate(bands if grouping is None else []):
        if strategy == "sequential":
            idx = [0]
        elif planned is not None:
            idx = planned[b]
        else:
            starts = np.array([timings[k][js[0]].start for k, js in blocks])
            ends = np.array([timings[k][js[-1]].end for k, js in blocks])
            idx, _ = orderer.order(starts, ends, cur, use_stage)
        for i in idx:
            k, js = blocks[i]
            seq.extend((k, j) for j in js)
            band_of.extend([b] * len(js))
            cur = timings[k][js[-1]].end
    # pass 1: moves (heights depend on the order only)
    W, retract, inter, has_move = _moves_along(seq, timings, z, clearance, settings, n, start,
                                               strategy == "sequential")
    move_s = np.zeros(len(seq))
    if has_move.any():
        move_s[has_move] = timer.times(W[has_move], retract[has_move])
    # pass 2: cooling, with the times known
    clock = 0.0
    last: dict[int, tuple[int, float]] = {}
    factor: dict = {}
    cooling_s = 0.0
    part_s = [0.0] * n
    for i, (k, j) in enumerate(seq):
        clock += move_s[i]
        if cooling and t_min > 0 and k in last:
            jp, t0 = last[k]
            gap = clock - t0
            if gap < t_min:
                f, added = timings[k][jp].stretch(t_min - gap)
                if added > 0:
                    factor[(k, jp)] = f
                    clock += added
                    cooling_s += added
                    part_s[k] += added
        last[k] = (j, clock)
        clock += timings[k][j].time_s
        part_s[k] += timings[k][j].time_s
    print_s = float(sum(timings[k][j].time_s for k, j in seq))
    return Schedule(strategy=strategy, band_height_mm=band_height_mm,
                    band_tops_mm=[float(max(z[k][j] for k, js in bl for j in js)) for bl in bands]
                    if strategy != "layer" else [],
                    sequence=seq, band=band_of, waypoints=[W[i] if has_move[i] else None for i in range(len(seq))],
                    retract=retract, move_s=move_s, inter=inter, factor=factor, print_s=print_s,
                    cooling_s=cooling_s, travel_s=float(move_s[~inter].sum()),
                    transition_s=float(move_s[inter].sum()), transitions=int(inter.sum()),
                    part_s=part_s, results=orderer.results, groups=grouping)

"""Cooling groups: band by band, but small parts of a band share their layers' cooling time.

Printed alone for a whole band, a small part's layer is shorter than the minimum layer time, and
the printer slows it down (:mod:`hybridfab.additive.sequence` counts that). Within a band every
order of the layers is as safe as the band itself (every part stays within the band, so no head
box meets a part taller than the band allows, and every move gets its own safe height), so the
parts of a band can be split into *groups*: a group of one is printed as a block (the band
strategy), a group of several is printed layer by layer among its members -- each member's
layers then wait for the others' instead of being slowed down, at the price of one inter-part
move per member and layer. One group per band is layer by layer; all singletons are bands.

The grouping of each band is chosen greedily (merge the two groups whose merge lowers the
band's estimated time most, until no merge helps) on this model, per layer height ``z`` of a
group with ``m`` members present::

    m = 1:  t + c_self + min(max(0, T_min - t - c_self), stretch)      (block: own travel c_self)
    m > 1:  sum t + m c_move + min(max(0, T_min - sum t - m c_move), sum stretch)

plus one band transition (lift, travel, descent through the band) per extra group; ``c_move``
is a safe inter-part move over the group's mean nearest-neighbour distance. The schedule that
is finally written is timed exactly like every other (moves and cooling), not by this model.
"""

from __future__ import annotations

import numpy as np

from formulations.transition import rest_to_rest_time
from hybridfab.additive.transitions import MoveTimer, move_waypoints


class _BandModel:
    """Per-layer times of one band's blocks on a common grid of layer heights."""

    def __init__(self, blocks, timings, z, timer: MoveTimer, t_min: float, hop_mm: float):
        self.blocks, self.t_min = blocks, t_min
        keys = sorted({round(float(z[k][j]), 4) for k, js in blocks for j in js})
        col = {v: c for c, v in enumerate(keys)}
        m, L = len(blocks), len(keys)
        self.t = np.zeros((m, L))
        self.stretch = np.zeros((m, L))
        self.c_self = np.zeros((m, L))
        self.cols = [[col[round(float(z[k][j]), 4)] for j in js] for k, js in blocks]
        for i, (k, js) in enumerate(blocks):
            for a, j in enumerate(js):
                c = self.cols[i][a]
                lt = timings[k][j]
                self.t[i, c] = lt.time_s
                self.stretch[i, c] = lt.max_stretch_s
                if a:
                    prev = timings[k][js[a - 1]].end
                    self.c_self[i, c] = float(rest_to_rest_time(np.hypot(*(lt.start[:2] - prev[:2])),
                                                                timer.path_v, timer.path_a))
        self.present = self.t > 0
        self.centre = np.array([timings[k][js[0]].start[:2] for k, js in blocks])
        D = np.linalg.norm(self.centre[:, None] - self.centre[None], axis=2)
        np.fill_diagonal(D, np.inf)
        self.dist = D
        self.timer, self.hop = timer, hop_mm
        self._moves: dict = {}      # (d, z_from, z_to) -> time: the greedy merges ask again and again
        self._costs: dict = {}      # members (in the order given) -> cost
        z_lo = min(float(z[k][js[0]]) for k, js in blocks)
        z_hi = max(float(z[k][js[-1]]) for k, js in blocks)
        d = float(np.mean(np.min(D, axis=1))) if m > 1 else 0.0
        self.c_band = self._move(d, z_hi, z_lo)

    def _move(self, d_mm: float, z_from: float, z_to: float) -> float:
        key = (d_mm, z_from, z_to)
        t = self._moves.get(key)
        if t is None:
            W = move_waypoints(np.array([0.0, 0.0, z_from]), np.array([d_mm, 0.0, z_to]),
                               max(z_from, z_to) + self.hop)
            t = self._moves[key] = float(self.timer.times(W[None], np.array([True]))[0])
        return t

    def _group_d(self, g: np.ndarray) -> float:
        """The model's move length inside a group: the mean distance to the nearest member."""
        return float(np.mean(np.min(self.dist[np.ix_(g, g)], axis=1)))

    def prefetch(self, groups: list[list[int]]) -> None:
        """The moves of these groups' costs timed in one batch (the same times as one by one:
        the rows are independent), so that pricing them one by one finds them memoised."""
        keys = []
        for members in groups:
            if len(members) > 1 and tuple(members) not in self._costs:
                key = (self._group_d(np.asarray(members)), 0.0, 0.0)
                if key not in self._moves:
                    keys.append(key)
        keys = list(dict.fromkeys(keys))
        if not keys:
            return
        W = np.array([move_waypoints(np.array([0.0, 0.0, z_from]), np.array([d_mm, 0.0, z_to]),
                                     max(z_from, z_to) + self.hop) for d_mm, z_from, z_to in keys])
        for key, t in zip(keys, self.timer.times(W, np.ones(len(keys), dtype=bool))):
            self._moves[key] = float(t)

    def cost(self, members: list[int]) -> float:
        """The model's time of a group (memoised: the greedy merges price the same groups again)."""
        key = tuple(members)
        c = self._costs.get(key)
        if c is None:
            c = self._costs[key] = self._cost(members)
        return c

    def _cost(self, members: list[int]) -> float:
        g = np.asarray(members)
        t = self.t[g]
        if len(g) == 1:
            own = t[0] + self.c_self[g[0]]
            slow = np.minimum(np.maximum(0.0, self.t_min - own), self.stretch[g[0]])
            return float(np.sum(np.where(self.present[g[0]], own + slow, 0.0)))
        c_move = self._move(self._group_d(g), 0.0, 0.0)
        m = self.present[g].sum(axis=0)
        period = t.sum(axis=0) + m * c_move
        slow = np.minimum(np.maximum(0.0, self.t_min - period), self.stretch[g].sum(axis=0))
        return float(np.sum(np.where(m > 0, period + slow, 0.0)))


def choose_groups(model: _BandModel) -> list[list[int]]:
    """Greedy agglomerative grouping of the band's blocks (indices into ``model.blocks``)."""
    groups = [[i] for i in range(len(model.blocks))]
    cost = [model.cost(g) for g in groups]
    while len(groups) > 1:
        best = None
        model.prefetch([groups[a] + groups[b] for a in range(len(groups)) for b in range(a + 1, len(groups))])
        for a in range(len(groups)):
            for b in range(a + 1, len(groups)):
                merged = model.cost(groups[a] + groups[b])
                gain = cost[a] + cost[b] + model.c_band - merged
                if gain > 1e-9 and (best is None or gain > best[0]):
                    best = (gain, a, b, merged)
        if best is None:
            break
        _, a, b, merged = best
        groups[a] = sorted(groups[a] + groups[b])
        cost[a] = merged
        del groups[b], cost[b]
    return groups


def grouped_sequence(bands, timings, z, cur, orderer, timer: MoveTimer, t_min: float, hop_mm: float,
                     planned=None):
    """(sequence, band of each item, groups per band) of the band plan with cooling groups.

    planned : the plain band plan's block order per band, kept for bands without a group
    """
    seq: list[tuple[int, int]] = []
    band_of: list[int] = []
    chosen = []
    last_part = None
    for b, blocks in enumerate(bands):
        model = _BandModel(blocks, timings, z, timer, t_min, hop_mm)
        groups = choose_groups(model)
        chosen.append([[blocks[i][0] for i in g] for g in groups])
        if planned is not None and all(len(g) == 1 for g in groups):
            for i in planned[b]:
                k, js = blocks[i]
                seq.extend((k, j) for j in js)
                band_of.extend([b] * len(js))
                cur, last_part = timings[k][js[-1]].end, k
            continue
        nxt = {k for k, _ in bands[b + 1]} if b + 1 < len(bands) else set()
        # first the group holding the part the previous band ended on, last one that goes on
        first = next((g for g in groups if any(blocks[i][0] == last_part for i in g)), None)
        last = next((g for g in groups if g is not first and any(blocks[i][0] in nxt for i in g)), None)
        rest = [g for g in groups if g is not first and g is not last]
        ordered = [first] if first is not None else []
        pos = model.centre[first].mean(axis=0) if first is not None else (
            np.asarray(cur)[:2] if cur is not None else model.centre[0])
        while rest:
            d = [float(np.linalg.norm(model.centre[g].mean(axis=0) - pos)) for g in rest]
            g = rest.pop(int(np.argmin(d)))
            ordered.append(g)
            pos = model.centre[g].mean(axis=0)
        if last is not None:
            ordered.append(last)
        for gi, g in enumerate(ordered):
            if len(g) == 1:
                k, js = blocks[g[0]]
                seq.extend((k, j) for j in js)
                band_of.extend([b] * len(js))
                cur = timings[k][js[-1]].end
                last_part = k
                continue
            L = model.t.shape[1]
            at = {i: dict(zip(model.cols[i], blocks[i][1])) for i in g}
            for c in range(L):
                here = [i for i in g if c in at[i]]
                if not here:
                    continue
                starts = np.array([timings[blocks[i][0]][at[i][c]].start for i in here])
                ends = np.array([timings[blocks[i][0]][at[i][c]].end for i in here])
                end = None
                if gi == len(ordered) - 1 and c == max(max(at[i]) for i in g):
                    goes_on = [a for a, i in enumerate(here) if blocks[i][0] in nxt]
                    end = goes_on[0] if goes_on and len(here) > 1 else None
                idx, _ = orderer.order(starts, ends, cur, False, end=end)
                for a in idx:
                    k, j = blocks[here[a]][0], at[here[a]][c]
                    seq.append((k, j))
                    band_of.append(b)
                    cur = timings[k][j].end
                    last_part = k
    return seq, band_of, chosen


def choose_runs(model: _BandModel) -> list[list[int]]:
    """Greedy grouping like :func:`choose_groups`, but only of neighbours in the blocks' order: the
    groups are runs of consecutive blocks (a one-by-one plan keeps its print order)."""
    groups = [[i] for i in range(len(model.blocks))]
    cost = [model.cost(g) for g in groups]
    while len(groups) > 1:
        best = None
        for a in range(len(groups) - 1):
            merged = model.cost(groups[a] + groups[a + 1])
            gain = cost[a] + cost[a + 1] + model.c_band - merged
            if gain > 1e-9 and (best is None or gain > best[0]):
                best = (gain, a, merged)
        if best is None:
            break
        _, a, merged = best
        groups[a] = groups[a] + groups[a + 1]
        cost[a] = merged
        del groups[a + 1], cost[a + 1]
    return groups


def grouped_sequential(bands, timings, z, cur, orderer, timer: MoveTimer, t_min: float, hop_mm: float):
    """(sequence, band of each item, groups) of a one-by-one plan with cooling groups: runs of
    consecutive parts of the print order, a run of several printed layer by layer among its
    members, one run after another.

    Safe as the one-by-one plan: every member of a run is printed before every part of a later
    run (the order's constraints still hold), and within a run every part rises one layer at a
    time as in the layer strategy (the nozzle is at the top of the run's print). ``bands`` are the
    one-by-one bands (one block per part, in print order)."""
    blocks = [b[0] for b in bands]
    model = _BandModel(blocks, timings, z, timer, t_min, hop_mm)
    groups = choose_runs(model)
    seq: list[tuple[int, int]] = []
    band_of: list[int] = []
    for gi, g in enumerate(groups):
        if len(g) == 1:
            k, js = blocks[g[0]]
            seq.extend((k, j) for j in js)
            band_of.extend([gi] * len(js))
            cur = timings[k][js[-1]].end
            continue
        at = {i: dict(zip(model.cols[i], blocks[i][1])) for i in g}
        for c in range(model.t.shape[1]):
            here = [i for i in g if c in at[i]]
            if not here:
                continue
            starts = np.array([timings[blocks[i][0]][at[i][c]].start for i in here])
            ends = np.array([timings[blocks[i][0]][at[i][c]].end for i in here])
            idx, _ = orderer.order(starts, ends, cur, False)
            for a in idx:
                k, j = blocks[here[a]][0], at[here[a]][c]
                seq.append((k, j))
                band_of.append(gi)
                cur = timings[k][j].end
    return seq, band_of, [[[blocks[i][0] for i in g] for g in groups]]

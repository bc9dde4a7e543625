"""Time every layer of every part once, with the G-code estimator's motion planner.

The sequencer compares strategies by re-ordering whole layers, so a layer's own time (its paths
and the travels between them, from its first move to its last) is computed once per part, with
the same look-ahead planner as ``hybridfab estimate`` (:func:`hybridfab.gcode.estimate.estimate_moves`);
the planner is stopped at every layer start, because the move into a layer is the sequencer's.
What changes from one strategy to the next -- the moves between layers and parts, and the
cooling slowdown -- is added by :mod:`hybridfab.additive.sequence`.

Cooling: a layer may be slowed by a factor ``k`` on its printing rows, each row at most down to
the minimum print speed (``k_i <= feed_i / v_min``), as the estimator's (and PrusaSlicer's)
slowdown does; :meth:`LayerTiming.stretch` gives the factor that adds a requested time.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hybridfab.gcode.estimate import estimate_moves, limits_from_machine
from hybridfab.gcode.moves import Kind
from hybridfab.machine import Machine
from hybridfab.toolpath import Layer, PartToolpath, block_paths


@dataclass
class LayerTiming:
    """One layer's time and what cooling may stretch.

    time_s : the layer's own time, s (paths and the travels inside it)
    print_row_s : (m,) float, s -- time of each printing row
    kmax : (m,) float -- largest slowdown factor of each row (feed / minimum print speed, >= 1)
    start, end : (3,) float, mm -- where the layer's first path starts and its last ends
    """

    time_s: float
    print_row_s: np.ndarray
    kmax: np.ndarray
    start: np.ndarray
    end: np.ndarray

    @property
    def print_s(self) -> float:
        return float(self.print_row_s.sum())

    @property
    def max_stretch_s(self) -> float:
        return float(np.sum(self.print_row_s * (self.kmax - 1.0)))

    def stretch(self, add_s: float) -> tuple[float, float]:
        """(factor k, time actually added) so the printing rows last ``add_s`` longer."""
        p, kmax = self.print_row_s, self.kmax
        if add_s <= 0 or p.size == 0:
            return 1.0, 0.0
        need = p.sum() + add_s
        if self.max_stretch_s <= add_s:
            k = float(kmax.max())
        else:
            lo, hi = 1.0, float(kmax.max())
            for _ in range(50):
                mid = 0.5 * (lo + hi)
                lo, hi = (mid, hi) if np.sum(p * np.minimum(mid, kmax)) < need else (lo, mid)
            k = hi
        return k, float(np.sum(p * np.minimum(k, kmax)) - p.sum())


def _kind(d: np.ndarray, e: np.ndarray) -> np.ndarray:
    moving = np.any(d != 0, axis=1)
    xy = np.any(d[:, :2] != 0, axis=1)
    return np.select([moving & (e > 0), moving & xy, moving, e < 0, e > 0],
                     [Kind.PRINT, Kind.TRAVEL, Kind.Z_MOVE, Kind.RETRACT, Kind.UNRETRACT],
                     Kind.OTHER).astype(np.int64)


def layer_rows(layer: Layer, travel_speed_mm_s: float):
    """(delta (n, 4), feed (n,), kind (n,)) of one layer's moves, gaps bridged by a travel."""
    deltas, feeds = [], []
    pos = None
    for path in block_paths(layer)[0]:
        if path.n_segments == 0:
            continue
        if pos is not None and np.linalg.norm(path.start - pos) > 1e-4:
            deltas.append(np.r_[path.start - pos, 0.0][None])
            feeds.append(np.array([travel_speed_mm_s]))
        d = np.diff(path.xyz, axis=0)
        deltas.append(np.c_[d, path.e_mm])
        feeds.append(path.feed_mm_s)
        pos = path.end
    if not deltas:
        return np.zeros((0, 4)), np.zeros(0), np.zeros(0, dtype=np.int64)
    d = np.vstack(deltas)
    return d, np.concatenate(feeds), _kind(d[:, :3], d[:, 3])


def _endpoints(layer: Layer) -> tuple[np.ndarray, np.ndarray]:
    paths = [p for p in block_paths(layer)[0] if p.n_segments > 0]
    if not paths:
        z = np.array([np.nan, np.nan, layer.z_mm])
        return z, z
    return paths[0].start.copy(), paths[-1].end.copy()


def shifted(timings: list[LayerTiming], d) -> list[LayerTiming]:
    """The timings of the part translated by ``d`` (dx, dy, dz): the same times, the layers'
    start and end points moved (the arrays of times are shared, not copied)."""
    return [LayerTiming(t.time_s, t.print_row_s, t.kmax, t.start + d, t.end + d) for t in timings]


def time_parts(parts: list[PartToolpath], machine: Machine, *, travel_speed_mm_s: float | None = None,
               cache: dict | None = None) -> list[list[LayerTiming]]:
    """:func:`time_part` of every part, timed once per distinct toolpath: a translated copy
    (:meth:`PartToolpath.translated`) takes the timings of the part it was translated from, its
    start and end points moved by the same offsets, in the same order (the same arithmetic as
    the translation). ``cache``: {id(part): (part, timings)} shared between calls."""
    cache = {} if cache is None else cache
    out = []
    for p in parts:
        root, shifts = p.origin if p.origin is not None else (p, ())
        ent = cache.get(id(root))
        if ent is None or ent[0] is not root:
            ent = cache[id(root)] = (root, time_part(root, machine, travel_speed_mm_s=travel_speed_mm_s))
        t = ent[1]
        for d in shifts:
            t = shifted(t, d)
        out.append(t)
    return out


def time_part(part: PartToolpath, machine: Machine, *, travel_speed_mm_s: float | None = None,
              min_print_speed_mm_s: float | None = None) -> list[LayerTiming]:
    """:class:`LayerTiming` of every layer of ``part`` (one planner run over the whole part)."""
    v_travel = travel_speed_mm_s or machine.motion.travel_speed_mm_s
    v_min = machine.cooling.min_print_speed_mm_s if min_print_speed_mm_s is None else min_print_speed_mm_s
    rows, layer_of = [], []
    for j, lay in enumerate(part.layers):
        d, f, k = layer_rows(lay, v_travel)
        # a synchronising command first: the planner stops between layers
        rows.append((np.zeros((1, 4)), np.zeros(1), np.array([Kind.OTHER]), np.array(["M400"], object)))
        rows.append((d, f, k, np.full(len(d), "G1", dtype=object)))
        layer_of.append(np.full(len(d) + 1, j))
    if not rows:
        return []
    delta = np.vstack([r[0] for r in rows])
    feed = np.concatenate([r[1] for r in rows])
    kind = np.concatenate([r[2] for r in rows])
    codes = np.concatenate([r[3] for r in rows])
    layer = np.concatenate(layer_of)
    est = estimate_moves(delta, feed, kind, limits_from_machine(machine), layer=layer, codes=codes)
    t = est.row_time_s
    out = []
    for j, lay in enumerate(part.layers):
        sel = layer == j
        pr = sel & (kind == Kind.PRINT)
        kmax = np.maximum(1.0, feed[pr] / max(v_min, 1e-9))
        s, e = _endpoints(lay)
        out.append(LayerTiming(float(t[sel].sum()), t[pr].copy(), kmax, s, e))
    return out

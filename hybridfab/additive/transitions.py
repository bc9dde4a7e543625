"""Moves between blocks: retract, lift to a safe height, travel, lower, unretract.

The safe height of a move from ``p`` to ``q`` is the lowest travel height at which no head box
(``Machine.head.boxes``, plus the nozzle tip itself), swept along the straight XY travel, comes
below what has been printed so far: a box whose lowest point is ``z_min`` above the tip and
whose swept area touches part i's footprint needs ``z_travel + z_min >= H_i + hop``; a box
spanning the whole X axis (the gantry) needs it for every part whose Y range it overlaps. Boxes
are grown by ``xy_margin_mm`` (the verifier resolves the bed in cells of that order).

The time of a move is the ``transition/stop`` model: a rest-to-rest trapezoid per straight
segment (exact for the sharp-cornered polyline; the E-only retraction forces a stop anyway),
vectorised over all moves with :func:`formulations.transition.stop_time_batch`; the G-code
carries the same waypoints with each segment's cruise speed as its feed rate.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from formulations.transition import (
    TransitionProblem,
    lift_travel_time_batch,
    retract_time,
    segment_limits,
    stop_time_batch,
    transition_waypoints,
)
from hybridfab.machine import HeadBox, Machine


@dataclass(frozen=True)
class MoveSettings:
    travel_speed_mm_s: float = 150.0
    retract_mm: float = 0.8
    retract_speed_mm_s: float = 35.0
    retract_min_travel_mm: float = 2.0
    z_hop_mm: float = 1.0
    xy_margin_mm: float = 1.0


class Clearance:
    """Safe travel heights over the parts of a plate.

    footprints : list of shapely Polygons (the parts' outlines in the bed frame)
    """

    def __init__(self, footprints, machine: Machine, xy_margin_mm: float = 1.0):
        import shapely

        self.polys = np.array(footprints, dtype=object)
        for p in self.polys:
            shapely.prepare(p)
        b = np.array([p.bounds if not p.is_empty else (np.inf, np.inf, -np.inf, -np.inf) for p in self.polys])
        self.xmin, self.ymin, self.xmax, self.ymax = b[:, 0], b[:, 1], b[:, 2], b[:, 3]
        tip = HeadBox(name="nozzle tip", z_min_mm=0.0)
        m = xy_margin_mm
        self.boxes = [(box, (box.x_min_mm - m, box.x_max_mm + m, box.y_min_mm - m, box.y_max_mm + m))
                      for box in (tip, *machine.head.boxes)]

    def __setstate__(self, state):
        # a Clearance sent back from a worker process: its outlines prepared again (the
        # prepared index does not travel with a pickled geometry)
        import shapely

        self.__dict__.update(state)
        for p in self.polys:
            shapely.prepare(p)

    def required_mm(self, p, q, heights_mm: np.ndarray, hop_mm: float, skip: int | None = None) -> float:
        """Lowest travel height from ``p`` to ``q`` (xy) above parts printed to ``heights_mm``."""
        import shapely

        H = np.asarray(heights_mm, dtype=float)
        live = H > 0
        if skip is not None:
            live = live.copy()
            live[skip] = False
        idx_live = np.flatnonzero(live)       # the parts with material: the only candidates
        if not len(idx_live):
            return 0.0
        H_live = H[idx_live]
        need = 0.0
        y0, y1 = min(p[1], q[1]), max(p[1], q[1])
        px, py, qx, qy = float(p[0]), float(p[1]), float(q[0]), float(q[1])
        for box, (x0, x1, by0, by1) in self.boxes:
            ii = idx_live[H_live + hop_mm - box.z_min_mm > need]
            if not len(ii):
                continue
            if box.spans_x:
                hit = ii[(self.ymax[ii] >= y0 + by0) & (self.ymin[ii] <= y1 + by1)]
            else:
                # the swept region's bounding box (the hull of the box's corners at p and at q):
                # only a part whose bounding box meets it can meet the region
                xs = (x0 + px, x1 + px, x0 + qx, x1 + qx)
                ys = (by0 + py, by1 + py, by0 + qy, by1 + qy)
                lx, hx, ly, hy = min(xs), max(xs), min(ys), max(ys)
                ii = ii[(self.xmin[ii] <= hx) & (self.xmax[ii] >= lx) & (self.ymin[ii] <= hy) & (self.ymax[ii] >= ly)]
                if not len(ii):
                    continue
                corners = np.array([[x0, by0], [x1, by0], [x1, by1], [x0, by1]])
                pts = np.vstack([corners + p[:2], corners + q[:2]])
                swept = shapely.convex_hull(shapely.linestrings(pts))   # the hull of the 8 corners
                hit = ii[shapely.intersects(swept, self.polys[ii])]
            if len(hit):
                need = max(need, float(np.max(H[hit])) + hop_mm - box.z_min_mm)
        return need

    def required_many(self, P, Q, heights_mm, hop_mm, skip=None) -> np.ndarray:
        """:meth:`required_mm` of many moves at once, the same numbers: (K,) heights for the
        moves ``P[k] -> Q[k]`` (xy) above parts printed to ``heights_mm[k]`` ((K, n), or (n,)
        for all), with ``hop_mm`` a float or (K,) and ``skip`` None or (K,) part indices (-1:
        none); the parts tested as there, box by box, only those that can raise the height found."""
        import shapely

        P = np.asarray(P, dtype=float)
        Q = np.asarray(Q, dtype=float)
        K, n = len(P), len(self.polys)
        H = np.broadcast_to(np.asarray(heights_mm, dtype=float), (K, n))
        hop = np.broadcast_to(np.asarray(hop_mm, dtype=float), (K,))
        live = H > 0
        if skip is not None:
            live = live.copy()
            rows = np.flatnonzero(np.asarray(skip) >= 0)
            live[rows, np.asarray(skip)[rows]] = False
        need = np.zeros(K)
        if not K or not n:
            return need
        y0, y1 = np.minimum(P[:, 1], Q[:, 1]), np.maximum(P[:, 1], Q[:, 1])
        for box, (x0, x1, by0, by1) in self.boxes:
            val = H + hop[:, None] - box.z_min_mm
            cand = live & (val > need[:, None])     # only a part that can raise the height
            if box.spans_x:
                hit = cand & (self.ymax[None] >= (y0 + by0)[:, None]) & (self.ymin[None] <= (y1 + by1)[:, None])
                mk, pk = np.nonzero(hit)
            else:
                xs = np.stack([x0 + P[:, 0], x1 + P[:, 0], x0 + Q[:, 0], x1 + Q[:, 0]])
                ys = np.stack([by0 + P[:, 1], by1 + P[:, 1], by0 + Q[:, 1], by1 + Q[:, 1]])
                lx, hx, ly, hy = xs.min(axis=0), xs.max(axis=0), ys.min(axis=0), ys.max(axis=0)
                cand &= ((self.xmin[None] <= hx[:, None]) & (self.xmax[None] >= lx[:, None])
                         & (self.ymin[None] <= hy[:, None]) & (self.ymax[None] >= ly[:, None]))
                mk, pk = np.nonzero(cand)
                if not len(mk):
                    continue
                corners = np.array([[x0, by0], [x1, by0], [x1, by1], [x0, by1]])
                rows, inv = np.unique(mk, return_inverse=True)
                pts = np.concatenate([corners[None] + P[rows, None, :2], corners[None] + Q[rows, None, :2]], axis=1)
                swept = shapely.convex_hull(shapely.linestrings(pts))   # the hull of the 8 corners
                # the prepared outline first: GEOS's prepared test (the same answer, faster)
                ok = shapely.intersects(self.polys[pk], swept[inv])
                mk, pk = mk[ok], pk[ok]
            if len(mk):
                top = np.full(K, -np.inf)
                np.maximum.at(top, mk, val[mk, pk])
                need = np.maximum(need, top)
        return need


def move_waypoints(p, q, z_travel_mm: float) -> np.ndarray:
    """(4, 3): p, lifted p, lifted q, q (a point above the travel height is not lifted)."""
    p = np.asarray(p, dtype=float)
    q = np.asarray(q, dtype=float)
    z1 = max(z_travel_mm, p[2])
    z2 = max(z_travel_mm, q[2])
    return np.array([p, [p[0], p[1], z1], [q[0], q[1], z2], q])


def move_waypoints_many(P, Q, z_travel_mm) -> np.ndarray:
    """(K, 4, 3): :func:`move_waypoints` of every row of P, Q ((K, 3)) at the heights (K,)."""
    P = np.asarray(P, dtype=float)
    Q = np.asarray(Q, dtype=float)
    z = np.asarray(z_travel_mm, dtype=float)
    W = np.empty((len(P), 4, 3))
    W[:, 0], W[:, 3] = P, Q
    W[:, 1, :2], W[:, 2, :2] = P[:, :2], Q[:, :2]
    W[:, 1, 2] = np.maximum(z, P[:, 2])
    W[:, 2, 2] = np.maximum(z, Q[:, 2])
    return W


class MoveTimer:
    """``stop`` times and feed rates of moves under the machine's limits."""

    def __init__(self, machine: Machine, settings: MoveSettings):
        mo = machine.motion
        self.vmax = np.array(mo.max_feed_mm_s.as_tuple()[:3], dtype=float)
        self.amax = np.array(mo.max_accel_mm_s2.as_tuple()[:3], dtype=float)
        self.path_v = settings.travel_speed_mm_s
        self.path_a = mo.accel_travel_mm_s2
        self.settings = settings
        self.retract_pair_s = retract_pair_s(machine, settings.retract_mm, settings.retract_speed_mm_s)
        self.retract_speed_mm_s = min(settings.retract_speed_mm_s, mo.max_feed_mm_s.e)

    def times(self, waypoints: np.ndarray, retract: np.ndarray) -> np.ndarray:
        """(B,) s for (B, n, 3) waypoints; ``retract`` (B,) bool adds the retract/unretract pair."""
        if len(waypoints) == 0:
            return np.zeros(0)
        t = stop_time_batch(waypoints, self.vmax, self.amax, self.path_v, self.path_a)
        return t + np.where(retract, self.retract_pair_s, 0.0)

    def feeds(self, waypoints: np.ndarray) -> np.ndarray:
        """(n - 1,) cruise speed of each segment (the feed rate to write), mm/s; for (B, n, 3)
        waypoints (B, n - 1), each move's the same as alone (the rows are independent)."""
        _, v, _ = segment_limits(np.diff(waypoints, axis=-2), self.vmax, self.amax, self.path_v, self.path_a)
        return np.where(np.isfinite(v), v, self.path_v)


# -- the transition stage with a machine's limits filled in (one move, or many at once) --

def motion_limits(machine) -> dict:
    """Per-axis limits (X, Y, Z, E) and the travel caps of a machine profile."""
    m = machine.motion
    return {"vmax_mm_s": np.array(m.max_feed_mm_s.as_tuple(), dtype=float),
            "amax_mm_s2": np.array(m.max_accel_mm_s2.as_tuple(), dtype=float),
            "path_vmax_mm_s": float(m.travel_speed_mm_s),
            "path_amax_mm_s2": float(m.accel_travel_mm_s2)}


def transition_problem(machine, start, end, z_safe_mm: float | None, *, via=None, deviation_mm: float = 0.0,
                       retract_mm: float = 0.8, retract_speed_mm_s: float | None = 35.0,
                       lift_radius_mm: float = 5.0, name: str = "") -> TransitionProblem:
    """The transition ``start -> (lift) -> via... -> (lower) -> end`` on ``machine``.

    start, end : (3,) float, mm;  z_safe_mm : travel height (None: no lift)
    via : (k, 2) XY or (k, 3) XYZ corners;  deviation_mm : δ for rounded solvers (toppra, socp)
    """
    lim = motion_limits(machine)
    return TransitionProblem(
        transition_waypoints(start, end, z_safe_mm, via), lim["vmax_mm_s"], lim["amax_mm_s2"],
        path_vmax_mm_s=lim["path_vmax_mm_s"], path_amax_mm_s2=lim["path_amax_mm_s2"],
        deviation_mm=deviation_mm, z_safe_mm=z_safe_mm, lift_radius_mm=lift_radius_mm,
        retract_mm=retract_mm, retract_speed_mm_s=retract_speed_mm_s,
        retract_accel_mm_s2=machine.motion.accel_retract_mm_s2, name=name)


def retract_pair_s(machine, retract_mm: float = 0.8, retract_speed_mm_s: float = 35.0) -> float:
    """Time of one retract plus one unretract at rest, s."""
    m = machine.motion
    if retract_mm <= 0:
        return 0.0
    v = min(m.max_feed_mm_s.e, retract_speed_mm_s)
    a = min(m.max_accel_mm_s2.e, m.accel_retract_mm_s2)
    return 2.0 * retract_time(retract_mm, v, a)


def stop_times(machine, starts, ends, z_safe_mm, *, retract_mm: float = 0.8,
               retract_speed_mm_s: float = 35.0) -> np.ndarray:
    """``stop`` times of many lift-travel-lower transitions, s.

    starts, ends : (B, 3) float, mm;  z_safe_mm : float or (B,)  ->  (B,) float, s
    """
    lim = motion_limits(machine)
    return lift_travel_time_batch(starts, ends, z_safe_mm, lim["vmax_mm_s"][:3], lim["amax_mm_s2"][:3],
                                  lim["path_vmax_mm_s"], lim["path_amax_mm_s2"],
                                  extra_s=retract_pair_s(machine, retract_mm, retract_speed_mm_s))


def stop_times_polylines(machine, waypoints, *, retract_mm: float = 0.8,
                         retract_speed_mm_s: float = 35.0) -> np.ndarray:
    """``stop`` times of (B, n, 3) padded polylines (see ``stop_time_batch``), s."""
    lim = motion_limits(machine)
    return stop_time_batch(waypoints, lim["vmax_mm_s"][:3], lim["amax_mm_s2"][:3], lim["path_vmax_mm_s"],
                           lim["path_amax_mm_s2"], extra_s=retract_pair_s(machine, retract_mm, retract_speed_mm_s))

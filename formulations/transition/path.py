"""The rounded transition path: straight lines joined by circular arcs of maximum deviation δ.

Not a spline through the waypoints: a cubic through sparse travel waypoints wanders far off the
polyline and below the print surface. Not the raw polyline either: it has
no curvature at its corners, so a path parametrisation would carry full speed through them.

A corner with turn angle θ is replaced by the arc of radius ``R = δ / (1/cos(θ/2) - 1)`` tangent
to both segments, whose midpoint lies ``δ`` from the corner (tangent length ``R tan(θ/2)``,
capped at half of either adjacent segment, which lowers R). Corners that cannot be rounded
(reversals, δ = 0) split the path into pieces that start and end at rest.

The path is parametrised by arc length, so ``|q'(s)| = 1`` everywhere.
"""

from __future__ import annotations

import numpy as np

from formulations.tolerances import TOL

#: a corner turning more than this (rad) is a reversal: not rounded, the head stops there
MAX_ROUND_TURN_RAD = np.pi - 1e-3


def _unit(d: np.ndarray) -> np.ndarray:
    return d / np.linalg.norm(d)


def dedupe(waypoints: np.ndarray, tol_mm: float = 1e-9) -> np.ndarray:
    """Drop consecutive repeated points. waypoints : (n, 3) float, mm."""
    w = np.asarray(waypoints, dtype=float)
    keep = np.r_[True, np.linalg.norm(np.diff(w, axis=0), axis=1) > tol_mm]
    return w[keep]


def turn_angles(waypoints: np.ndarray) -> np.ndarray:
    """(n-2,) float, rad -- direction change at each interior waypoint (0 = straight on)."""
    d = np.diff(waypoints, axis=0)
    u = d / np.linalg.norm(d, axis=1)[:, None]
    c = np.clip(np.sum(u[:-1] * u[1:], axis=1), -1.0, 1.0)
    return np.arccos(c)


class LineArcPath:
    """Lines and arcs through one piece of a polyline, every interior corner rounded.

    waypoints : (n, 3) float, mm -- no repeated consecutive points, no reversal at a corner
    deviation_mm : float -- maximum distance of an arc from its corner (> 0 for rounding)
    tangent_caps_mm : (n-2,) float or None -- extra cap on each corner's tangent length

    Elements are stored as arrays: ``kind`` (0 line, 1 arc), ``s0`` (start arc length), ``length``,
    and per element the geometry (line: start point ``p``, unit ``u``; arc: center ``c``, radius
    ``r``, in-plane unit vectors ``e1``, ``e2``: ``q = c + r (cos φ e1 + sin φ e2)``).
    """

    def __init__(self, waypoints: np.ndarray, deviation_mm: float,
                 tangent_caps_mm: np.ndarray | None = None):
        w = np.asarray(waypoints, dtype=float)
        if w.ndim != 2 or w.shape[1] != 3 or w.shape[0] < 2:
            raise ValueError(f"waypoints must be (n>=2, 3), got {w.shape}")
        seg = np.diff(w, axis=0)
        seg_len = np.linalg.norm(seg, axis=1)
        if np.any(seg_len <= 0):
            raise ValueError("repeated consecutive waypoints; call dedupe() first")
        n_corner = w.shape[0] - 2
        tangents = np.zeros(n_corner)
        radii = np.zeros(n_corner)
        theta = turn_angles(w) if n_corner else np.zeros(0)
        if np.any(theta > MAX_ROUND_TURN_RAD):
            raise ValueError("a corner reverses direction; split the path there")
        for i in range(n_corner):
            th = theta[i]
            if th < TOL.straight_turn_rad or deviation_mm <= 0:
                continue
            r = deviation_mm / (1.0 / np.cos(th / 2) - 1.0)
            t = r * np.tan(th / 2)
            cap = 0.5 * min(seg_len[i], seg_len[i + 1])
            if tangent_caps_mm is not None:
                cap = min(cap, float(tangent_caps_mm[i]))
            if t > cap:
                t = cap
                r = t / np.tan(th / 2)
            tangents[i], radii[i] = t, r
        self.waypoints = w
        self.deviation_mm = float(deviation_mm)
        self.turn_rad = theta
        self.tangent_mm = tangents
        self.radius_mm = radii
        kinds, s0, lens, p, u, c, rr, e1, e2 = [], [], [], [], [], [], [], [], []
        s = 0.0
        for k in range(seg.shape[0]):
            uk = seg[k] / seg_len[k]
            t_in = tangents[k - 1] if k >= 1 else 0.0
            t_out = tangents[k] if k < n_corner else 0.0
            a = w[k] + t_in * uk
            L = seg_len[k] - t_in - t_out
            if L > 1e-12:
                kinds.append(0)
                s0.append(s)
                lens.append(L)
                p.append(a)
                u.append(uk)
                c.append(np.zeros(3))
                rr.append(0.0)
                e1.append(np.zeros(3))
                e2.append(np.zeros(3))
                s += L
            if k < n_corner and tangents[k] > 0:
                u_out = seg[k + 1] / seg_len[k + 1]
                r = radii[k]
                th = theta[k]
                start = w[k + 1] - tangents[k] * uk
                normal = _unit(u_out - uk)          # towards the arc's centre (inside the corner)
                centre = w[k + 1] + normal * r / np.cos(th / 2)
                kinds.append(1)
                s0.append(s)
                lens.append(r * th)
                p.append(start)
                u.append(uk)
                c.append(centre)
                rr.append(r)
                e1.append((start - centre) / r)
                e2.append(uk)
                s += r * th
        self.kind = np.array(kinds)
        self.s0 = np.array(s0)
        self.elem_length = np.array(lens)
        self._p, self._u = np.array(p), np.array(u)
        self._c, self._r = np.array(c), np.array(rr)
        self._e1, self._e2 = np.array(e1), np.array(e2)
        self.length = float(s)

    @property
    def joints(self) -> np.ndarray:
        """(k+1,) float, mm -- arc lengths where elements meet (curvature jumps), ends included."""
        return np.r_[self.s0, self.length]

    def __call__(self, s, order: int = 0, side: str = "right") -> np.ndarray:
        """Position (order 0), unit tangent (1) or curvature vector (2) at arc lengths ``s``.

        s : float or (m,) float, mm -> (3,) or (m, 3)
        side : at a joint, the element that starts there ("right") or ends there ("left");
            the curvature jumps at joints, so limits must hold with both
        """
        scalar = np.ndim(s) == 0
        ss = np.clip(np.atleast_1d(np.asarray(s, dtype=float)), 0.0, self.length)
        how = {"right": "right", "left": "left"}[side]
        idx = np.clip(np.searchsorted(self.s0, ss, side=how) - 1, 0, len(self.s0) - 1)
        ds = ss - self.s0[idx]
        out = np.empty((ss.size, 3))
        line = self.kind[idx] == 0
        li = idx[line]
        if order == 0:
            out[line] = self._p[li] + ds[line, None] * self._u[li]
        elif order == 1:
            out[line] = self._u[li]
        else:
            out[line] = 0.0
        arc = ~line
        if np.any(arc):
            ai = idx[arc]
            r = self._r[ai][:, None]
            phi = (ds[arc] / self._r[ai])[:, None]
            cos, sin = np.cos(phi), np.sin(phi)
            e1, e2 = self._e1[ai], self._e2[ai]
            if order == 0:
                out[arc] = self._c[ai] + r * (cos * e1 + sin * e2)
            elif order == 1:
                out[arc] = -sin * e1 + cos * e2
            else:
                out[arc] = -(cos * e1 + sin * e2) / r
        return out[0] if scalar else out


def split_pieces(waypoints: np.ndarray, deviation_mm: float) -> list[np.ndarray]:
    """Cut a polyline at the corners that are not rounded (all of them when δ = 0, reversals).

    waypoints : (n, 3) float, mm -> list of (k, 3) sub-polylines sharing their end points
    """
    w = dedupe(waypoints)
    if w.shape[0] < 2:
        return []
    theta = turn_angles(w) if w.shape[0] > 2 else np.zeros(0)
    if deviation_mm <= 0:
        cuts = [i + 1 for i, th in enumerate(theta) if th >= TOL.straight_turn_rad]
    else:
        cuts = [i + 1 for i, th in enumerate(theta) if th > MAX_ROUND_TURN_RAD]
    bounds = [0, *cuts, w.shape[0] - 1]
    return [w[a:b + 1] for a, b in zip(bounds[:-1], bounds[1:])]


def graded_grid(path: LineArcPath, h0_mm: float = 0.005, ratio: float = 1.4, h_max_mm: float = 2.0,
                arc_step_deg: float = 2.5, extra: np.ndarray | None = None) -> np.ndarray:
    """Gridpoints in [0, L]: every joint, lines graded from ``h0_mm`` at both ends by ``ratio`` up to
    ``h_max_mm`` spacing, arcs in uniform steps of at most ``arc_step_deg`` (and at least 4)
    (notes §5: a grid graded towards the joints reaches 0.2 % with ~240 points on a 3-corner
    path, where a uniform one needs ~700 for 1-3 %).

    The arc step bounds what the limits checked at gridpoints miss between them: an axis'
    share of the centripetal acceleration peaks at most ``1/cos(step/2)`` above its values at
    the two ends of an interval (0.02 % at 2.5°); so does an axis velocity that mixes a turning
    tangent with a changing path speed (0.5 % seen at 5°, hence 2.5°).

    extra : arc lengths to include as well (e.g. known switch points of a straight piece)
    """
    pts = [path.joints]
    for kind, s0, L, r in zip(path.kind, path.s0, path.elem_length, path._r):
        if kind == 1:
            n_int = max(4, int(np.ceil(np.degrees(L / r) / arc_step_deg)))
            pts.append(s0 + np.linspace(0.0, L, n_int + 1))
            continue
        steps = []
        h, acc = h0_mm, 0.0
        while acc + h < L / 2:
            acc += h
            steps.append(acc)
            h = min(h * ratio, h_max_mm)
        d = np.array(steps)
        pts.extend([s0 + d, s0 + L - d])
    if extra is not None:
        pts.append(np.asarray(extra, dtype=float))
    g = np.unique(np.clip(np.concatenate(pts), 0.0, path.length))
    keep = np.r_[True, np.diff(g) > 1e-9]
    g = g[keep]
    g[-1] = path.length
    return g

"""Footprint of an oriented part: the top-view convex hull and its minimum-area rectangle.

The rectangle comes from rotating calipers (thesis §3.3, steps 1-7): the minimum-area enclosing
rectangle has one side collinear with an edge of the convex hull, so it is enough to rotate the
hull by minus each edge's angle, take the axis-aligned box, and keep the smallest. The part is
then yawed by minus that angle so that the rectangle is axis-aligned on the bed.

Points closer than ``TOL.merge`` are merged before any hull: Qhull fails on near-duplicates
that a property test finds within seconds (see STYLE.md §6).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from formulations.tolerances import TOL


def dedupe_points(xy, tol: float = TOL.merge) -> np.ndarray:
    """Merge points closer than about ``tol`` (grid snapping), keeping one representative each.

    xy : (n, 2) float, mm. Returns (m, 2) float, m <= n.
    """
    xy = np.asarray(xy, dtype=float).reshape(-1, 2)
    if len(xy) == 0:
        return xy
    keys = np.floor(xy / tol).astype(np.int64)
    _, idx = np.unique(keys, axis=0, return_index=True)
    return xy[np.sort(idx)]


def convex_hull_2d(xy) -> np.ndarray:
    """Convex hull of points in the plane, counter-clockwise, first vertex not repeated.

    xy : (n, 2) float, mm. Returns (k, 2) float: k >= 3 for a proper polygon, 2 for collinear
    points (the extreme pair), 1 for a single point.
    """
    from scipy.spatial import ConvexHull, QhullError

    pts = dedupe_points(xy)
    if len(pts) == 0:
        raise ValueError("no points to take the hull of")
    if len(pts) <= 2:
        return pts
    centred = pts - pts.mean(axis=0)
    # a rank test first: Qhull refuses (nearly) collinear input
    s = np.linalg.svd(centred, compute_uv=False)
    if s[1] <= 1e-9 * max(s[0], 1.0):
        return _extreme_pair(pts)
    try:
        hull = ConvexHull(pts)
    except QhullError:
        return _extreme_pair(pts)
    return pts[hull.vertices]  # scipy orders 2-D hull vertices counter-clockwise


def _extreme_pair(pts: np.ndarray) -> np.ndarray:
    c = pts - pts.mean(axis=0)
    _, _, vt = np.linalg.svd(c, full_matrices=False)
    t = c @ vt[0]
    return pts[[int(np.argmin(t)), int(np.argmax(t))]]


@dataclass(frozen=True)
class MinRect:
    """An oriented rectangle: centre (mm), size along its own axes (mm), angle of its first axis.

    ``corners`` are counter-clockwise, (4, 2) float, mm.
    """

    center: tuple[float, float]
    width_mm: float
    height_mm: float
    angle_rad: float

    @property
    def area_mm2(self) -> float:
        return self.width_mm * self.height_mm

    @property
    def corners(self) -> np.ndarray:
        c, s = np.cos(self.angle_rad), np.sin(self.angle_rad)
        ax = np.array([c, s]) * self.width_mm / 2
        ay = np.array([-s, c]) * self.height_mm / 2
        o = np.asarray(self.center)
        return np.array([o - ax - ay, o + ax - ay, o + ax + ay, o - ax + ay])


def _boxes_at(hull: np.ndarray, angles: np.ndarray):
    """Axis-aligned boxes of the hull rotated by -angle: (lo (k,2), hi (k,2))."""
    c, s = np.cos(angles), np.sin(angles)
    # coordinates along the rectangle's axes u = (c, s), v = (-s, c)
    u = hull[:, 0][None, :] * c[:, None] + hull[:, 1][None, :] * s[:, None]
    v = -hull[:, 0][None, :] * s[:, None] + hull[:, 1][None, :] * c[:, None]
    return np.c_[u.min(1), v.min(1)], np.c_[u.max(1), v.max(1)]


def _rect_from_box(lo, hi, angle: float) -> MinRect:
    cu, cv = (lo + hi) / 2
    c, s = np.cos(angle), np.sin(angle)
    center = (float(cu * c - cv * s), float(cu * s + cv * c))
    return MinRect(center, float(hi[0] - lo[0]), float(hi[1] - lo[1]), float(angle))


def _normalise(rect: MinRect) -> MinRect:
    """Same rectangle with its angle in [-pi/4, pi/4): the smallest yaw that aligns it."""
    a, w, h = rect.angle_rad, rect.width_mm, rect.height_mm
    a = (a + np.pi / 4) % (np.pi / 2) - np.pi / 4
    turns = int(round((rect.angle_rad - a) / (np.pi / 2))) % 2
    if turns:
        w, h = h, w
    return MinRect(rect.center, w, h, float(a))


def min_area_rect(xy) -> MinRect:
    """Minimum-area enclosing rectangle of points by rotating calipers (thesis steps 1-7).

    1. convex hull of the points; 2. the angle of each hull edge; 3. rotate the hull by minus
    that angle; 4. its axis-aligned box; 5. the box's area; 6. keep the smallest; 7. rotate
    the box back. Degenerate input (one point, collinear points) gives a zero-width rectangle.

    xy : (n, 2) float, mm. The returned angle lies in [-pi/4, pi/4).
    """
    hull = convex_hull_2d(xy)
    if len(hull) == 1:
        return MinRect((float(hull[0, 0]), float(hull[0, 1])), 0.0, 0.0, 0.0)
    edges = np.roll(hull, -1, axis=0) - hull
    angles = np.unique(np.mod(np.arctan2(edges[:, 1], edges[:, 0]), np.pi / 2))
    lo, hi = _boxes_at(hull, angles)
    size = hi - lo
    area = size[:, 0] * size[:, 1]
    if len(hull) == 2:  # a segment: align with it
        area = np.minimum(size[:, 0], size[:, 1])
    k = int(np.argmin(area))
    return _normalise(_rect_from_box(lo[k], hi[k], float(angles[k])))


def brute_force_rect(xy, n_angles: int = 20000) -> MinRect:
    """Smallest enclosing rectangle over a uniform scan of angles in [0, pi/2) (for tests)."""
    pts = dedupe_points(xy)
    angles = np.linspace(0.0, np.pi / 2, n_angles, endpoint=False)
    lo, hi = _boxes_at(pts, angles)
    size = hi - lo
    k = int(np.argmin(size[:, 0] * size[:, 1]))
    return _normalise(_rect_from_box(lo[k], hi[k], float(angles[k])))


def yaw_matrix(angle_rad: float) -> np.ndarray:
    """(4, 4) homogeneous rotation about +Z by ``angle_rad``."""
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    m = np.eye(4)
    m[:2, :2] = [[c, -s], [s, c]]
    return m


@dataclass(frozen=True)
class Footprint:
    """A part's footprint after the yaw that aligns its minimum rectangle with the bed axes.

    outline : (k, 2) float, mm -- convex hull in the part's yawed frame (counter-clockwise)
    rect_min, rect_max : (2,) float, mm -- the axis-aligned minimum rectangle in that frame
    yaw_rad : float -- rotation about Z applied to the oriented part
    """

    outline: np.ndarray
    rect_min: np.ndarray
    rect_max: np.ndarray
    yaw_rad: float

    @property
    def size(self) -> np.ndarray:
        return self.rect_max - self.rect_min


def footprint(vertices) -> Footprint:
    """Footprint of an oriented part (vertices in the bed's orientation, any position).

    vertices : (n, 3) float, mm. The yaw makes the minimum-area rectangle axis-aligned.
    """
    v = np.asarray(vertices, dtype=float)
    hull = convex_hull_2d(v[:, :2])
    rect = min_area_rect(hull)
    yaw = -rect.angle_rad
    c, s = np.cos(yaw), np.sin(yaw)
    rot = np.array([[c, -s], [s, c]])
    outline = hull @ rot.T
    # after the yaw the minimum rectangle is the outline's axis-aligned box
    return Footprint(outline=outline, rect_min=outline.min(axis=0), rect_max=outline.max(axis=0),
                     yaw_rad=float(yaw))

"""Perimeter loops (inward offsets), rectilinear/grid fill lines and their linking into paths."""

from __future__ import annotations

import math

import numpy as np


def polygons(geom) -> list:
    """The Polygons of a (Multi)Polygon / GeometryCollection, empty ones dropped."""
    import shapely

    if geom is None or geom.is_empty:
        return []
    if isinstance(geom, shapely.Polygon):
        return [geom]
    out = []
    for g in getattr(geom, "geoms", []):
        out.extend(polygons(g))
    return out


def inset(geom, d_mm: float):
    """Inward offset by ``d_mm`` with sharp (mitred) corners."""
    return geom.buffer(-d_mm, join_style="mitre", mitre_limit=3.0) if d_mm > 0 else geom


def loops(poly) -> list[np.ndarray]:
    """Closed rings of a polygon ((k, 2) arrays, first point repeated): exterior, then holes."""
    rings = [poly.exterior, *poly.interiors]
    return [np.asarray(r.coords)[:, :2] for r in rings if len(r.coords) >= 4]


def seam_start(ring: np.ndarray, rule: str, near: np.ndarray | None) -> np.ndarray:
    """Rotate a closed ring to start at its seam vertex.

    rule "aligned": the rear-most vertex (max y, then min x), so seams line up from layer to layer;
    "nearest": the vertex nearest to ``near`` (the nozzle), which shortens travels.
    """
    pts = ring[:-1]
    if rule == "nearest" and near is not None:
        k = int(np.argmin(np.sum((pts - near[:2]) ** 2, axis=1)))
    else:
        k = int(np.lexsort((pts[:, 0], -np.round(pts[:, 1], 3)))[0])
    pts = np.roll(pts, -k, axis=0)
    return np.vstack([pts, pts[:1]])


def fill_lines(region, spacing_mm: float, angle_rad: float, *, phase_mm: float = 0.0) -> list[np.ndarray]:
    """Parallel lines ``spacing_mm`` apart at ``angle_rad``, clipped to ``region``.

    The line grid is fixed in the plate frame (through the origin, shifted by ``phase_mm``), so
    the same pattern continues from layer to layer. Returns (2, 2) arrays (start, end).
    """
    import shapely

    if region.is_empty or spacing_mm <= 0:
        return []
    d = np.array([math.cos(angle_rad), math.sin(angle_rad)])
    nrm = np.array([-d[1], d[0]])
    xmin, ymin, xmax, ymax = region.bounds
    corners = np.array([[xmin, ymin], [xmax, ymin], [xmax, ymax], [xmin, ymax]])
    s = corners @ nrm
    t = corners @ d
    k0 = math.floor((s.min() - phase_mm) / spacing_mm)
    k1 = math.ceil((s.max() - phase_mm) / spacing_mm)
    ks = np.arange(k0, k1 + 1) * spacing_mm + phase_mm
    if not len(ks):
        return []
    a = ks[:, None] * nrm + (t.min() - 1) * d
    b = ks[:, None] * nrm + (t.max() + 1) * d
    lines = shapely.linestrings(np.stack([a, b], axis=1))
    parts = shapely.get_parts(shapely.intersection(lines, region))
    parts = parts[shapely.get_type_id(parts) == 1]            # LineStrings (no touching points)
    if not len(parts):
        return []
    parts = parts[shapely.get_num_coordinates(parts) >= 2]
    if not len(parts):
        return []
    n = shapely.get_num_coordinates(parts)
    xy = shapely.get_coordinates(parts)
    last = np.cumsum(n) - 1
    ends = np.stack([xy[last - n + 1], xy[last]], axis=1)     # (k, 2, 2) first and last vertex
    keep = np.hypot(*(ends[:, 1] - ends[:, 0]).T) > 1e-6
    return list(ends[keep])


def link_lines(segments: list[np.ndarray], region, max_link_mm: float,
               start: np.ndarray | None = None, avoid=None) -> list[np.ndarray]:
    """Chain segments into few polylines: greedy nearest end, joined by a connector when the
    connector is short and stays inside ``region`` and out of ``avoid`` (else a new polyline
    starts).

    segments : list of (2, 2) arrays; returns a list of (k, 2) polylines
    avoid : optional (prepared) geometry no connector may enter, or a callable taking (k, 2)
        points and returning whether each is out of bounds
    """
    import shapely

    if not segments:
        return []
    seg = np.array(segments)              # (n, 2, 2)
    n = len(seg)
    pos = seg[0, 0] if start is None else np.asarray(start[:2], float)
    # the greedy order first (it does not depend on which connectors are kept)
    ex, ey = seg[:, :, 0].ravel(), seg[:, :, 1].ravel()   # endpoint 2k: start of k, 2k + 1: its end
    gone = np.zeros(2 * n)                                  # +inf once the segment is used
    order = np.empty((n, 2, 2))
    dist = np.empty(n)
    for i in range(n):
        d = (ex - pos[0]) ** 2 + (ey - pos[1]) ** 2 + gone
        j = int(np.argmin(d))
        k = j // 2
        order[i] = seg[k] if j % 2 == 0 else seg[k, ::-1]
        dist[i] = d[j]
        gone[2 * k:2 * k + 2] = np.inf
        pos = order[i, 1]
    # then every candidate connector at once: 9 points along it must lie in the region
    link = np.zeros(n, bool)
    cand = np.flatnonzero(np.sqrt(dist[1:]) <= max_link_mm) + 1
    if len(cand):
        inside = region.buffer(1e-3, quad_segs=1)
        shapely.prepare(inside)
        a, b = order[cand - 1, 1], order[cand, 0]           # previous end -> next start
        t = np.linspace(0.0, 1.0, 9)[None, :, None]
        pts = (a[:, None, :] + t * (b - a)[:, None, :]).reshape(-1, 2)
        inn = shapely.contains_xy(inside, pts[:, 0], pts[:, 1])
        if callable(avoid):
            inn &= ~avoid(pts)
        elif avoid is not None and not avoid.is_empty:
            inn &= ~shapely.contains_xy(avoid, pts[:, 0], pts[:, 1])
        ok = inn.reshape(len(cand), 9).all(axis=1)
        link[cand[ok]] = True
    out: list[list[np.ndarray]] = []
    for i in range(n):
        if link[i]:
            out[-1].extend(order[i])
        else:
            out.append(list(order[i]))
    return [np.array(c) for c in out]

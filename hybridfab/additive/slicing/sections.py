"""Mesh sections at mid-layer heights → shapely polygons with holes."""

from __future__ import annotations

import numpy as np

from formulations.tolerances import TOL


def layer_heights(z_max_mm: float, layer_height_mm: float, first_layer_height_mm: float) -> np.ndarray:
    """(n,) float, mm: the top of every layer, the first at ``first_layer_height_mm``."""
    if z_max_mm <= 0:
        return np.zeros(0)
    tops = [first_layer_height_mm]
    n = int(np.floor((z_max_mm - first_layer_height_mm) / layer_height_mm + 0.5))
    tops += list(first_layer_height_mm + layer_height_mm * np.arange(1, n + 1))
    return np.array([t for t in tops if t <= z_max_mm + layer_height_mm / 2])


def sections(mesh, z_cut_mm: np.ndarray) -> tuple[list, list[str]]:
    """Sections of ``mesh`` at heights ``z_cut_mm`` ((n,) mm) as shapely geometries.

    Returns (regions, warnings): one (Multi)Polygon per height (possibly empty), built with
    even-odd nesting (holes), repaired when invalid, slivers below ``TOL.sliver`` dropped;
    a warning for each height whose outline does not close (open mesh).
    """
    import shapely
    import trimesh

    warnings: list[str] = []
    if len(z_cut_mm) == 0:
        return [], warnings
    lines, transforms, _ = trimesh.intersections.mesh_multiplane(
        mesh, plane_origin=[0, 0, 0], plane_normal=[0, 0, 1], heights=np.asarray(z_cut_mm, float))
    out = []
    n_open = 0
    for seg, tf in zip(lines, transforms):
        if len(seg) == 0:
            out.append(shapely.Polygon())
            continue
        seg = np.asarray(seg, float)
        if not np.allclose(tf[:2, :2], np.eye(2)):
            pts = np.c_[seg.reshape(-1, 2), np.zeros(len(seg) * 2), np.ones(len(seg) * 2)] @ tf.T
            seg = pts[:, :2].reshape(-1, 2, 2)
        geom = shapely.set_precision(shapely.multilinestrings(seg), 1e-5)
        area = shapely.build_area(geom)
        # open outlines: edges not used by any face of the arrangement
        _, cuts, dangles, _ = shapely.polygonize_full([geom])
        if not (shapely.is_empty(cuts) and shapely.is_empty(dangles)):
            n_open += 1
            area = _close_open(geom, area)
        if not area.is_valid:
            area = shapely.make_valid(area)
        area = _polygons_only(area)
        area = shapely.MultiPolygon([p for p in getattr(area, "geoms", [area])
                                     if not p.is_empty and p.area > TOL.sliver])
        out.append(area)
    if n_open:
        warnings.append(f"{n_open} of {len(z_cut_mm)} sections have open outlines (the mesh is not "
                        f"watertight); gaps were closed where they are short")
    return out, warnings


def _close_open(geom, area, max_gap_mm: float = 2.0):
    """Join the loose ends of open outlines to their nearest loose end and rebuild the area."""
    import shapely
    from scipy.spatial import cKDTree

    merged = shapely.line_merge(shapely.unary_union(geom))
    parts = list(getattr(merged, "geoms", [merged]))
    ends, bridges = [], []
    for p in parts:
        if isinstance(p, shapely.LineString) and not p.is_ring and len(p.coords) > 1:
            a, b = p.coords[0], p.coords[-1]
            if np.hypot(a[0] - b[0], a[1] - b[1]) <= max(max_gap_mm, 0.5 * p.length):
                bridges.append(shapely.LineString([b, a]))     # an open chain closing on itself
            else:
                ends += [a, b]
    if len(ends) >= 2:
        ends = np.array(ends)
        d, j = cKDTree(ends).query(ends, k=2)
        bridges += [shapely.LineString([ends[i], ends[j[i, 1]]]) for i in range(len(ends))
                    if d[i, 1] <= max_gap_mm]
    if not bridges:
        return area
    lines = shapely.unary_union([geom, *bridges])
    rebuilt = shapely.build_area(lines)
    return rebuilt if rebuilt.area >= area.area else area


def _polygons_only(g):
    import shapely

    if isinstance(g, (shapely.Polygon, shapely.MultiPolygon)):
        return g
    polys = [p for p in getattr(g, "geoms", []) if isinstance(p, (shapely.Polygon, shapely.MultiPolygon))]
    return shapely.unary_union(polys) if polys else shapely.Polygon()

"""Room for the subtractive head: the XY region its bodies cover over a part while it carves.

A neighbour printed next to a carved part must stay out of the way of the head's bodies (tool,
holder, spindle; ``[subtractive.bodies]``, :func:`hybridfab.gcode.head_collision.head_bodies`)
at every carve pose. A body point at height z can only touch a neighbour taller than z, so for
a plate whose other parts are at most ``below_z_mm`` tall only the part of the bodies below
``below_z_mm`` matters: :func:`head_keepout` is the XY projection of that part, over all the
poses, grown by a margin. A neighbour lower than the spindle's underside may stand under the
spindle. The layout adds the region to the carved part's collision region for packing.

What is exact and what is conservative:

* At each pose each body, extended along the tool axis over the plunge (``depth_mm`` below the
  tip) and the lift to the approach point (``lift_mm`` above it), is a convex prism; the XY
  projection of its part below ``below_z_mm`` is the convex hull of the prism's vertices below
  that height and of its edges' crossings of it (exact for a polygonal prism). A cylinder is
  replaced by its circumscribed ``sections``-gon.
* The spindle box turns with theta_z. Away from the pole theta_z follows from the tool axis (both
  IK branches give the same box, it is symmetric under a half turn); within ``free_c_deg`` of
  vertical theta_z is held or ramped by the path planner, so the box is replaced by the prism
  circumscribing its circumscribed cylinder there (every theta_z).
* Poses between two given ones are not interpolated: the margin covers the step between
  consecutive poses (path points are ``spacing_mm`` apart). The travel between strokes goes
  straight up to a clearance plane and across it, which only raises the bodies.
"""

from __future__ import annotations

import math

import numpy as np

#: default growth of the keep-out around the bodies' projection, mm
KEEPOUT_MARGIN_MM = 5.0
#: tool axes this close to vertical leave theta_z free (pole hold and ramps): the box may turn
FREE_C_DEG = 10.0


def _prism(body, kind: str, sections: int) -> tuple[np.ndarray, int]:
    """(k, 2) cross-section polygon (head frame xy, counter-clockwise) of a body: the box's
    rectangle (``kind`` "box") or the circumscribed ``sections``-gon of the body's radius
    (``kind`` "cylinder") or of its circumscribed circle (``kind`` "round")."""
    if kind == "box":
        sx, sy = body.half_x, body.half_y
        return np.array([(-sx, -sy), (sx, -sy), (sx, sy), (-sx, sy)]), 4
    r = body.radius if body.kind == "cylinder" else math.hypot(body.half_x, body.half_y)
    r /= math.cos(math.pi / sections)
    t = np.linspace(0, 2 * np.pi, sections, endpoint=False)
    return np.c_[r * np.cos(t), r * np.sin(t)], sections


def _clipped_points(tips, R, ring, z_lo, z_hi, below_z):
    """(n, m, 2) XY of the prism's vertices below ``below_z`` and its edges' crossings of it,
    and the (n, m) mask of which are real, for n poses."""
    k = len(ring)
    head = np.r_[np.c_[ring, np.full(k, z_lo)], np.c_[ring, np.full(k, z_hi)]]      # (2k, 3)
    w = tips[:, None, :] + np.einsum("nij,kj->nki", R, head)                        # (n, 2k, 3)
    i = np.arange(k)
    a = np.r_[i, k + i, i]
    b = np.r_[(i + 1) % k, k + (i + 1) % k, k + i]
    pa, pb = w[:, a], w[:, b]
    za, zb = pa[..., 2], pb[..., 2]
    cross = (za - below_z) * (zb - below_z) < 0
    with np.errstate(invalid="ignore", divide="ignore"):
        f = np.where(cross, (below_z - za) / (zb - za), 0.0)
    xc = pa[..., :2] + f[..., None] * (pb[..., :2] - pa[..., :2])
    pts = np.concatenate([w[..., :2], xc], axis=1)
    mask = np.concatenate([w[..., 2] < below_z, cross], axis=1)
    return pts, mask


def head_keepout(tips, axes, machine, below_z_mm: float, *, margin_mm: float = KEEPOUT_MARGIN_MM,
                 depth_mm: float = 0.0, lift_mm: float | None = None, free_c_deg: float = FREE_C_DEG,
                 sections: int = 32):
    """The XY region (a shapely geometry, possibly empty) the subtractive head's bodies cover
    below ``below_z_mm`` at the carve poses (tips (n, 3), unit tool axes (n, 3), tip -> spindle),
    grown by ``margin_mm``; see the module doc. Frame: the frame of ``tips`` (z up, the same z
    as ``below_z_mm``). ``lift_mm`` defaults to the profile's ``safe_height_mm`` (the approach
    point up the axis)."""
    import shapely

    from hybridfab.gcode.head_collision import head_bodies
    from hybridfab.kinematics import rotation

    sub = machine.subtractive
    if sub is None:
        raise ValueError(f"machine {machine.name!r} has no subtractive head")
    tips = np.atleast_2d(np.asarray(tips, float))
    axes = np.atleast_2d(np.asarray(axes, float))
    if len(tips) == 0:
        return shapely.Polygon()
    axes = axes / np.linalg.norm(axes, axis=1, keepdims=True)
    lift = sub.safe_height_mm if lift_mm is None else float(lift_mm)
    ty = np.arccos(np.clip(axes[:, 2], -1.0, 1.0))
    tz = np.arctan2(axes[:, 1], axes[:, 0])
    R = rotation(tz, ty)
    free = ty < math.radians(free_c_deg)
    hulls = []
    for body in head_bodies(sub.bodies):
        z_lo = body.z0 - (depth_mm if body.z0 == 0 else 0.0)
        z_hi = body.z1 + lift
        groups = [("cylinder", np.ones(len(tips), bool))] if body.kind == "cylinder" else \
            [("box", ~free), ("round", free)]
        for kind, sel in groups:
            if not sel.any():
                continue
            ring, _ = _prism(body, kind, sections)
            pts, mask = _clipped_points(tips[sel], R[sel], ring, z_lo, z_hi, below_z_mm)
            pose = np.broadcast_to(np.arange(len(pts))[:, None], mask.shape)[mask]
            if not len(pose):
                continue
            mp = shapely.multipoints(pts[mask], indices=np.unique(pose, return_inverse=True)[1])
            hulls.append(shapely.convex_hull(mp))
    if not hulls:
        return shapely.Polygon()
    region = shapely.union_all(np.concatenate(hulls))
    return region.buffer(margin_mm) if margin_mm > 0 else region


__all__ = ["FREE_C_DEG", "KEEPOUT_MARGIN_MM", "head_keepout"]

"""Certified lower bounds of the orient objectives over a spherical cap of up directions.

A cap is a centre ``c`` (unit vector) and an angular radius ``r``: every up direction ``u``
within angle ``r`` of ``c``. The bounds are derived from the formulas of
:meth:`OrientProblem.terms` face by face; they are not a single Lipschitz constant, because the
terms are not Lipschitz: a face enters or leaves the overhang, support and contact sums with a
step when its slope crosses the critical angle or the contact limits. What *is* bounded is the
rate of the continuous pieces:

``down_f(u) = -n_f . u``
    the angle between ``-n_f`` and ``u`` is within ``r`` of its angle ``a_f`` to ``c``, so
    ``down_f`` lies in ``[cos(min(a_f + r, pi)), cos(max(a_f - r, 0))]`` (exact range).
``z_f(u) = centroid_f . u - min_p p . u`` (height of the face above the bed)
    a maximum of the linear functions ``(centroid_f - p) . u`` over the hull points ``p``, so
    Lipschitz in ``u`` with ``L_f = max_p |centroid_f - p| <= |centroid_f - o| + R`` (``o`` the
    centre of the hull's bounding box, ``R`` the farthest hull point from it); over the cap
    ``|u - c| <= 2 sin(r / 2)``, so ``z_f`` is within ``L_f * 2 sin(r/2)`` of ``z_f(c)``.
``height(u) = max_p p . u - min_p p . u``
    Lipschitz with ``2 R`` by the same argument.

A face's step indicators are then *surely on / surely off / undecided* over the cap, and each
sum is bounded by its surely-counted terms at their least values (a lower bound) or by every
possibly-counted term at its largest value (the contact area's upper bound, which the robust
objective's contact penalty decreases with). Every bound is exact in the limit ``r -> 0`` at a
direction where no face sits exactly on a threshold.
"""

from __future__ import annotations

import numpy as np

from formulations.orient.problem import OrientProblem, unit

#: the objectives that have a derived bound (see :func:`objective_lower_bound`)
BOUNDED_OBJECTIVES = ("thesis", "support", "contact", "height")


def cap_geometry(problem: OrientProblem) -> dict:
    """Per-problem constants of the bounds (computed once per solve)."""
    hp = problem.hull_points
    o = 0.5 * (hp.min(axis=0) + hp.max(axis=0))
    R = float(np.max(np.linalg.norm(hp - o, axis=1)))
    L = np.linalg.norm(problem.centroids - o, axis=1) + R
    return {"R": R, "L": L}


def term_bounds(problem: OrientProblem, centres, radii, geo: dict | None = None) -> dict[str, np.ndarray]:
    """Lower bounds (``*_lb``) and upper bounds (``*_ub``) of every term over each cap.

    centres : (k, 3) unit vectors; radii : (k,) radians in [0, pi]. Each value is (k,).
    """
    geo = geo or cap_geometry(problem)
    C = unit(np.atleast_2d(np.asarray(centres, float)))
    r = np.asarray(radii, float).reshape(-1)
    rho = 2.0 * np.sin(np.minimum(r, np.pi) / 2.0)                       # chord >= |u - c|
    c_crit = np.cos(np.deg2rad(problem.critical_angle_deg))
    c_marg = np.cos(np.deg2rad(problem.critical_angle_deg + problem.margin_deg))
    c_bed = np.cos(np.deg2rad(problem.contact_angle_deg))
    gap = problem.contact_gap_mm
    a = problem.areas[:, None]
    down_c = -(problem.normals @ C.T)                                    # (f, k)
    ang = np.arccos(np.clip(down_c, -1.0, 1.0))
    d_lo = np.cos(np.minimum(ang + r, np.pi))
    d_hi = np.cos(np.maximum(ang - r, 0.0))
    hz = problem.hull_points @ C.T                                       # (h, k)
    zmin = hz.min(axis=0)
    z_c = problem.centroids @ C.T - zmin
    slack = geo["L"][:, None] * rho
    z_lo = np.maximum(z_c - slack, 0.0)
    z_hi = z_c + slack
    surely_bed = (d_lo >= c_bed) & (z_hi <= gap)
    maybe_bed = (d_hi >= c_bed) & (z_lo <= gap)
    surely_off_bed = ~maybe_bed
    surely_over = d_lo > c_crit
    maybe_over = d_hi > c_crit
    d_pos = np.maximum(d_lo, 0.0)
    if problem.margin_deg > 0:
        ramp_lo = np.clip((d_lo - c_marg) / (c_crit - c_marg), 0.0, 1.0)
        ramp_hi = np.clip((d_hi - c_marg) / (c_crit - c_marg), 0.0, 1.0)
    else:
        ramp_lo, ramp_hi = surely_over.astype(float), maybe_over.astype(float)
    height_c = hz.max(axis=0) - zmin
    h_slack = 2.0 * geo["R"] * rho
    return {
        "overhang_mm2_lb": np.sum(a * surely_over, axis=0),
        "overhang_mm2_ub": np.sum(a * maybe_over, axis=0),
        "support_mm3_lb": np.sum(a * d_pos * z_lo * (surely_over & surely_off_bed), axis=0),
        "robust_support_mm3_lb": np.sum(a * d_pos * z_lo * ramp_lo * surely_off_bed, axis=0),
        "robust_support_mm3_ub": np.sum(a * np.maximum(d_hi, 0.0) * z_hi * ramp_hi * ~surely_bed, axis=0),
        "contact_mm2_lb": np.sum(a * d_pos * surely_bed, axis=0),
        "contact_mm2_ub": np.sum(a * np.maximum(d_hi, 0.0) * maybe_bed, axis=0),
        "height_mm_lb": np.maximum(height_c - h_slack, 0.0),
        "height_mm_ub": height_c + h_slack,
    }


def objective_lower_bound(problem: OrientProblem, centres, radii, geo: dict | None = None) -> np.ndarray:
    """A lower bound of ``problem``'s objective over each cap (k,); built-in objectives only."""
    name = problem.objective_name
    if callable(name):
        raise TypeError("a custom (callable) orient objective has no derived bound")
    t = term_bounds(problem, centres, radii, geo)
    if name == "thesis":
        return t["overhang_mm2_lb"]
    if name == "support":
        return t["support_mm3_lb"]
    if name == "contact":
        return -t["contact_mm2_ub"]
    if name == "height":
        return t["height_mm_lb"]
    # "robust" lands support columns on the part and pays a footing penalty, and "support_area"
    # slices the part: neither is a face-by-face sum of the terms bounded here, so no bound is
    # derived for them (the solver refuses them before any work)
    raise TypeError(f"no bound is derived for the orient objective {name!r}")

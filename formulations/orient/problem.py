"""The orient stage: choose the up direction of a part (thesis §3.2; yaw is the footprint's).

Decision: ``up : (3,) float`` -- the direction, in the mesh's own frame, that becomes the bed's
+Z (any non-zero vector; it is normalised). The rotation is the shortest one taking ``up`` to
+Z (:func:`rotation_to_up`); the part then rests on the bed at its lowest point.

Terms (all computed for a batch of directions by :meth:`OrientProblem.terms`):

``overhang_mm2``
    the thesis' literal objective: area of faces whose slope from the horizontal is below the
    critical angle (normal within ``critical_angle_deg`` of straight down), every face counted,
    even one lying on the bed. Exploitable: a search tilts faces just past the limit and
    balances the part on an edge or a vertex, with no bed contact.
``support_mm3``
    estimated support volume: projected area times height above the bed of every overhanging
    face not on the bed (supports landing on the part itself are over-counted).
``robust_support_mm3``
    the same with an angle safety margin: faces up to ``critical + margin`` are weighted by a
    ramp that reaches 1 at the critical angle, so that "just inside the limit" is not free.
``landed_support_mm3``
    support volume with the columns ending where they land: on the part below or on the bed
    (:func:`formulations.orient.support.landed_support`), faces weighted by the robust ramp.
``overhang_proj_mm2``
    projected area of those faces that need a column (longer than ``contact_gap_mm``): the area
    a slicer covers with dense interface layers.
``contact_mm2``
    projected area of the down-facing faces within ``contact_gap_mm`` of the bed (about a first
    layer) and within ``contact_angle_deg`` of flat: what the first layer sticks to.
``footing_mm2``
    ``contact_mm2`` plus the projected area of the support columns that reach the bed: what
    the part stands on, directly or through its support (a part without flat faces rests on
    a few points of the bed and on its support).
``height_mm``
    height of the part above the bed (print time grows with it).

Objectives: ``"robust"`` (default) = landed support + ``INTERFACE_MM`` x projected overhang
area + ``LANDING_MM`` x area where columns land on the part + a large penalty when the
footing is below ``min_contact_mm2`` + a small height term;
``"support_area"`` = the same with the support volume and overhang area of the sliced part
(:func:`formulations.orient.support.sliced_support`: voxel layers, overhang = layer minus the
layer below grown by ``dz / tan(critical angle)``, support propagated down to the part or the
bed), about ten times slower: solvers screen with ``"robust"`` (:meth:`OrientProblem.screen_many`)
and rank their final candidates with it; ``"thesis"`` = ``overhang_mm2``; ``"support"`` =
``support_mm3``; ``"contact"`` = ``-contact_mm2``; ``"height"`` = ``height_mm``; or any callable
``cost(problem, up) -> float``.

An earlier robust objective charged every column down to the bed and asked for
``min_contact_mm2`` of flat contact: on scanned, organic parts (no flat face) that forced poses
standing on a small patch with tall support, where a slicer prints the part lying on its support
for far less material. A later one charged 60 mm of column per mm^2 of landing, fitted to a
G-code measure that counted every de-retraction inside the support as support filament (most
likely: support landing on the part is split into many small islands, each with its
retraction): with the filament PrusaSlicer really extrudes, it put a scanned Chinese lion on
its side with 1.27x Tweaker-3's support.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np

from formulations.base import frozen_array
from formulations.errors import InvalidProblem
from formulations.orient.support import (
    CELL_SPACINGS,
    contact_area,
    landed_support,
    merge_samples,
    sliced_support,
    surface_samples,
    unique_rows_inverse,
)

OBJECTIVES = ("robust", "support_area", "thesis", "support", "contact", "height")
#: objectives too slow to score every candidate: solvers screen with "robust" first
EXPENSIVE_OBJECTIVES = ("support_area",)

#: PrusaSlicer 2.5's defaults (0.4 mm nozzle) the support costs below are derived from: dense
#: interface layers (``support_material_interface_layers``, ``..._interface_spacing`` = 0) between
#: the support and the part, the base being lines ``support_material_spacing`` apart, of the
#: default extrusion width (1.125 x the nozzle), at the job's 0.2 mm layers
SLICER_INTERFACE_LAYERS = 3
SLICER_LAYER_MM = 0.2
SLICER_SUPPORT_SPACING_MM = 2.5
SLICER_LINE_MM = 0.45
#: one mm^2 of projected overhang costs like a column this tall: the interface layers hold
#: ``spacing / line`` times the filament of base column of their height, which they replace:
#: 3 x 0.2 x (2.5 / 0.45 - 1) = 2.7 mm. Measured with PrusaSlicer 2.5 over a sphere of directions
#: of a scanned bunny: its interface filament is 2.0 mm^3 per mm^2 of estimated overhang, its base
#: 0.72 mm^3 per mm^3 of estimated column: 2.8 mm of column.
INTERFACE_MM = SLICER_INTERFACE_LAYERS * SLICER_LAYER_MM * (SLICER_SUPPORT_SPACING_MM / SLICER_LINE_MM - 1)
#: one mm^2 where a column lands on the part costs like a column this tall: where its support
#: stands on the part PrusaSlicer prints as many dense interface layers again
#: (``support_material_bottom_interface_layers`` = -1, "as many as on top"), so the same cost as
#: :data:`INTERFACE_MM` (a 30 x 30 mm cap over a plate: 1.23 mm^3 of bottom interface per mm^2
#: against 1.36 on top). Otherwise support landing on the part is cheaper than support down to the
#: bed: its column is shorter.
LANDING_MM = INTERFACE_MM
#: the surface samples of the landed estimate are about size / this apart, or further apart
#: so that there are about SAMPLE_TARGET of them (the estimate's cost grows with their number)
SAMPLES_PER_SIZE = 64
SAMPLE_TARGET = 3000
#: the voxels of the sliced estimate are about size / this wide, at least MIN_PIXEL_MM
PIXELS_PER_SIZE = 96
MIN_PIXEL_MM = 0.4
#: weight of the height term in the robust objective, times total area (mm^2 * mm = mm^3)
HEIGHT_WEIGHT = 2e-3
#: automatic contact requirement: this many mm^2, at most half the best face-down contact
DEFAULT_MIN_CONTACT_MM2 = 50.0


def unit(v) -> np.ndarray:
    v = np.asarray(v, dtype=float)
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.where(n > 0, n, 1.0)


def rotation_to_up(up) -> np.ndarray:
    """(3, 3) rotation R with R @ unit(up) = +Z, the shortest such (no added yaw)."""
    u = unit(np.asarray(up, dtype=float).reshape(3))
    z = np.array([0.0, 0.0, 1.0])
    c = float(np.dot(u, z))
    if c > 1 - 1e-12:
        return np.eye(3)
    if c < -1 + 1e-12:  # upside down: half a turn about X
        return np.diag([1.0, -1.0, -1.0])
    axis = np.cross(u, z)
    s = np.linalg.norm(axis)
    k = axis / s
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + s * kx + (1 - c) * (kx @ kx)


def fibonacci_sphere(n: int) -> np.ndarray:
    """(n, 3) nearly uniform unit vectors (golden-angle spiral), starting at +Z."""
    i = np.arange(n) + 0.5
    z = 1 - 2 * i / n
    r = np.sqrt(np.clip(1 - z * z, 0, None))
    phi = np.pi * (3 - np.sqrt(5)) * i
    return np.c_[r * np.cos(phi), r * np.sin(phi), z]


def cluster_normals(normals, areas, bin_deg: float = 2.0):
    """Area-weighted clusters of face normals: (k, 3) mean directions and (k,) areas, largest first.

    Normals are binned on a grid of about ``bin_deg``; faces of one flat region fall in one bin
    whatever pose the file came in (within the bin size).
    """
    n = unit(np.asarray(normals, float))
    a = np.asarray(areas, float)
    q = np.round(n / np.deg2rad(bin_deg)).astype(np.int64)
    inv = unique_rows_inverse(q)
    k = int(inv.max()) + 1 if len(inv) else 0
    sums = np.stack([np.bincount(inv, weights=n[:, d] * a, minlength=k) for d in range(3)], 1)
    tot = np.bincount(inv, weights=a, minlength=k)
    order = np.argsort(-tot, kind="stable")
    return unit(sums[order]), tot[order]


@dataclass(frozen=True)
class OrientProblem:
    """Choose the up direction of one part.

    vertices : (v, 3) float, mm;  faces : (f, 3) int
    objective : one of OBJECTIVES or a callable ``cost(problem, up) -> float``
    critical_angle_deg : overhangs flatter than this (from the horizontal) need support
    margin_deg : robust objective's safety margin on the critical angle
    min_contact_mm2 : robust objective's least bed contact; None = min(50, half the best
        contact of the face-normal candidates), so that a part without a flat face is not
        asked for the impossible
    """

    stage: ClassVar[str] = "orient"

    vertices: np.ndarray
    faces: np.ndarray
    objective_name: str | Callable = "robust"
    critical_angle_deg: float = 45.0
    margin_deg: float = 10.0
    min_contact_mm2: float | None = None
    contact_angle_deg: float = 30.0
    contact_gap_mm: float = 0.3
    name: str = ""
    # derived, filled in __post_init__
    normals: np.ndarray = field(init=False, repr=False, compare=False)
    areas: np.ndarray = field(init=False, repr=False, compare=False)
    centroids: np.ndarray = field(init=False, repr=False, compare=False)
    hull_points: np.ndarray = field(init=False, repr=False, compare=False)
    candidates: np.ndarray = field(init=False, repr=False, compare=False)
    contact_required_mm2: float = field(init=False, compare=False)
    samples: tuple = field(init=False, repr=False, compare=False)   # (points, normals, areas)
    _transposed: tuple = field(init=False, repr=False, compare=False)  # (normals.T,)
    sample_cell_mm: float = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        v = frozen_array(self.vertices, float, 2, "vertices")
        f = frozen_array(self.faces, np.int64, 2, "faces")
        if v.shape[1] != 3 or f.shape[1] != 3:
            raise InvalidProblem(f"vertices must be (v, 3) and faces (f, 3), got {v.shape}, {f.shape}")
        if len(f) == 0:
            raise InvalidProblem("the mesh has no faces")
        if f.min() < 0 or f.max() >= len(v):
            raise InvalidProblem("faces reference vertices that do not exist")
        if not callable(self.objective_name) and self.objective_name not in OBJECTIVES:
            raise InvalidProblem(f"unknown orient objective {self.objective_name!r}; "
                                 f"known: {list(OBJECTIVES)} or a callable")
        if not (0 < self.critical_angle_deg < 90):
            raise InvalidProblem(f"critical angle must be in (0, 90) degrees, got {self.critical_angle_deg}")
        if not (0 <= self.margin_deg and self.critical_angle_deg + self.margin_deg <= 90):
            raise InvalidProblem(f"margin {self.margin_deg} deg is outside [0, 90 - critical angle]")
        tri = v[f]
        cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        dbl = np.linalg.norm(cross, axis=1)
        keep = dbl > 1e-12
        if not np.any(keep):
            raise InvalidProblem("every face of the mesh has zero area")
        normals = cross[keep] / dbl[keep, None]
        areas = dbl[keep] / 2
        cents = tri[keep].mean(axis=1)
        hull = _hull_points(v)
        for name, arr in (("normals", normals), ("areas", areas), ("centroids", cents),
                          ("hull_points", hull)):
            arr = np.ascontiguousarray(arr)
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)
        object.__setattr__(self, "vertices", v)
        object.__setattr__(self, "faces", f)
        spacing = max(self.size_mm / SAMPLES_PER_SIZE, np.sqrt(areas.sum() / SAMPLE_TARGET), 1e-6)
        smp = merge_samples(*surface_samples(tri[keep], normals, areas, spacing), spacing)
        for arr in smp:
            arr.setflags(write=False)
        object.__setattr__(self, "samples", smp)
        object.__setattr__(self, "_transposed", (np.ascontiguousarray(normals.T),))
        object.__setattr__(self, "sample_cell_mm", CELL_SPACINGS * spacing)
        cands = self.candidate_directions()
        cands.setflags(write=False)
        object.__setattr__(self, "candidates", cands)
        object.__setattr__(self, "contact_required_mm2", 0.0)
        req = self.min_contact_mm2
        if req is None:
            best = float(self.terms(cands, landed=False)["contact_mm2"].max())
            req = min(DEFAULT_MIN_CONTACT_MM2, 0.5 * best)
        object.__setattr__(self, "contact_required_mm2", float(req))

    # -- data ---------------------------------------------------------------------------------
    @property
    def total_area_mm2(self) -> float:
        return float(self.areas.sum())

    @property
    def size_mm(self) -> float:
        return float(np.linalg.norm(np.ptp(self.hull_points, axis=0)))

    def candidate_directions(self, n_clusters: int = 24) -> np.ndarray:
        """Up directions that put a large flat region of the mesh (or of its hull) on the bed
        (computed once for the default ``n_clusters``: see :attr:`candidates`)."""
        if n_clusters == 24 and getattr(self, "candidates", None) is not None:
            return self.candidates
        dirs, _ = cluster_normals(self.normals, self.areas)
        out = [-dirs[:n_clusters]]
        hp = self.hull_points
        if len(hp) >= 4:
            try:
                from scipy.spatial import ConvexHull

                h = ConvexHull(hp)
                hn = h.equations[:, :3]
                tri = hp[h.simplices]
                ha = np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1) / 2
                hd, _ = cluster_normals(hn, ha)
                out.append(-hd[:n_clusters])
            except Exception:  # a flat or degenerate hull: the mesh clusters are enough
                pass
        return np.vstack(out)

    # -- evaluation -----------------------------------------------------------------------------
    def terms(self, ups, landed: bool = True, full: bool = True) -> dict[str, np.ndarray]:
        """Every term for a batch of up directions ``ups : (k, 3)``; each value is (k,).
        ``landed=False`` skips the landed estimate (its three terms stay 0); ``full=False``
        skips the terms the robust objective does not use (overhang, support, robust support)."""
        U = unit(np.atleast_2d(np.asarray(ups, dtype=float)))
        c_crit = np.cos(np.deg2rad(self.critical_angle_deg))
        c_marg = np.cos(np.deg2rad(self.critical_angle_deg + self.margin_deg))
        c_bed = np.cos(np.deg2rad(self.contact_angle_deg))
        # only faces facing down steeply enough matter to any term: work on that subset
        c_any = min(c_crit, c_marg, c_bed)
        out = {k: np.zeros(len(U)) for k in ("overhang_mm2", "support_mm3", "robust_support_mm3",
                                             "landed_support_mm3", "overhang_proj_mm2",
                                             "on_part_mm2", "contact_mm2", "footing_mm2", "height_mm")}
        pts, nrm, wts = self.samples
        for c0 in range(0, len(U), 32):       # products for a chunk of directions at once
            Uc = U[c0:c0 + 32]
            ks = np.arange(c0, c0 + len(Uc))
            Hz = Uc @ self.hull_points.T
            zmins = Hz.min(axis=1)
            out["height_mm"][ks] = Hz.max(axis=1) - zmins
            Down = -(Uc @ self._transposed[0]) if full else None
            for j, u in enumerate(Uc):
                k = c0 + j
                zmin = zmins[j]
                # contact: faces within contact_angle of flat and contact_gap of the bed
                out["contact_mm2"][k] = contact_area(self.normals, self.centroids, self.areas, u,
                                                     zmin, c_bed, self.contact_gap_mm)
                if full:
                    down = Down[j]
                    idx = np.flatnonzero(down >= c_any)
                    dc = down[idx]
                    a = self.areas[idx]
                    zc = self.centroids[idx] @ u - zmin                # face height above the bed
                    on_bed = (dc >= c_bed) & (zc <= self.contact_gap_mm)
                    over = dc > c_crit
                    proj = a * dc * zc                                  # support column volume
                    if self.margin_deg > 0:
                        ramp = np.clip((dc - c_marg) / (c_crit - c_marg), 0.0, 1.0)
                    else:
                        ramp = over.astype(float)
                    out["overhang_mm2"][k] = np.sum(a[over])
                    out["support_mm3"][k] = np.sum(proj[over & ~on_bed])
                    out["robust_support_mm3"][k] = np.sum((proj * ramp)[~on_bed])
                if not landed:
                    continue
                vol, area, bed, on_part = landed_support(pts, nrm, wts, u, zmin, self.sample_cell_mm,
                                                         c_crit, c_marg, self.contact_gap_mm)
                out["landed_support_mm3"][k] = vol
                out["overhang_proj_mm2"][k] = area
                out["on_part_mm2"][k] = on_part
                out["footing_mm2"][k] = out["contact_mm2"][k] + bed
        return out

    def sliced_terms(self, up) -> dict[str, float]:
        """The sliced estimate for one up direction: ``sliced_support_mm3`` and
        ``sliced_overhang_mm2`` (see :func:`formulations.orient.support.sliced_support`)."""
        R = rotation_to_up(up)
        tri = self.vertices[self.faces] @ R.T
        tri[..., 2] -= tri[..., 2].min()
        pixel = max(MIN_PIXEL_MM, self.size_mm / PIXELS_PER_SIZE)
        vol, area, on_part = sliced_support(tri, pixel, self.critical_angle_deg)
        return {"sliced_support_mm3": vol, "sliced_overhang_mm2": area, "sliced_on_part_mm2": on_part}

    def evaluate_many(self, ups) -> np.ndarray:
        """Objective for a batch of up directions (k, 3) -> (k,)."""
        ups = np.atleast_2d(np.asarray(ups, dtype=float))
        if callable(self.objective_name):
            return np.array([float(self.objective_name(self, u)) for u in ups])
        name = self.objective_name
        if name in ("robust", "support_area"):
            t = self.terms(ups, full=False)
        else:
            t = self.terms(ups, landed=False)
        if name == "thesis":
            return t["overhang_mm2"]
        if name == "support":
            return t["support_mm3"]
        if name == "contact":
            return -t["contact_mm2"]
        if name == "height":
            return t["height_mm"]
        if name == "support_area":
            sliced = [self.sliced_terms(u) for u in ups]
            support = np.array([d["sliced_support_mm3"] + INTERFACE_MM * d["sliced_overhang_mm2"]
                                + LANDING_MM * d["sliced_on_part_mm2"] for d in sliced])
            return self._with_footing(t, support)
        return self._with_footing(t, self._landed_cost(t))

    @staticmethod
    def _landed_cost(t: dict) -> np.ndarray:
        """Landed support volume + the dense interface layers under the overhang + the cost of
        the columns that land on the part, as mm^3 of column."""
        return (t["landed_support_mm3"] + INTERFACE_MM * t["overhang_proj_mm2"]
                + LANDING_MM * t["on_part_mm2"])

    def _with_footing(self, t: dict, support: np.ndarray) -> np.ndarray:
        """support + a large penalty for a footing below the requirement + the height term."""
        req = self.contact_required_mm2
        deficit = np.clip(req - t["footing_mm2"], 0, None) / req if req > 0 else 0.0
        big = self.total_area_mm2 * self.size_mm  # more than any support volume of this part
        return support + big * deficit + HEIGHT_WEIGHT * self.total_area_mm2 * t["height_mm"]

    @property
    def expensive(self) -> bool:
        """Whether the objective is too slow to score every candidate (screen first)."""
        return not callable(self.objective_name) and self.objective_name in EXPENSIVE_OBJECTIVES

    def screen_many(self, ups) -> np.ndarray:
        """The objective, or for an expensive one the ``"robust"`` objective it refines: what a
        solver scores its many candidates with before ranking the last few with
        :meth:`evaluate_many`."""
        if not self.expensive:
            return self.evaluate_many(ups)
        return self._robust_many(ups)

    def _robust_many(self, ups) -> np.ndarray:
        t = self.terms(ups, full=False)
        return self._with_footing(t, self._landed_cost(t))

    @property
    def cost(self):
        """The objective: a name of OBJECTIVES or a callable (the field ``objective_name``)."""
        return self.objective_name

    def cost_kind(self) -> str:
        """The objective's name, or ``"callable"`` for a custom ``cost(problem, up)``."""
        return "callable" if callable(self.objective_name) else str(self.objective_name)

    def objective(self, up) -> float:
        return float(self.evaluate_many(np.asarray(up, dtype=float).reshape(1, 3))[0])

    def violations(self, up) -> list[str]:
        try:
            u = np.asarray(up, dtype=float)
        except (TypeError, ValueError):
            return ["the up direction is not numeric"]
        if u.shape != (3,):
            return [f"the up direction must have 3 components, got shape {u.shape}"]
        if not np.all(np.isfinite(u)):
            return ["the up direction has a NaN or infinite component"]
        if np.linalg.norm(u) < 1e-12:
            return ["the up direction is the zero vector"]
        return []


def _hull_points(v: np.ndarray) -> np.ndarray:
    """Vertices of the convex hull (all vertices when Qhull refuses a flat input)."""
    try:
        from scipy.spatial import ConvexHull

        keys = np.floor(v / 1e-6).astype(np.int64)
        _, idx = np.unique(keys, axis=0, return_index=True)
        pts = v[np.sort(idx)]
        if len(pts) < 4:
            return pts
        return pts[ConvexHull(pts).vertices]
    except Exception:  # flat (2-D) meshes: heights over all vertices are still exact
        return v

"""The flattening stage: map a triangulated surface patch to the plane (thesis §4.2, eq. 4-12..4-15).

Decision: 2D coordinates ``uv : (n, 2) float, mm`` for every vertex, in the input vertex order.
Objective: the thesis' edge-based (EBF) energy

    C = Σ_e w_e (L_e − l_e)²                                                     (eq. 4-12)

with L_e the 3D and l_e the 2D length of edge e, weights ``uniform`` (w = 1), ``inv_length``
(w = 1/L) or ``inv_length2`` (w = 1/L², the relative error), or any ``cost(problem, uv)``.
Constraints (:meth:`FlattenProblem.violations`): every triangle keeps a positive signed area
(no flip, no collapse; the edge energy alone does not prevent folding), every edge a positive
length (eq. 4-15), and the corner angles around every interior vertex sum to 2π (eq. 4-13).
In 2D coordinates the angle sum of a flip-free fan is exactly 2π·k; k > 1 (a fan that wraps
twice) is reported as a violation, any other deviation can only come with a flip. The angle
sums themselves are reported by :func:`formulations.flatten.metrics.distortion`.

Input must be a topological disk, optionally with holes: one connected, manifold, consistently
oriented patch with at least one boundary loop and genus 0. The longest boundary loop is the
outer boundary, the others are holes (every solver supports holes; ``arap``'s harmonic start
needs a single loop and falls back to LSCM otherwise). A closed surface raises
:class:`~formulations.errors.InvalidProblem` ("closed surface: cut it first"): no automatic cut.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from formulations.base import frozen_array
from formulations.errors import InvalidProblem
from formulations.flatten import topology as topo
from formulations.tolerances import TOL

CostFn = Callable[["FlattenProblem", np.ndarray], float]

WEIGHTS = ("uniform", "inv_length", "inv_length2")



def _edge_weights(kind: str, lengths: np.ndarray) -> np.ndarray:
    if kind == "uniform":
        return np.ones_like(lengths)
    if kind == "inv_length":
        return 1.0 / lengths
    if kind == "inv_length2":
        return 1.0 / lengths**2
    raise InvalidProblem(f"unknown edge weights {kind!r}; known: {list(WEIGHTS)}")


@dataclass(frozen=True)
class FlattenProblem:
    """Flatten a surface patch (thesis §4.2).

    vertices : (n, 3) float, mm
    faces : (m, 3) int -- counter-clockwise seen from outside; a topological disk (holes allowed)
    weights : str -- EBF edge weights: ``uniform``, ``inv_length`` or ``inv_length2``
    cost : callable(problem, uv) -> float, or None for the EBF energy
    name : str

    Derived (read-only): ``edges (E, 2)``, ``lengths_3d (E,)``, ``edge_weights (E,)``,
    ``areas_3d (m,)``, ``angles_3d (m, 3)``, ``boundary (tuple of loops, outer first)``,
    ``is_boundary (n,) bool``, ``interior (k,) int``.
    """

    stage: ClassVar[str] = "flatten"

    vertices: np.ndarray
    faces: np.ndarray
    weights: str = "uniform"
    cost: CostFn | None = None
    name: str = ""

    def __post_init__(self):
        v = frozen_array(self.vertices, float, 2, "vertices")
        if v.shape[1] != 3 or len(v) < 3:
            raise InvalidProblem(f"vertices must be (n >= 3, 3) in mm, got shape {v.shape}")
        f_raw = np.asarray(self.faces)
        if f_raw.ndim != 2 or f_raw.shape[1] != 3 or len(f_raw) == 0:
            raise InvalidProblem(f"faces must be (m >= 1, 3) vertex indices, got shape {f_raw.shape}")
        if f_raw.dtype.kind not in "iu" and not np.all(f_raw == np.round(f_raw)):
            raise InvalidProblem("faces must hold integer vertex indices")
        f = frozen_array(f_raw, np.int64, 2, "faces")
        if f.min() < 0 or f.max() >= len(v):
            raise InvalidProblem(f"faces refer to vertex {int(f.max()) if f.max() >= len(v) else int(f.min())}"
                                 f", outside 0..{len(v) - 1}")
        if callable(self.weights) or self.weights not in WEIGHTS:
            raise InvalidProblem(f"unknown edge weights {self.weights!r}; known: {list(WEIGHTS)}")
        if self.cost is not None and not callable(self.cost):
            raise InvalidProblem("cost must be a callable cost(problem, uv) -> float, or None")
        object.__setattr__(self, "vertices", v)
        object.__setattr__(self, "faces", f)
        self._check_topology(v, f)

    def _check_topology(self, v: np.ndarray, f: np.ndarray) -> None:
        n = len(v)
        unused = np.setdiff1d(np.arange(n), f.ravel())
        if len(unused):
            raise InvalidProblem(f"{len(unused)} vertices are used by no face (first: {int(unused[0])}); "
                                 "remove unreferenced vertices first")
        areas = topo.triangle_areas_3d(v, f)
        bad = np.nonzero(areas <= TOL.degenerate_rtol * max(float(areas.mean()), 1e-300))[0]
        if len(bad):
            raise InvalidProblem(f"{len(bad)} degenerate (zero-area) triangles (first: face {int(bad[0])} "
                                 f"{f[bad[0]].tolist()}); remove or repair them before flattening")
        edges, count, fwd = topo.edge_face_counts(f)
        nonmanifold = np.nonzero(count > 2)[0]
        if len(nonmanifold):
            e = edges[nonmanifold[0]].tolist()
            raise InvalidProblem(f"non-manifold edge {e} shared by {int(count[nonmanifold[0]])} faces; "
                                 "the patch must be a manifold surface")
        flipped = np.nonzero((count == 2) & (fwd != 1))[0]
        if len(flipped):
            e = edges[flipped[0]].tolist()
            raise InvalidProblem(f"faces are not consistently oriented (edge {e}); fix the winding "
                                 "first (e.g. trimesh mesh.fix_normals())")
        half = topo.boundary_edges_directed(f)
        out_deg = np.bincount(half[:, 0], minlength=n) if len(half) else np.zeros(n, int)
        if np.any(out_deg > 1):
            raise InvalidProblem(f"vertex {int(np.argmax(out_deg > 1))} is non-manifold (two boundary "
                                 "fans meet there); split it before flattening")
        n_comp = topo.connected_components(f, n)
        if n_comp > 1:
            raise InvalidProblem(f"the patch has {n_comp} separate pieces; flatten each one separately")
        loops = topo.boundary_loops(f)
        if not loops:
            raise InvalidProblem("closed surface: cut it first (flattening needs a patch with a "
                                 "boundary, i.e. a topological disk)")
        chi = n - len(edges) + len(f)
        genus2 = 2 - len(loops) - chi
        if genus2 != 0:
            raise InvalidProblem(f"not a topological disk: genus {genus2 / 2:g} with {len(loops)} "
                                 "boundary loop(s); cut the surface into a disk first")
        lengths = np.linalg.norm(v[edges[:, 1]] - v[edges[:, 0]], axis=1)
        is_b = np.zeros(n, dtype=bool)
        for loop in loops:
            is_b[loop] = True
        derived = {
            "edges": edges,
            "lengths_3d": lengths,
            "edge_weights": _edge_weights(self.weights, lengths),
            "areas_3d": areas,
            "angles_3d": topo.corner_angles(v, f),
            "is_boundary": is_b,
            "interior": np.nonzero(~is_b)[0],
        }
        for key, arr in derived.items():
            arr = np.array(arr)
            arr.setflags(write=False)
            object.__setattr__(self, key, arr)
        frozen_loops = []
        for loop in loops:
            loop = np.array(loop)
            loop.setflags(write=False)
            frozen_loops.append(loop)
        object.__setattr__(self, "boundary", tuple(frozen_loops))

    # -- data -------------------------------------------------------------------------------
    @property
    def n(self) -> int:
        return int(len(self.vertices))

    @property
    def n_faces(self) -> int:
        return int(len(self.faces))

    @property
    def n_holes(self) -> int:
        return len(self.boundary) - 1

    @property
    def total_area_3d(self) -> float:
        return float(self.areas_3d.sum())

    def lengths_2d(self, uv: np.ndarray) -> np.ndarray:
        """2D edge lengths, (E,) float, mm."""
        uv = np.asarray(uv, dtype=float)
        return np.linalg.norm(uv[self.edges[:, 1]] - uv[self.edges[:, 0]], axis=1)

    def ebf_energy(self, uv: np.ndarray) -> float:
        """C = Σ w_e (L_e − l_e)² (eq. 4-12), mm² (times the weights' unit)."""
        r = self.lengths_3d - self.lengths_2d(uv)
        return float(np.sum(self.edge_weights * r * r))

    # -- the contract ------------------------------------------------------------------------
    def cost_kind(self) -> str:
        """``"ebf"`` (the weighted edge-length energy, eq. 4-12) or ``"callable"`` for a custom cost."""
        return "ebf" if self.cost is None else "callable"

    def objective(self, uv: np.ndarray) -> float:
        uv = np.asarray(uv, dtype=float)
        if self.cost is not None:
            return float(self.cost(self, uv))
        return self.ebf_energy(uv)

    def violations(self, uv: np.ndarray) -> list[str]:
        uv = np.asarray(uv, dtype=float)
        if uv.shape != (self.n, 2):
            return [f"uv must have shape ({self.n}, 2), got {uv.shape}"]
        if not np.all(np.isfinite(uv)):
            return ["uv has NaN or infinite coordinates"]
        out = []
        a = topo.signed_areas_2d(uv, self.faces)
        if a.sum() < 0:  # a mirrored map is as good as the map (the metrics mirror it too)
            a = -a
        bad = np.nonzero(a <= TOL.collapse_rtol * self.areas_3d)[0]
        if len(bad):
            out.append(f"{len(bad)} flipped or zero-area triangles (first: face {int(bad[0])})")
        lengths = self.lengths_2d(uv)
        short = np.nonzero(lengths <= TOL.collapse_rtol * self.lengths_3d)[0]
        if len(short):
            out.append(f"{len(short)} edges of zero length (eq. 4-15; first: {self.edges[short[0]].tolist()})")
        if not len(bad) and len(self.interior):
            sums = topo.angle_sums(uv, self.faces, self.n)[self.interior]
            off = np.nonzero(np.abs(sums - 2 * np.pi) > TOL.angle_sum_rad)[0]
            if len(off):
                out.append(f"{len(off)} interior vertices whose angles do not sum to 2π (eq. 4-13; the fan "
                           f"wraps more than once; first: vertex {int(self.interior[off[0]])})")
        return out

    def flips(self, uv: np.ndarray) -> int:
        """Number of flipped or collapsed triangles (after mirroring a negatively oriented map)."""
        a = topo.signed_areas_2d(np.asarray(uv, dtype=float), self.faces)
        if a.sum() < 0:
            a = -a
        return int(np.sum(a <= TOL.collapse_rtol * self.areas_3d))

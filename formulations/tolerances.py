"""Every geometric tolerance in one place (like trimesh's ``ToleranceMesh``)."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Tolerances:
    merge: float = 1e-6          # mm: points closer than this are one point (before any hull)
    zero: float = 1e-12          # a length/area below this is zero
    area: float = 1e-9           # mm^2: faces below this are degenerate
    sliver: float = 1e-4         # mm^2: slice polygons below this are dropped
    angle_rad: float = 1e-9
    collision: float = 1e-6      # mm: overlaps smaller than this do not count as collisions
    on_surface: float = 1e-6     # mm: a mapped point this close to the surface lies on it


TOL = Tolerances()

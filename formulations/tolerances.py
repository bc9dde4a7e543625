"""Every tolerance in one place (like trimesh's ``ToleranceMesh``), at the bottom layer so that
formulations, solvers and hybridfab all read the same values."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Tolerances:
    # geometry (meshes, slices, footprints)
    merge: float = 1e-6          # mm: points closer than this are one point (before any hull)
    zero: float = 1e-12          # a length/area below this is zero
    area: float = 1e-9           # mm^2: faces below this are degenerate
    sliver: float = 1e-4         # mm^2: slice polygons below this are dropped
    angle_rad: float = 1e-9
    collision: float = 1e-6      # mm: overlaps smaller than this do not count as collisions
    on_surface: float = 1e-6     # mm: a mapped point this close to the surface lies on it
    # transition moves
    position_mm: float = 1e-6    # mm: a move's ends, the floor and the lift radius are met within this
    rest_mm_s: float = 1e-6      # mm/s: a speed below this at either end is at rest
    straight_turn_rad: float = 1e-9  # rad: a corner turning less than this is straight (no arc)
    # flattening
    degenerate_rtol: float = 1e-10   # a triangle whose area is below this fraction of the mean is degenerate (input)
    collapse_rtol: float = 1e-10     # a 2D triangle (or edge) below this fraction of its 3D size has collapsed
    angle_sum_rad: float = 1e-6      # rad: an interior vertex whose 2D angles miss 2π by more wraps more than once


TOL = Tolerances()

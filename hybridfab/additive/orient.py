"""Orienting one part: "keep", fixed Euler angles, or the orient stage with the job's solver chain."""

from __future__ import annotations

import numpy as np

from formulations.orient import OrientProblem, rotation_to_up
from hybridfab.additive.chain import solve_chain
from solvers import SolveOptions


def euler_xyz_deg(angles) -> np.ndarray:
    """(3, 3) rotation: rx about X, then ry about Y, then rz about Z (fixed axes), degrees."""
    from scipy.spatial.transform import Rotation

    return Rotation.from_euler("xyz", np.asarray(angles, float), degrees=True).as_matrix()


def orient_problem(mesh, section, name: str = "") -> OrientProblem:
    return OrientProblem(np.asarray(mesh.vertices), np.asarray(mesh.faces),
                         objective_name=section.objective,
                         critical_angle_deg=section.critical_angle_deg,
                         margin_deg=section.margin_deg, min_contact_mm2=section.min_contact_mm2,
                         name=name)


def orient_part(mesh, orient, section, name: str = ""):
    """Rotation (3, 3) for a part and the orient stage's Results (empty unless ``auto``).

    orient : "auto" | "keep" | (rx, ry, rz) degrees;  section : the job's OrientSection.
    """
    if orient == "keep":
        return np.eye(3), []
    if not isinstance(orient, str):
        return euler_xyz_deg(orient), []
    problem = orient_problem(mesh, section, name)
    opts = SolveOptions(time_limit_s=section.time_limit_s, seed=section.seed)
    chosen, attempts = solve_chain("orient", section.chain, problem, opts)
    if not chosen.status.has_solution:
        return np.eye(3), attempts   # keep the pose the file came in; the Result says why
    return rotation_to_up(chosen.solution), attempts

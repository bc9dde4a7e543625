"""Orienting one part: "keep", fixed Euler angles, or the orient stage through the driver."""

from __future__ import annotations

import numpy as np

from formulations.orient import OrientProblem, rotation_to_up


def euler_xyz_deg(angles) -> np.ndarray:
    """(3, 3) rotation: rx about X, then ry about Y, then rz about Z (fixed axes), degrees."""
    from scipy.spatial.transform import Rotation

    return Rotation.from_euler("xyz", np.asarray(angles, float), degrees=True).as_matrix()


def orient_problem(mesh, section, name: str = "", cost=None) -> OrientProblem:
    """The orient stage's problem; ``cost`` (a job's ``cost.orient``) replaces the section's objective."""
    return OrientProblem(np.asarray(mesh.vertices), np.asarray(mesh.faces),
                         objective_name=section.objective if cost is None else cost,
                         critical_angle_deg=section.critical_angle_deg,
                         margin_deg=section.margin_deg, min_contact_mm2=section.min_contact_mm2,
                         name=name)


def orient_part(mesh, orient, section, name: str = "", driver=None):
    """Rotation (3, 3) for a part and the orient stage's Results (empty unless ``auto``).

    orient : "auto" | "keep" | (rx, ry, rz) degrees;  section : the job's OrientSection;
    driver : the run's :class:`~hybridfab.driver.Driver` (default: one from ``section``), which
        picks the chain and records the call.
    """
    if orient == "keep":
        return np.eye(3), []
    if not isinstance(orient, str):
        return euler_xyz_deg(orient), []
    if driver is None:
        from hybridfab.driver import Driver

        driver = Driver.from_sections(orient=section)
    problem = orient_problem(mesh, section, name, cost=driver.cost("orient"))
    n = len(driver.log.calls)
    chosen = driver.solve("orient", problem, label=f"orient {name}".strip(), part=name)
    attempts = list(driver.log.calls[n].attempts)
    if not chosen.status.has_solution:
        return np.eye(3), attempts   # keep the pose the file came in; the Result says why
    return rotation_to_up(chosen.solution), attempts

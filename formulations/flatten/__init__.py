"""Flattening stage: map a surface patch to the plane (thesis §4.2, eq. 4-12..4-16).

``FlattenProblem`` (the formulation), ``distortion`` (the frozen metrics) and test patches in
:mod:`formulations.flatten.meshes`. Which solvers run when none is named is the driver's
choice (``hybridfab.driver.DEFAULT_CHAINS["flatten"]``), not the formulation's.
"""

from formulations.flatten.metrics import distortion, face_area_error
from formulations.flatten.problem import WEIGHTS, FlattenProblem

__all__ = ["WEIGHTS", "FlattenProblem", "distortion", "face_area_error"]

"""Flattening stage: map a surface patch to the plane (thesis §4.2, eq. 4-12..4-16).

``FlattenProblem`` (the formulation), ``distortion`` (the frozen metrics), test patches in
:mod:`formulations.flatten.meshes`, and ``DEFAULT_CHAIN``: the solver chain the CLI and the
pipeline use when none is named (ARAP from a flip-free Tutte start, LSCM as the fallback).
"""

from formulations.flatten.metrics import distortion, face_area_error
from formulations.flatten.problem import WEIGHTS, FlattenProblem

#: solver names tried in order by ``solve_with_chain("flatten", DEFAULT_CHAIN, problem)``
DEFAULT_CHAIN = ("arap", "lscm")

__all__ = ["DEFAULT_CHAIN", "WEIGHTS", "FlattenProblem", "distortion", "face_area_error"]

"""Orient stage: the up direction of a part minimising support (thesis §3.2), pluggable terms."""

from formulations.orient.problem import (
    OBJECTIVES,
    OrientProblem,
    cluster_normals,
    fibonacci_sphere,
    rotation_to_up,
)

__all__ = ["OBJECTIVES", "OrientProblem", "cluster_normals", "fibonacci_sphere", "rotation_to_up"]

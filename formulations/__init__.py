"""What to solve: one folder per stage, pure problem definitions and model builders.

Nothing here imports :mod:`solvers` or :mod:`hybridfab` (checked by the layering test).
"""

from formulations.errors import InvalidProblem, Unsupported

__all__ = ["InvalidProblem", "Unsupported"]

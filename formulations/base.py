"""The contract every stage's problem follows.

A problem is a frozen dataclass with a class attribute ``stage`` and two methods:

``objective(solution) -> float``
    the single source of the objective value, used for every solver's answer;
``violations(solution) -> list[str]``
    human-readable constraint violations, ``[]`` meaning feasible.

Arrays stored on a problem are made read-only (:func:`frozen_array`) so that a solver
cannot change the instance it was given.
"""

from __future__ import annotations

from typing import Any, ClassVar, Protocol, runtime_checkable

import numpy as np

from formulations.errors import InvalidProblem


@runtime_checkable
class Problem(Protocol):
    stage: ClassVar[str]

    def objective(self, solution: Any) -> float: ...

    def violations(self, solution: Any) -> list[str]: ...


def frozen_array(a, dtype=float, ndim: int | None = None, name: str = "array") -> np.ndarray:
    """Copy ``a`` into a read-only array, checking its dimension and finiteness."""
    try:
        arr = np.array(a, dtype=dtype, copy=True)
    except (TypeError, ValueError) as exc:
        raise InvalidProblem(f"{name} is not numeric: {exc}") from None
    if ndim is not None and arr.ndim != ndim:
        raise InvalidProblem(f"{name} must have {ndim} dimensions, got shape {arr.shape}")
    if arr.dtype.kind == "f" and not np.all(np.isfinite(arr)):
        bad = np.argwhere(~np.isfinite(arr))[0]
        raise InvalidProblem(f"{name} has a NaN or infinite value at index {tuple(int(i) for i in bad)}")
    arr.setflags(write=False)
    return arr

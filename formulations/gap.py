"""The one gap definition, and the one rule for the value a gap is measured against.

Every layer uses these two functions: ``Result.gap`` (an answer against its own bound), the
benchmark rows, the study report, its plots and the primal integral. Two reports of the same
rows therefore never disagree.

Gap (minimisation; Berthold's primal gap, as used for the primal integral)::

    gap(v, r) = 0                          if v == r (or both are 0)
              = 1                          if v and r have opposite signs
              = (v - r) / max(|v|, |r|)    otherwise

It lies in [-1, 1]; it is >= 0 whenever ``r`` is a valid lower bound (a negative gap says the
reference was not one: a wrong "known optimum" or a broken bound). It equals the usual
``(v - r) / v`` of MIP solvers for v >= r > 0, and stays defined when r = 0. Differences below
:data:`NOISE` (relative) are numerical noise (CP-SAT's integer-scaled costs, grids) and count
as 0.

Reference of an instance (:func:`reference`), in this order:

``optimum``     its known optimum (TSPLIB optima, ...);
``best found``  the best objective any run found (the best known solution, as in the primal
                integral); a run that proved optimality found it, so it is the optimum then;
``bound``       the best (largest) proven lower bound, only when no run found a solution.

The best proven bound is the other side: :func:`certified_gap` of an answer is its gap to the
best bound any exact method proved, an upper bound on its true gap to the optimum (it is 0
only when optimality is proven, and stays large when the bound is weak).
"""

from __future__ import annotations

import math
from collections.abc import Iterable

#: relative differences below this are numerical noise and count as 0
NOISE = 1e-7

REFERENCE_KINDS = ("optimum", "best found", "bound", "none")


def gap(value: float | None, reference: float | None) -> float | None:
    """The gap of ``value`` to ``reference`` (see the module docstring); None if either is None."""
    if value is None or reference is None:
        return None
    v, r = float(value), float(reference)
    if not (math.isfinite(v) and math.isfinite(r)):
        return None
    if v == r:
        return 0.0
    if v * r < 0:
        return 1.0 if v > r else -1.0
    g = (v - r) / max(abs(v), abs(r))
    return 0.0 if abs(g) < NOISE else g


def reference(known_optimum: float | None, proven_bounds: Iterable[float | None],
              objectives: Iterable[float | None]) -> tuple[float | None, str]:
    """(value, kind) by the rule of the module docstring; ``proven_bounds`` only from exact methods."""
    if known_optimum is not None:
        return float(known_optimum), "optimum"
    o = [float(x) for x in objectives if x is not None and math.isfinite(x)]
    if o:
        return min(o), "best found"
    b = [float(x) for x in proven_bounds if x is not None and math.isfinite(x)]
    if b:
        return max(b), "bound"
    return None, "none"


def best_bound(proven_bounds: Iterable[float | None]) -> float | None:
    b = [float(x) for x in proven_bounds if x is not None and math.isfinite(x)]
    return max(b) if b else None


def certified_gap(value: float | None, proven_bounds: Iterable[float | None]) -> float | None:
    """:func:`gap` of ``value`` to the best (largest) proven bound; None without a bound."""
    return gap(value, best_bound(proven_bounds))

"""How to solve: one module per solver, registered by (stage, name).

>>> from solvers import get_solver, SolveOptions
>>> result = get_solver("tsp", "circuit").solve(problem, SolveOptions(time_limit_s=10, seed=0))
"""

from solvers.base import Context, Raw, Solver
from solvers.fallback import solve_with_chain
from solvers.options import InvalidOptions, SolveOptions
from solvers.registry import (
                              UnknownSolver,
                              describe_all,
                              get_solver,
                              is_available,
                              register,
                              solver_class,
                              solvers_for,
                              stages,
)
from solvers.result import Result, Status, StopReason

__all__ = [
    "Context", "InvalidOptions", "Raw", "Result", "SolveOptions", "Solver", "Status",
    "StopReason", "UnknownSolver", "describe_all", "get_solver", "is_available", "register",
    "solve_with_chain", "solver_class", "solvers_for", "stages",
]

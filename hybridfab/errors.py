"""User-facing errors: the CLI prints their one-line message and exits with code 2."""

from formulations.errors import InvalidProblem, Unsupported
from solvers.options import InvalidOptions
from solvers.registry import UnknownSolver


class UserError(Exception):
    """Bad input the user can fix: a one-line message saying what is wrong and what to do."""


#: every exception type the CLI reports as a one-line error with exit code 2
USER_ERRORS = (UserError, InvalidProblem, Unsupported, InvalidOptions, UnknownSolver)

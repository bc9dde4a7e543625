"""User-facing errors: the CLI prints their one-line message and exits with code 2."""

from formulations.errors import InvalidProblem, Unsupported
from solvers.options import InvalidOptions
from solvers.registry import UnknownSolver


class UserError(Exception):
    """Bad input the user can fix: a one-line message saying what is wrong and what to do."""


def missing_file(path, what: str) -> UserError:
    """The error for an input file that is not there: a folder given where a file is expected
    says so; anything else is "not found"."""
    from pathlib import Path

    p = Path(path)
    if p.is_dir():
        return UserError(f"{what} {str(p)!r} is a folder, not a file; give the file")
    return UserError(f"{what} {str(p)!r} not found")


#: every exception type the CLI reports as a one-line error with exit code 2
USER_ERRORS = (UserError, InvalidProblem, Unsupported, InvalidOptions, UnknownSolver)

"""Errors a formulation raises on bad data; the CLI turns them into exit code 2."""


class InvalidProblem(ValueError):
    """The instance itself is malformed (NaN coordinates, too few items, wrong shape...)."""


class Unsupported(ValueError):
    """A model cannot express what was asked (e.g. an exact model given an opaque callable)."""

"""One module per sub-command; each exposes ``register(subparsers)`` (see :mod:`hybridfab.cli`)."""

"""The ``hybridfab`` command line.

Each sub-command lives in its own module under :mod:`hybridfab.commands` and exposes
``register(subparsers)``, which adds its parser and sets ``func`` to a callable taking the
parsed arguments and returning an exit code. Modules are discovered, so adding a command
never edits this file. User errors print one line and exit with code 2; no traceback.
"""

from __future__ import annotations

import argparse
import importlib
import pkgutil
import sys

from hybridfab import __version__
from hybridfab.errors import USER_ERRORS


class Parser(argparse.ArgumentParser):
    """argparse with the CLI's one-line errors: ``hybridfab: error: ...`` and exit code 2 (no
    usage dump); sub-command parsers inherit the class."""

    def error(self, message: str):
        self.exit(2, f"hybridfab: error: {message} (see '{self.prog} --help')\n")


def build_parser() -> argparse.ArgumentParser:
    import hybridfab.commands as commands

    parser = Parser(
        prog="hybridfab",
        description="Plan and drive a hybrid additive + subtractive machine.")
    parser.add_argument("--version", action="version", version=f"hybridfab {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for info in sorted(pkgutil.iter_modules(commands.__path__), key=lambda i: i.name):
        if info.name.startswith("_"):
            continue
        mod = importlib.import_module(f"hybridfab.commands.{info.name}")
        mod.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help(sys.stderr)
        return 2
    try:
        code = args.func(args)
    except USER_ERRORS as exc:
        msg = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        print(f"hybridfab: error: {msg}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("hybridfab: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        return 0
    return int(code or 0)


def positive_float(text: str) -> float:
    """argparse type: a finite number > 0 (for time limits, sizes)."""
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not (v > 0 and v < float("inf")):
        raise argparse.ArgumentTypeError(f"must be a positive number, got {text}")
    return v


def non_negative_float(text: str) -> float:
    """argparse type: a finite number >= 0 (for durations that may be zero)."""
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not (v >= 0 and v < float("inf")):
        raise argparse.ArgumentTypeError(f"must be zero or a positive number, got {text}")
    return v


def positive_int(text: str) -> int:
    """argparse type: an integer >= 1 (for counts: threads, seeds, limits)."""
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
    if v < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, got {text}")
    return v


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())

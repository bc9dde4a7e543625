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
    from hybridfab.output import forget_created_dirs, remove_created_dirs

    try:
        code = args.func(args)
    except USER_ERRORS as exc:
        remove_created_dirs()
        msg = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        print(f"hybridfab: error: {msg}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        remove_created_dirs()
        print("hybridfab: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        return 0
    except BaseException:
        remove_created_dirs()
        raise
    finally:
        forget_created_dirs()
    return int(code or 0)


def _number(text: str, kind, ok, expected: str):
    try:
        v = kind(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not {'a whole number' if kind is int else 'a number'}") \
            from None
    if not (ok(v) and v < float("inf")):   # NaN fails every comparison
        raise argparse.ArgumentTypeError(f"must be {expected}, got {text}")
    return v


def positive_float(text: str) -> float:
    """argparse type: a finite number > 0 (for time limits, sizes)."""
    return _number(text, float, lambda v: v > 0, "a positive number")


def non_negative_float(text: str) -> float:
    """argparse type: a finite number >= 0 (for durations that may be zero)."""
    return _number(text, float, lambda v: v >= 0, "zero or a positive number")


def fraction(text: str) -> float:
    """argparse type: a rate between 0 and 1 (fault injection)."""
    return _number(text, float, lambda v: 0 <= v <= 1, "a fraction between 0 and 1")


def positive_int(text: str) -> int:
    """argparse type: an integer >= 1 (for counts: threads, seeds, limits)."""
    return _number(text, int, lambda v: v >= 1, "at least 1")


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())

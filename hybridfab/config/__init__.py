"""Job-file configuration: strict TOML → dataclass loading (here), and one module per job file or
section: :mod:`.job` (the print job: parts, [layout], [orient]), :mod:`.plan` ([plan]), :mod:`.slicing`
([slicing]), :mod:`.carve` (the carve job file).

Strict loading, with one-line errors and spelling suggestions.

``from_dict(cls, data, where)`` fills a (frozen) dataclass from a TOML table: unknown keys are
rejected with a "did you mean" suggestion, required fields must be present, and values are
checked against the field's annotation (int, float, bool, str, tuple/list, nested dataclasses,
lists of dataclasses, ``X | None``, ``Literal[...]``).
"""

from __future__ import annotations

import dataclasses
import difflib
import tomllib
import types
import typing
from pathlib import Path
from typing import Any, Literal, get_args, get_origin, get_type_hints

from hybridfab.errors import UserError, missing_file


def load_toml(path: str | Path, what: str = "file") -> dict[str, Any]:
    """Read a TOML file; a syntax error names the file and the line."""
    p = Path(path)
    if not p.is_file():
        raise missing_file(p, what)
    try:
        with p.open("rb") as fh:
            return tomllib.load(fh)
    except tomllib.TOMLDecodeError as exc:
        raise UserError(f"{p}: invalid TOML: {exc}") from None
    except UnicodeDecodeError:
        raise UserError(f"{p}: not a text TOML file") from None


def suggest(name: str, valid) -> str:
    close = difflib.get_close_matches(name, list(valid), n=1, cutoff=0.6)
    return f"; did you mean {close[0]!r}?" if close else f"; valid keys: {', '.join(sorted(valid))}"


def check_keys(table: dict, valid, where: str) -> None:
    for key in table:
        if key not in valid:
            raise UserError(f"unknown key {key!r} in {where}{suggest(key, valid)}")


def _type_name(tp) -> str:
    return getattr(tp, "__name__", str(tp))


def _convert(value, tp, where: str):
    origin = get_origin(tp)
    if tp is Any:
        return value
    if origin in (typing.Union, types.UnionType):
        args = get_args(tp)
        if value is None and type(None) in args:
            return None
        errors = []
        for a in args:
            if a is type(None):
                continue
            try:
                return _convert(value, a, where)
            except UserError as exc:
                errors.append(str(exc))
        raise UserError(errors[0] if len(errors) == 1 else
                        f"{where}: {value!r} does not fit {' or '.join(_type_name(a) for a in args)}")
    if origin is Literal:
        choices = get_args(tp)
        if value not in choices:
            close = difflib.get_close_matches(str(value), [str(c) for c in choices], n=1, cutoff=0.5)
            hint = f"; did you mean {close[0]!r}?" if close else ""
            raise UserError(f"{where} must be one of {', '.join(map(repr, choices))}, got {value!r}{hint}")
        return value
    if dataclasses.is_dataclass(tp):
        if not isinstance(value, dict):
            raise UserError(f"{where} must be a table, got {value!r}")
        return from_dict(tp, value, where)
    if origin in (tuple, list):
        if not isinstance(value, (list, tuple)):
            raise UserError(f"{where} must be a list, got {value!r}")
        args = get_args(tp)
        if origin is tuple and args and args[-1] is not Ellipsis:
            if len(value) != len(args):
                raise UserError(f"{where} must have {len(args)} entries, got {len(value)}")
            return tuple(_convert(v, a, f"{where}[{i}]") for i, (v, a) in enumerate(zip(value, args)))
        elem = args[0] if args else Any
        items = [_convert(v, elem, f"{where}[{i}]") for i, v in enumerate(value)]
        return tuple(items) if origin is tuple else items
    if origin is dict:
        if not isinstance(value, dict):
            raise UserError(f"{where} must be a table, got {value!r}")
        kt, vt = get_args(tp) or (str, Any)
        return {k: _convert(v, vt, f"{where}.{k}") for k, v in value.items()}
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise UserError(f"{where} must be a number, got {value!r}")
        return float(value)
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise UserError(f"{where} must be an integer, got {value!r}")
        return value
    if tp is bool:
        if not isinstance(value, bool):
            raise UserError(f"{where} must be true or false, got {value!r}")
        return value
    if tp is str:
        if not isinstance(value, str):
            raise UserError(f"{where} must be a string, got {value!r}")
        return value
    return value


def from_dict(cls, data: dict, where: str):
    """Build dataclass ``cls`` from ``data``; ``where`` names the table in error messages."""
    hints = get_type_hints(cls)
    flds = {f.name: f for f in dataclasses.fields(cls) if f.init and f.metadata.get("config", True)}
    check_keys(data, flds, where)
    kwargs = {}
    for name, f in flds.items():
        if name in data:
            kwargs[name] = _convert(data[name], hints[name], f"{where}.{name}")
        elif f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
            raise UserError(f"missing key {name!r} in {where}")
    try:
        return cls(**kwargs)
    except UserError:
        raise
    except (ValueError, TypeError) as exc:
        raise UserError(f"{where}: {exc}") from None

"""Output folders and files of the commands: created on demand, with one-line errors.

A command calls :func:`output_dir` before it starts any long work, so that ``--out`` naming an
existing file or an unwritable place fails at once with a message, not after minutes of
solving (and not with a traceback).
"""

from __future__ import annotations

from pathlib import Path

from hybridfab.errors import UserError


def output_dir(path: str | Path) -> Path:
    """Create folder ``path`` (and its parents) if needed; a UserError says why it cannot be."""
    out = Path(path)
    if str(path) == "-":
        raise UserError("--out - is not supported: give a folder (to rewrite a G-code file in place, "
                        "use 'hybridfab postprocess FILE')")
    if out.exists() and not out.is_dir():
        hint = ("; to rewrite a G-code file in place use 'hybridfab postprocess FILE'"
                if out.suffix.lower() in (".gcode", ".pp", ".gco", ".g") else "")
        raise UserError(f"output folder {str(out)!r} is an existing file; give a folder with --out{hint}")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UserError(f"cannot create output folder {str(out)!r}: {exc.strerror}") from None
    return out


def output_file(path: str | Path) -> Path:
    """Check that file ``path`` can be written (not a folder; its folder exists or can be made)."""
    p = Path(path)
    if p.is_dir():
        raise UserError(f"cannot write {p}: it is a folder; give a file name")
    if p.parent.exists() and not p.parent.is_dir():
        raise UserError(f"cannot write {p}: {str(p.parent)!r} is a file, not a folder")
    try:
        p.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UserError(f"cannot write {p}: {exc.strerror}") from None
    return p


def write_text(path: str | Path, text: str) -> Path:
    """Write ``text`` to file ``path``, creating its folder; a UserError says why it cannot be."""
    p = output_file(path)
    try:
        p.write_text(text)
    except OSError as exc:
        raise UserError(f"cannot write {p}: {exc.strerror}") from None
    return p

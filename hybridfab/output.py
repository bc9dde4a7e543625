"""Output folders and files of the commands: created on demand, with one-line errors.

A command calls :func:`output_dir` before it starts any long work, so that ``--out`` naming an
existing file or an unwritable place fails at once with a message, not after minutes of
solving (and not with a traceback). It also checks that files can be created in the folder.

The folders it creates are remembered: when the command then fails, the CLI calls
:func:`remove_created_dirs`, so that a failed run leaves no empty ``--out`` folder behind.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

from hybridfab.errors import UserError

#: folders created by :func:`output_dir` during this command (the top-most new one of each call)
_created: list[Path] = []


def output_dir(path: str | Path) -> Path:
    """Create folder ``path`` (and its parents) if needed and check that files can be written
    into it; a UserError says why not."""
    out = Path(path)
    if str(path) == "-":
        raise UserError("--out - is not supported: give a folder (to rewrite a G-code file in place, "
                        "use 'hybridfab postprocess FILE')")
    if out.exists() and not out.is_dir():
        hint = ("; to rewrite a G-code file in place use 'hybridfab postprocess FILE'"
                if out.suffix.lower() in (".gcode", ".pp", ".gco", ".g") else "")
        raise UserError(f"output folder {str(out)!r} is an existing file; give a folder with --out{hint}")
    top = out
    while not top.parent.exists() and top.parent != top:
        top = top.parent
    new = not top.exists()
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UserError(f"cannot create output folder {str(out)!r}: {exc.strerror}") from None
    if new:
        _created.append(top)
    _check_writable(out)
    return out


def _check_writable(out: Path) -> None:
    """Files can be created in ``out``: the permission bits (os.access, as the user) and a real
    probe file (which also catches a read-only file system; root ignores the bits)."""
    why = None
    if not os.access(out, os.W_OK | os.X_OK):
        why = "permission denied"
    else:
        try:
            with tempfile.TemporaryFile(dir=out):
                pass
        except OSError as exc:
            why = exc.strerror or str(exc)
    if why:
        raise UserError(f"cannot write into output folder {str(out)!r} ({why}); give another folder with --out")


def forget_created_dirs() -> None:
    """Start a new command: the folders created so far are the previous command's results."""
    _created.clear()


def remove_created_dirs() -> None:
    """Remove the folders :func:`output_dir` created in this command if they are still empty
    (called when the command fails)."""
    while _created:
        top = _created.pop()
        for d in sorted((p for p in top.rglob("*") if p.is_dir()), key=lambda p: -len(p.parts)) + [top]:
            try:
                d.rmdir()          # only empty folders: anything written stays
            except OSError:
                pass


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

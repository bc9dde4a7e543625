"""Line framing shared by the streamer and the simulated controller.

The RepRap/Marlin line protocol frames a command as ``N<n> <command>*<checksum>`` where the
checksum is the XOR of every byte before ``*`` (``N<n> `` included). GRBL takes no checksum but
accepts an ``N<n>`` word, which it reports back as ``Ln:`` in its status.
"""

from __future__ import annotations

import re
from pathlib import Path

from hybridfab.errors import UserError

_PAREN_COMMENT = re.compile(r"\([^)]*\)")


def checksum(text: str) -> int:
    """XOR of the bytes of ``text`` (latin-1), as Marlin computes it."""
    cs = 0
    for b in text.encode("latin-1", "replace"):
        cs ^= b
    return cs


def frame_marlin(n: int, command: str) -> bytes:
    """``N<n> <command>*<cs>\\n`` as bytes."""
    body = f"N{n} {command}"
    return f"{body}*{checksum(body)}\n".encode("latin-1", "replace")


def frame_plain(command: str, n: int | None = None) -> bytes:
    """A line without checksum, optionally with an ``N`` word (GRBL line numbers)."""
    return (f"N{n} {command}\n" if n is not None else f"{command}\n").encode("latin-1", "replace")


def clean_line(raw: str) -> str:
    """One G-code line without comments (``;`` and ``( )``), trailing checksum or spaces."""
    line = raw.split(";", 1)[0]
    if "(" in line:
        line = _PAREN_COMMENT.sub("", line)
    return " ".join(line.split())


def job_lines(text: str) -> list[str]:
    """The commands of a G-code program: comments and blank lines removed, one per line.

    A line that still carries an ``N`` word or a ``*`` checksum is refused: the streamer
    numbers lines itself and a second number would make the controller reject the line.
    """
    out = []
    for i, raw in enumerate(text.splitlines(), 1):
        line = clean_line(raw)
        if not line or line == "%":
            continue
        if line[0] in "Nn" and len(line) > 1 and line[1].isdigit():
            raise UserError(f"line {i}: {raw.strip()!r} already has a line number; remove the N words "
                            f"(the streamer numbers every line itself)")
        if "*" in line:
            raise UserError(f"line {i}: {raw.strip()!r} contains '*' (a checksum); remove it")
        out.append(line)
    return out


def load_job(path: str | Path) -> list[str]:
    from hybridfab.gcode.parser import read_gcode_text

    p = Path(path)
    lines = job_lines(read_gcode_text(p))
    if not lines:
        raise UserError(f"{str(p)!r} contains no G-code commands")
    return lines

"""Where a printed part sits on the bed, read from the print job's layout (thesis §4.3).

``hybridfab layout`` writes ``layout.json`` and ``hybridfab plan`` writes ``plan.json`` (its
``layout`` entry); both list every placed copy in ``parts[]`` with ``name``, ``copy`` (1, 2...),
``mesh`` (the source file) and ``transform`` (4 x 4, source file coordinates -> bed frame,
including the part's ``scale``). :func:`read_placed_part` finds one copy and splits its transform
into the part's scale and its rigid pose on the bed, which is what carving needs to cut where
the part really is.
"""

from __future__ import annotations

import difflib
import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hybridfab.errors import UserError


@dataclass(frozen=True)
class PlacedPart:
    """One placed copy: ``pose`` (4, 4) rigid, part frame (the mesh file scaled by ``scale``,
    mm) -> bed frame; ``mesh`` the source file; ``source`` the layout/plan file read."""

    name: str
    copy: int
    mesh: str
    scale: float
    pose: np.ndarray
    source: str

    @property
    def label(self) -> str:
        return f"{self.name}#{self.copy}"


def parse_part_spec(spec: str) -> tuple[str, int | None]:
    """``"tower"`` -> ("tower", None); ``"tower#2"`` -> ("tower", 2)."""
    if "#" not in spec:
        return spec.strip(), None
    name, _, copy = spec.rpartition("#")
    try:
        k = int(copy)
    except ValueError:
        raise UserError(f"--part {spec!r}: the copy after '#' must be a number, e.g. {name}#1") from None
    return name.strip(), k


def _placed_entries(data, path: Path) -> list[dict]:
    for parts in (data.get("parts") if isinstance(data, dict) else None,
                  (data.get("layout") or {}).get("parts") if isinstance(data, dict) else None):
        if isinstance(parts, list) and parts and all(isinstance(p, dict) and "transform" in p for p in parts):
            return parts
    raise UserError(f"{path}: no placed parts (parts[] with a transform); give the layout.json or "
                    f"plan.json written by 'hybridfab layout' or 'hybridfab plan'")


def split_transform(matrix, where: str) -> tuple[float, np.ndarray]:
    """(scale, rigid 4x4 pose) from a similarity transform ``[s R | t]``."""
    m = np.asarray(matrix, float)
    if m.shape != (4, 4) or not np.all(np.isfinite(m)):
        raise UserError(f"{where}: the transform must be a 4x4 matrix of finite numbers")
    a = m[:3, :3]
    det = float(np.linalg.det(a))
    if not det > 0:
        raise UserError(f"{where}: the transform mirrors or collapses the part (determinant {det:.3g})")
    s = det ** (1.0 / 3.0)
    if abs(s - 1.0) < 1e-9:   # layout.json rounds to 12 decimals
        s = 1.0
    r = a / s
    if not np.allclose(r @ r.T, np.eye(3), atol=1e-6) or not np.allclose(m[3], [0, 0, 0, 1]):
        raise UserError(f"{where}: the transform is not a rotation, a uniform scale and a translation")
    pose = np.eye(4)
    pose[:3, :3] = r
    pose[:3, 3] = m[:3, 3]
    return s, pose


def read_placed_part(path: str | Path, name: str, copy: int | None = None) -> PlacedPart:
    """The placed copy ``name`` (``copy``: 1, 2...; None when the part has one copy; ``name`` ""
    when the file holds one part) of a layout.json / plan.json. Errors list the parts it holds."""
    p = Path(path)
    if not p.is_file():
        raise UserError(f"layout file {str(p)!r} not found; give the layout.json or plan.json "
                        f"written by 'hybridfab layout' or 'hybridfab plan'")
    try:
        data = json.loads(p.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise UserError(f"{p}: not a JSON layout file ({str(exc).splitlines()[0][:80]})") from None
    except OSError as exc:
        raise UserError(f"{p}: cannot read ({exc.strerror})") from None
    entries = _placed_entries(data, p)
    labels = [f"{e.get('name')}#{e.get('copy')}" for e in entries]
    if not name:
        if len(entries) > 1:
            raise UserError(f"{p} holds {len(entries)} placed parts: choose one with --part NAME[#COPY] "
                            f"(or [part] name/copy): {', '.join(labels)}")
        name = str(entries[0].get("name"))
    mine = [e for e in entries if e.get("name") == name]
    if not mine:
        close = difflib.get_close_matches(name, sorted({str(e.get("name")) for e in entries}), n=1)
        hint = f"did you mean {close[0]!r}? " if close else ""
        raise UserError(f"no part {name!r} in {p}; {hint}placed parts: {', '.join(labels)}")
    if copy is None:
        if len(mine) > 1:
            raise UserError(f"{name!r} has {len(mine)} copies in {p}: choose one, e.g. --part "
                            f"{name}#{mine[0].get('copy')} (placed: {', '.join(labels)})")
        entry = mine[0]
    else:
        found = [e for e in mine if e.get("copy") == copy]
        if not found:
            raise UserError(f"no copy {copy} of {name!r} in {p}; placed parts: {', '.join(labels)}")
        entry = found[0]
    where = f"{p} part {name}#{entry.get('copy')}"
    mesh = entry.get("mesh")
    if not isinstance(mesh, str) or not mesh:
        raise UserError(f"{where}: no mesh path")
    mesh_path = Path(mesh) if Path(mesh).is_absolute() else (p.parent / mesh)
    scale, pose = split_transform(entry["transform"], where)
    if not math.isfinite(scale):
        raise UserError(f"{where}: the transform's scale is not finite")
    return PlacedPart(name=name, copy=int(entry.get("copy", 1)), mesh=str(mesh_path), scale=scale,
                      pose=pose, source=str(p))

"""Loading meshes (STL binary/ASCII, OBJ, 3MF) with validation and clear errors.

``load_mesh(path)`` returns a :class:`LoadedMesh`: the trimesh mesh in millimetres plus the
warnings raised while checking it (not watertight, normals fixed, suspicious size...). Errors
that make the file unusable raise :class:`~hybridfab.errors.UserError` with one line naming
the file.
"""

from __future__ import annotations

import logging
import math
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from hybridfab.errors import UserError, missing_file

SUPPORTED = (".stl", ".obj", ".3mf", ".ply", ".off")

#: a part narrower or wider than these is almost surely in the wrong unit
MIN_EXTENT_MM = 0.5
MAX_EXTENT_MM = 3000.0
#: a part whose largest extent is below this is printable but suspicious: a model in inches
#: (a 1 x 1 x 0.5 box) slices to a couple of layers and almost no filament
SMALL_EXTENT_MM = 5.0


@dataclass
class LoadedMesh:
    mesh: object          # trimesh.Trimesh
    path: Path
    warnings: list[str] = field(default_factory=list)

    @property
    def name(self) -> str:
        return self.path.stem


def _as_single_mesh(loaded, path: Path):
    import trimesh

    if isinstance(loaded, trimesh.Scene):
        geoms = [g for g in loaded.dump() if isinstance(g, trimesh.Trimesh)] \
            if hasattr(loaded, "dump") else list(loaded.geometry.values())
        if not geoms:
            raise UserError(f"{path}: the file holds no triangle mesh")
        return trimesh.util.concatenate(geoms)
    if not isinstance(loaded, trimesh.Trimesh):
        raise UserError(f"{path}: the file holds no triangle mesh (got {type(loaded).__name__})")
    return loaded


def load_mesh(path: str | Path, *, scale: float = 1.0, process: bool = True, solid: bool = False) -> LoadedMesh:
    """Load and validate a mesh file.

    path : STL, OBJ, 3MF (PLY, OFF also accepted)
    scale : uniform factor applied after loading (e.g. 25.4 for a file in inches)
    process : merge duplicate vertices (turn off to keep a cut mesh's seams open)
    solid : the mesh is a part to print: repair what is safe to repair, refuse what is not
        (see :func:`repair_solid`)
    """
    import trimesh

    p = Path(path)
    if not p.is_file():
        raise missing_file(p, "mesh file")
    if p.suffix.lower() not in SUPPORTED:
        raise UserError(f"{p}: unsupported mesh format {p.suffix!r}; use one of {', '.join(SUPPORTED)}")
    if p.stat().st_size == 0:
        raise UserError(f"{p}: the file is empty")
    if not (np.isfinite(scale) and scale > 0):
        raise UserError(f"{p}: scale must be a positive number, got {scale!r}")
    if p.suffix.lower() == ".stl":
        _check_stl(p)
    elif p.suffix.lower() in (".obj", ".off"):
        with p.open("rb") as fh:
            if b"\0" in fh.read(4096):
                raise UserError(f"{p}: not a text {p.suffix[1:].upper()} file (binary data)")
    logging.getLogger("trimesh").setLevel(logging.ERROR)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            # process=False: trimesh's processing drops faces with NaN corners without a word
            loaded = trimesh.load(str(p), force=None, process=False)
    except UserError:
        raise
    except ImportError as exc:   # a missing optional reader of trimesh: say which
        raise UserError(f"{p}: cannot read mesh: trimesh needs the Python module {exc.name!r} "
                        f"for this file; install it or convert the file to binary STL") from None
    except Exception as exc:  # trimesh raises many types on garbage input
        msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise UserError(f"{p}: cannot read mesh ({msg[:120]})") from None
    mesh = _as_single_mesh(loaded, p)
    _check_finite(mesh, p)
    if process:
        mesh.merge_vertices()
    return validate(mesh, p, scale=scale, solid=solid)


def _check_finite(mesh, path: Path) -> None:
    """A UserError naming the number of facets with a NaN or infinite corner: slicing what is
    left would silently print a different part."""
    v = np.asarray(mesh.vertices, dtype=float)
    finite = np.isfinite(v).all(axis=1)
    if finite.all():
        return
    faces = np.asarray(mesh.faces)
    bad = int(np.sum(~finite[faces].all(axis=1))) if len(faces) else 0
    raise UserError(f"{path}: {bad} of {len(faces)} facets have NaN or infinite vertex coordinates; "
                    f"the file is corrupt: export it again from the CAD program")


def _check_stl(p: Path) -> None:
    """An STL is binary (84-byte header + 50 bytes per triangle, the count at byte 80) or ASCII
    (``solid ...``); anything else is truncated or not an STL (checked as trimesh decides)."""
    size = p.stat().st_size
    with p.open("rb") as fh:
        head = fh.read(1024)
    if size >= 84 and 84 + 50 * int.from_bytes(head[80:84], "little") == size:
        return
    if head.lstrip().lower().startswith(b"solid") and b"\0" not in head:
        return
    if size >= 84 and b"\0" in head:
        raise UserError(f"{p}: a binary STL whose size ({size} bytes) does not match its triangle "
                        f"count: the file is truncated or not an STL")
    raise UserError(f"{p}: not an STL file (neither binary STL nor ASCII 'solid ...')")


def _open_edges(mesh) -> int:
    """Edges used by one face only (a watertight mesh has none)."""
    import trimesh

    return len(trimesh.grouping.group_rows(mesh.edges_sorted, require_count=1))


def repair_solid(mesh, path: Path) -> tuple[object, list[str]]:
    """A part to print, repaired or refused (the policy of docs/meshes.md).

    Repaired, with a warning: holes that can be closed (trimesh's ``fill_holes``); bodies that
    enclose no volume (a dangling fin, a stray sheet or triangle), removed since they cannot be
    printed and would only add empty layers and a false height; an inside-out body, turned.
    Accepted with a warning: closed bodies that touch along an edge or at a vertex (the mesh is
    then not manifold there), sliced together. Refused (UserError): a body that stays open
    after the repair, whose inside the slicer would have to guess.
    """
    import trimesh

    if mesh.is_watertight:
        return mesh, []
    keep, filled, sheets, sheet_faces = [], 0, 0, 0
    with warnings.catch_warnings(), np.errstate(all="ignore"):
        warnings.simplefilter("ignore")
        for c in mesh.split(only_watertight=False, repair=False):
            n_open = _open_edges(c)
            if n_open:
                c = c.copy()
                trimesh.repair.fill_holes(c)
            vol = abs(float(c.volume)) if c.is_watertight else math.nan
            if vol <= 1e-3 * float(c.area) or (not c.is_watertight and _is_sheet(c)):
                sheets += 1                         # thinner than 1 um on average: a surface
                sheet_faces += len(c.faces)
                continue
            if not c.is_watertight:
                raise UserError(f"{path}: a body of {len(c.faces)} triangles is open ({_open_edges(c)} open "
                                f"edges) and its holes cannot be filled; repair the mesh (e.g. PrusaSlicer's "
                                f"'Fix through Netfabb') or export it again as a closed solid")
            filled += n_open > 0
            if c.volume < 0:
                c.invert()
            keep.append(c)
    if not keep:
        raise UserError(f"{path}: the mesh encloses no volume (only open surfaces); give a closed solid")
    notes = []
    if filled:
        notes.append(f"{filled} open bod{'y' if filled == 1 else 'ies'} closed: the holes were filled")
    if sheets:
        notes.append(f"{sheets} open surface(s) enclosing no volume ({sheet_faces} triangles, e.g. a dangling "
                     f"fin) removed: they cannot be printed")
    out = trimesh.util.concatenate(keep) if len(keep) > 1 else keep[0]
    _, uses = np.unique(mesh.edges_sorted, axis=0, return_counts=True)
    if len(keep) > 1 and np.any(uses > 2):
        notes.append(f"{len(keep)} closed bodies touch along an edge or at a vertex (the mesh is not "
                     f"manifold there): sliced together as one part")
    return out, notes


def _is_sheet(c) -> bool:
    """An open piece whose faces all lie in one plane encloses nothing whatever its holes."""
    v = np.asarray(c.vertices, float)
    if len(v) < 4:
        return True
    s = np.linalg.svd(v - v.mean(axis=0), compute_uv=False)
    return bool(s[2] <= 1e-9 * max(float(s[0]), 1e-12))


def validate(mesh, path: Path, *, scale: float = 1.0, solid: bool = False) -> LoadedMesh:
    """Check a mesh for the problems that break slicing and planning; fix what is safe to fix
    (and, for a part to print, repair or refuse what is not closed: :func:`repair_solid`)."""
    out: list[str] = []
    v = np.asarray(mesh.vertices, dtype=float)
    if len(mesh.faces) == 0 or len(v) == 0:
        raise UserError(f"{path}: the mesh has no triangles")
    _check_finite(mesh, path)
    if scale != 1.0:
        mesh.apply_scale(scale)
    extent = mesh.extents
    if float(np.max(extent)) <= 0:
        raise UserError(f"{path}: the mesh has zero size")
    if float(np.max(extent)) < MIN_EXTENT_MM:
        raise UserError(f"{path}: the part is only {np.max(extent):.3g} mm wide; it is probably in "
                        f"metres or inches (give scale = 1000 or 25.4)")
    if float(np.max(extent)) > MAX_EXTENT_MM:
        raise UserError(f"{path}: the part is {np.max(extent):.4g} mm wide; it is probably in "
                        f"micrometres or a wrong unit (give a scale such as 0.001)")
    if float(np.max(extent)) < SMALL_EXTENT_MM:
        e = mesh.extents
        out.append(f"the part is only {e[0]:.3g} x {e[1]:.3g} x {e[2]:.3g} mm; if it was modelled in inches "
                   f"give scale = 25.4 (slice --scale 25.4, or scale in the job's [[parts]])")
    centred = v * scale - (v * scale).mean(axis=0)
    if len(v) < 4 or np.linalg.svd(centred, compute_uv=False)[2] <= 1e-9 * float(np.max(extent)):
        raise UserError(f"{path}: the mesh is flat (all vertices in one plane): it encloses no volume")
    areas = mesh.area_faces
    degenerate = int(np.sum(areas <= 1e-12))
    if degenerate:
        mesh.update_faces(areas > 1e-12)
        mesh.remove_unreferenced_vertices()
        out.append(f"{degenerate} degenerate (zero-area) triangles removed")
    if solid and not mesh.is_watertight:
        mesh, notes = repair_solid(mesh, path)    # closed bodies, each turned outward, or a UserError
        out += notes
    if not mesh.is_watertight:
        if not solid:
            out.append("the mesh is not watertight: volume, support and slicing are approximate "
                       "(open sections are closed where possible)")
    else:
        if mesh.volume < 0:
            mesh.invert()
            out.append("inverted normals fixed (the mesh was inside out)")
        elif not mesh.is_winding_consistent:
            mesh.fix_normals()
            out.append("inconsistent face winding fixed")
        if abs(mesh.volume) < 1e-9:
            raise UserError(f"{path}: the mesh encloses no volume")
    return LoadedMesh(mesh=mesh, path=Path(path), warnings=out)

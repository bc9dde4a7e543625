"""Slicing a mesh file: load, place on the bed (centred), slice, with a progress bar."""

from __future__ import annotations

from pathlib import Path

from hybridfab.additive.slicing.sections import layer_heights
from hybridfab.additive.slicing.slicer import slice_mesh
from hybridfab.config.slicing import SliceSettings
from hybridfab.errors import UserError
from hybridfab.machine import Machine
from hybridfab.mesh import load_mesh
from hybridfab.progress import progress
from hybridfab.toolpath import PartToolpath


def place_centred(mesh, machine: Machine):
    """Translate ``mesh`` (in place) so that it sits on the bed, centred in XY."""
    lo, hi = mesh.bounds
    mesh.apply_translation([machine.bed.x_mm / 2 - (lo[0] + hi[0]) / 2,
                            machine.bed.y_mm / 2 - (lo[1] + hi[1]) / 2, -lo[2]])
    lo, hi = mesh.bounds
    if hi[0] - lo[0] > machine.bed.x_mm or hi[1] - lo[1] > machine.bed.y_mm or hi[2] > machine.bed.z_mm:
        raise UserError(f"the part ({hi[0] - lo[0]:.0f} x {hi[1] - lo[1]:.0f} x {hi[2]:.0f} mm) does "
                        f"not fit the {machine.name} build volume")
    return mesh


def slice_file(path: str | Path, settings: SliceSettings, machine: Machine, *, centre: bool = True,
               quiet: bool = False, scale: float = 1.0) -> tuple[PartToolpath, list[str]]:
    """Load (scaled by ``scale``), centre and slice one mesh file; returns (part, mesh warnings)."""
    loaded = load_mesh(path, scale=scale, solid=True)
    mesh = loaded.mesh
    if centre:
        place_centred(mesh, machine)
    n = len(layer_heights(float(mesh.bounds[1][2] - mesh.bounds[0][2]), settings.layer_height_mm,
                          settings.first_layer_height_mm))
    with progress(f"slicing {Path(path).name}", n, quiet=quiet) as advance:
        part = slice_mesh(mesh, settings, machine, name=loaded.name, progress=advance)
    part.source = str(path)
    return part, list(loaded.warnings)

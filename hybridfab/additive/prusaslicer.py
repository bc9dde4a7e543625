"""Optional external slicer backend: PrusaSlicer's command line, then :func:`import_gcode`.

``slice_with_prusaslicer(stl_paths, settings, machine)`` slices pre-placed STLs (bed
coordinates) with ``--merge --dont-arrange`` so that our layout is kept, and returns the
imported :class:`~hybridfab.toolpath.Plate`. ``available()`` says whether the
``prusa-slicer`` binary is on the PATH.
"""

from __future__ import annotations

import shutil
import subprocess
import tempfile
from pathlib import Path

from hybridfab.additive.gcode_import import import_gcode
from hybridfab.config.slicing import SliceSettings
from hybridfab.errors import UserError
from hybridfab.machine import Machine
from hybridfab.toolpath import Plate

BINARY = "prusa-slicer"


def available() -> bool:
    return shutil.which(BINARY) is not None


def command_line(settings: SliceSettings, machine: Machine) -> list[str]:
    """PrusaSlicer options equivalent to our settings (the ones both slicers share)."""
    s = settings
    bed = f"0x0,{machine.bed.x_mm:g}x0,{machine.bed.x_mm:g}x{machine.bed.y_mm:g},0x{machine.bed.y_mm:g}"
    opts = [
        "--layer-height", f"{s.layer_height_mm:g}", "--first-layer-height", f"{s.first_layer_height_mm:g}",
        "--extrusion-width", f"{s.extrusion_width_mm:g}", "--perimeters", str(s.perimeters),
        "--top-solid-layers", str(s.top_layers), "--bottom-solid-layers", str(s.bottom_layers),
        "--fill-density", f"{100 * s.infill_density:g}%",
        "--fill-pattern", "rectilinear" if s.infill_pattern == "rectilinear" else "grid",
        "--skirts", str(s.skirt_loops), "--brim-width", f"{s.brim_width_mm:g}",
        "--retract-length", f"{s.retract_length_mm:g}", "--travel-speed", f"{s.travel_speed_mm_s:g}",
        "--perimeter-speed", f"{s.perimeter_speed_mm_s:g}",
        "--external-perimeter-speed", f"{s.external_perimeter_speed_mm_s:g}",
        "--infill-speed", f"{s.sparse_infill_speed_mm_s:g}",
        "--solid-infill-speed", f"{s.solid_infill_speed_mm_s:g}",
        "--top-solid-infill-speed", f"{s.top_speed_mm_s:g}",
        "--first-layer-speed", f"{s.first_layer_speed_mm_s:g}",
        "--filament-diameter", f"{machine.extrusion.filament_diameter_mm:g}",
        "--nozzle-diameter", f"{machine.extrusion.nozzle_diameter_mm:g}",
        "--bed-shape", bed, "--gcode-label-objects",
    ]
    if machine.gcode.relative_e:
        opts += ["--use-relative-e-distances", "--layer-gcode", "G92 E0"]
    return opts


def run_prusaslicer(stl_paths: list[Path], settings: SliceSettings, machine: Machine, out: Path,
                    timeout_s: float = 600) -> Path:
    if not available():
        raise UserError("slicer = \"prusaslicer\" needs the prusa-slicer binary on the PATH "
                        "(e.g. apt-get install prusa-slicer), or use slicer = \"builtin\"")
    cmd = [BINARY, "--export-gcode", "--merge", "--dont-arrange", *command_line(settings, machine),
           "--output", str(out), *map(str, stl_paths)]
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout_s)
    if res.returncode != 0 or not out.is_file():
        msg = [ln for ln in (res.stderr + res.stdout).splitlines() if ln.strip() and "[trace]" not in ln]
        raise UserError(f"prusa-slicer failed: {(msg[-1] if msg else 'exit ' + str(res.returncode))[:160]}")
    return out


def slice_with_prusaslicer(stl_paths: list[str | Path], settings: SliceSettings, machine: Machine) -> Plate:
    """Slice pre-placed STLs (bed coordinates) with PrusaSlicer and import the G-code."""
    with tempfile.TemporaryDirectory(prefix="hybridfab-ps-") as tmp:
        out = run_prusaslicer([Path(p) for p in stl_paths], settings, machine, Path(tmp) / "plate.gcode")
        return import_gcode(out)

"""Optional external slicer backend: PrusaSlicer's command line, then :func:`import_gcode`.

``slice_with_prusaslicer(stl_paths, settings, machine)`` slices pre-placed STLs (bed
coordinates) with ``--merge --dont-arrange`` so that our layout is kept, and returns the
imported :class:`~hybridfab.toolpath.Plate`; :func:`slice_part` slices one placed mesh
(``[slicing] engine = "prusaslicer"`` in ``plan``). ``available()`` says whether the
``prusa-slicer`` binary is on the PATH.

Settings: without a profile, our ``[slicing]`` values are translated (:func:`command_line`),
the support settings included (automatic support material unless ``support = "none"``, with
``supports=True``). With the user's
own exported profile (``prusaslicer_config``, loaded with ``--load``), the profile decides the
slicing and only the machine's bed, nozzle, filament diameter, E mode and object labels are set
(PrusaSlicer lets command-line options override a loaded profile).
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
from hybridfab.toolpath import PartToolpath, Plate

BINARY = "prusa-slicer"


def available() -> bool:
    return shutil.which(BINARY) is not None


MISSING = ('[slicing] engine = "prusaslicer" needs the prusa-slicer executable, which is not on the PATH: '
           'install it (apt install prusa-slicer) or set engine = "builtin"')

def support_options(settings: SliceSettings) -> list[str]:
    """PrusaSlicer's automatic support material with our ``[slicing]`` support settings: the
    threshold (PrusaSlicer's is the slope from the horizontal under which support is generated:
    90 deg minus ours, from the vertical), the XY gap, the contact (Z) distance, the interface
    layers, the line spacing (PrusaSlicer's is the gap between the lines: our pitch minus the bead
    spacing), the speed, and "buildplate" as ``--support-material-buildplate-only``. None for
    ``support = "none"``."""
    s = settings
    if s.support == "none":
        return []
    opts = ["--support-material", "--support-material-auto",
            "--support-material-threshold", f"{90 - s.support_threshold_deg:g}",
            "--support-material-xy-spacing", f"{s.support_xy_gap_mm:g}",
            "--support-material-contact-distance", f"{s.support_z_gap_mm:g}",
            "--support-material-interface-layers", str(s.support_interface_layers),
            "--support-material-spacing", f"{max(0.0, s.support_spacing_mm - s.spacing_mm):.4g}",
            "--support-material-speed", f"{s.support_speed_mm_s:g}"]
    if s.support == "buildplate":
        opts.append("--support-material-buildplate-only")
    return opts


def machine_options(machine: Machine) -> list[str]:
    """The machine's geometry and G-code conventions, always given (a profile may not match)."""
    bed = f"0x0,{machine.bed.x_mm:g}x0,{machine.bed.x_mm:g}x{machine.bed.y_mm:g},0x{machine.bed.y_mm:g}"
    opts = ["--filament-diameter", f"{machine.extrusion.filament_diameter_mm:g}",
            "--nozzle-diameter", f"{machine.extrusion.nozzle_diameter_mm:g}",
            "--bed-shape", bed, "--gcode-label-objects"]
    if machine.gcode.relative_e:
        opts += ["--use-relative-e-distances", "--layer-gcode", "G92 E0"]
    return opts


def command_line(settings: SliceSettings, machine: Machine, *, supports: bool = False) -> list[str]:
    """PrusaSlicer options equivalent to our settings (the ones both slicers share); with
    ``supports``, automatic support material with our support settings (:func:`support_options`).
    With ``settings.prusaslicer_config``:
    ``--load`` it, plus the machine's options only."""
    s = settings
    if s.prusaslicer_config:
        return ["--load", str(s.prusaslicer_config), *machine_options(machine)]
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
    ]
    return opts + machine_options(machine) + (support_options(s) if supports else [])


def run_prusaslicer(stl_paths: list[Path], settings: SliceSettings, machine: Machine, out: Path,
                    timeout_s: float = 600, *, supports: bool = False) -> Path:
    if not available():
        raise UserError(MISSING)
    cmd = [BINARY, "--export-gcode", "--merge", "--dont-arrange", *command_line(settings, machine, supports=supports),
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


def slice_part(mesh, settings: SliceSettings, machine: Machine, name: str) -> PartToolpath:
    """Slice one placed mesh (bed coordinates) with PrusaSlicer, supports included (see the module
    doc), and import it as one part named ``name``."""
    if not available():
        raise UserError(MISSING)
    with tempfile.TemporaryDirectory(prefix="hybridfab-ps-") as tmp:
        stl = Path(tmp) / "part.stl"
        mesh.export(stl)
        out = run_prusaslicer([stl], settings, machine, Path(tmp) / "part.gcode", supports=True)
        plate = import_gcode(out)
    printed = [p for p in plate.parts if p.extruded_mm > 0]
    if len(printed) != 1:
        raise UserError(f"{name}: prusa-slicer's G-code has {len(printed)} printed objects, expected 1")
    part = printed[0]
    part.name = name
    part.warnings = list(part.warnings) + list(plate.warnings)
    return part

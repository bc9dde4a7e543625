"""``hybridfab slice PART.stl --out part.gcode``: slice one part into standalone G-code."""

from __future__ import annotations

import sys
from pathlib import Path

from hybridfab.cli import positive_float


def register(sub) -> None:
    p = sub.add_parser("slice", help="slice one part into printable G-code",
                       description="Slice a mesh with the built-in slicer into a standalone G-code "
                                   "file (part centred on the bed, start/end code from the machine "
                                   "profile).")
    p.add_argument("mesh", help="STL/OBJ/3MF file (millimetres, Z up)")
    p.add_argument("--out", required=True, help="G-code file to write")
    p.add_argument("--machine", default="desktop", help="shipped profile name or profile TOML (default desktop)")
    p.add_argument("--settings", help="TOML file with a [slicing] table")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override one slicing setting (repeatable), e.g. --set perimeters=3")
    p.add_argument("--scale", type=positive_float, default=1.0,
                   help="uniform scale applied to the mesh (25.4 for a model in inches; default 1)")
    p.add_argument("--quiet", action="store_true", help="no progress bar (warnings still shown)")
    p.set_defaults(func=run)


def run(args) -> int:
    from hybridfab.additive.slicing.part import slice_file
    from hybridfab.config import load_toml
    from hybridfab.config.slicing import SliceSettings, apply_overrides
    from hybridfab.errors import UserError
    from hybridfab.gcode.writer import write_plate
    from hybridfab.machine import load_machine
    from hybridfab.output import output_file, write_text
    from hybridfab.toolpath import Plate, filament_area_mm2

    output_file(args.out)   # fail before slicing, not after
    machine = load_machine(args.machine)
    settings = SliceSettings()
    if args.settings:
        data = load_toml(args.settings, "settings file")
        table = data.get("slicing", data)
        if not isinstance(table, dict):
            raise UserError(f"{args.settings}: [slicing] must be a table")
        settings = SliceSettings.from_dict(table, f"{args.settings} [slicing]")
    settings = apply_overrides(settings, args.overrides)
    if settings.engine != "builtin":
        raise UserError(f'hybridfab slice runs the built-in slicer; engine = "{settings.engine}" is read by '
                        f'hybridfab plan (or run prusa-slicer yourself); remove it or set engine = "builtin"')
    part, loaded_warnings = slice_file(args.mesh, settings, machine, quiet=args.quiet, scale=args.scale)
    plate = Plate(parts=[part], relative_e=machine.gcode.relative_e)
    text = write_plate(plate, machine, emitter=None, header=[
        f"part: {Path(args.mesh).name}", f"machine: {machine.name}",
        *(f"{k} = {v}" for k, v in vars(settings).items())], travel=settings.travel_settings())
    out = write_text(args.out, text)
    for w in loaded_warnings + part.warnings:
        print(f"warning: {w}", file=sys.stderr)
    vol = part.extruded_mm * filament_area_mm2(machine.extrusion.filament_diameter_mm)
    print(f"{out}: {len(part.layers)} layers, height {part.height_mm:.2f} mm, filament "
          f"{part.extruded_mm / 1000:.3f} m ({vol / 1000:.2f} cm3)")
    return 0

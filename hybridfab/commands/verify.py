"""``hybridfab verify FILE.gcode --machine PROFILE [--parts plan.json] [--json]``."""

from __future__ import annotations

import json
import sys

from hybridfab.cli import positive_float, positive_int


def register(sub) -> None:
    p = sub.add_parser(
        "verify", help="check G-code for collisions, limits and extrusion sanity",
        description="Independent verifier: reads any FFF G-code, tracks what has been printed "
                    "where, and checks every move (soft limits, extrusion inside the bed, head "
                    "boxes and nozzle against printed parts, extrusion sanity) and reports extrusion "
                    "that rests on nothing (overhangs; a warning, a violation with --strict); a 5-axis "
                    "carve program against the subtractive head's travel and, with --parts, its tool, "
                    "holder and spindle against the placed parts. Prints each violation with its line "
                    "number; exits 1 if there is any.")
    p.add_argument("gcode", help="the G-code file")
    p.add_argument("--machine", default="desktop", help="machine profile name or TOML path")
    p.add_argument("--parts", help="layout.json or plan.json with part footprints (optional)")
    p.add_argument("--depth-mm", type=float,
                   help="5-axis program: the groove depth the tool may cut into the carved part "
                        "(default: the program's header)")
    p.add_argument("--cell-mm", type=positive_float, default=0.5,
                   help="height-map resolution in mm (default 0.5)")
    p.add_argument("--max-violations", type=positive_int, default=200, help="report at most this many")
    p.add_argument("--overhang-deg", type=float, default=45.0,
                   help="overhang check: extrusion steeper than this from vertical with nothing below "
                        "(default 45)")
    p.add_argument("--bridge-span-mm", type=float, default=10.0,
                   help="overhang check: the longest straight stretch over air, anchored at both ends, "
                        "that is a bridge when not labelled one (default 10, the slicer's "
                        "bridge_max_span_mm)")
    p.add_argument("--no-overhangs", action="store_true", help="skip the overhang check")
    p.add_argument("--strict", action="store_true",
                   help="unsupported extrusion (overhangs) is a violation, not a warning")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=run)


def run(args) -> int:
    from pathlib import Path

    from hybridfab.errors import missing_file
    from hybridfab.gcode.parser import warning_lines
    from hybridfab.gcode.verify import verify_file
    from hybridfab.machine import load_machine

    if not Path(args.gcode).is_file():
        raise missing_file(args.gcode, "G-code file")
    machine = load_machine(args.machine)
    verdict, parsed = verify_file(args.gcode, machine, parts_path=args.parts, cell_mm=args.cell_mm,
                                  max_violations=args.max_violations,
                                  overhang_deg=None if args.no_overhangs else args.overhang_deg,
                                  strict_overhangs=args.strict, depth_mm=args.depth_mm,
                                  bridge_span_mm=args.bridge_span_mm)
    for line in warning_lines(parsed, args.gcode):
        print(line, file=sys.stderr)
    oh = verdict.overhangs
    if oh is not None and oh.lines and not args.strict:
        print(f"warning: {oh.summary()}", file=sys.stderr)
    if args.json:
        d = verdict.to_dict()
        d["machine"] = machine.name
        d["parser_warnings"] = len(parsed.warnings)
        print(json.dumps(d, indent=1))
    else:
        for v in verdict.violations:
            print(v)
        if verdict.truncated:
            print(f"... more violations not shown (limit {args.max_violations})")
        print(verdict.summary())
        if oh is not None and not oh.lines:
            print(oh.summary())
    return 0 if verdict.ok else 1

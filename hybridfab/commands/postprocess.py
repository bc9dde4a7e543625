"""``hybridfab postprocess [--machine PROFILE] [--strategy auto|band|sequential] FILE``.

A slicer post-processing script (PrusaSlicer, OrcaSlicer, SuperSlicer): re-sequences the
multi-part G-code FILE in place by bands or part by part, verified, with the same extrusion.
Settings come from the slicer's ``SLIC3R_*`` environment where present, else from the profile.
When the plate cannot be improved safely the file is left unchanged, the reason goes to stderr
and the exit code is 0 (the export goes on); a real error exits non-zero with one line.
"""

from __future__ import annotations

import sys


def register(sub) -> None:
    p = sub.add_parser("postprocess", help="slicer post-processing script: re-sequence a G-code file in place",
                       description="Re-sequence a slicer's multi-part G-code FILE in place (band or "
                                   "sequential plan, verified, same extrusion), for PrusaSlicer's "
                                   "'Post-processing scripts'. Reads SLIC3R_BED_SHAPE, "
                                   "SLIC3R_MAX_PRINT_HEIGHT, SLIC3R_EXTRUDER_CLEARANCE_RADIUS/_HEIGHT, "
                                   "SLIC3R_GCODE_FLAVOR, SLIC3R_TRAVEL_SPEED, SLIC3R_RETRACT_LENGTH/_SPEED "
                                   "when set. Leaves the file unchanged (exit 0, reason on stderr) when "
                                   "the plate cannot be improved safely.")
    p.add_argument("file", help="the G-code to rewrite (the slicer appends it: FILE.gcode.pp)")
    p.add_argument("--machine", default="desktop", help="machine profile name or TOML path (default desktop)")
    p.add_argument("--strategy", default="auto", choices=["auto", "band", "sequential"],
                   help="auto (default): the faster of band and sequential")
    p.add_argument("--check-cancel", type=int, default=0, metavar="K",
                   help="also cancel every set of up to K parts and verify the rest each time "
                        "(cancel-object tools); the file is left unchanged if one fails (default 0: off)")
    p.set_defaults(func=run)


def run(args) -> int:
    from hybridfab.additive.postprocess import postprocess_file
    from hybridfab.errors import UserError
    from hybridfab.machine import load_machine

    if args.check_cancel < 0:
        raise UserError(f"--check-cancel must be 0 or more, got {args.check_cancel}")
    outcome = postprocess_file(args.file, load_machine(args.machine), strategy=args.strategy,
                               check_cancel=args.check_cancel)
    print(f"hybridfab postprocess: {outcome.message}", file=sys.stderr)
    return 0

"""``hybridfab estimate FILE.gcode [--machine PROFILE] [--json]``: print time and its breakdown."""

from __future__ import annotations

import json
import sys

from hybridfab.cli import non_negative_float


def register(sub) -> None:
    p = sub.add_parser(
        "estimate", help="estimate the print time of a G-code file",
        description="Estimate how long a G-code program takes: a look-ahead motion planner with the "
                    "machine's limits (PrusaSlicer's configuration footer when the file has one), "
                    "broken down into printing, travel, inter-part transitions, dwell/heating and "
                    "the cooling slowdown.")
    p.add_argument("file", help="G-code file")
    p.add_argument("--machine", default="desktop", help="machine profile name or TOML path (default desktop)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--profile-limits", action="store_true",
                   help="use the machine profile's limits even if the file carries PrusaSlicer's")
    p.add_argument("--cooling", action="store_true",
                   help="simulate the profile's minimum layer time (slicers already apply it)")
    p.add_argument("--heating-s", type=non_negative_float, default=0.0, metavar="S",
                   help="time to add per heat-and-wait command (M109/M190), default 0")
    p.set_defaults(func=run)


def _hms(t: float) -> str:
    t = int(round(t))
    h, rest = divmod(t, 3600)
    m, s = divmod(rest, 60)
    return f"{h}h {m:02d}m {s:02d}s" if h else f"{m}m {s:02d}s"


def run(args) -> int:
    from hybridfab.gcode.estimate import estimate_parsed
    from hybridfab.gcode.parser import parse_file, warning_lines
    from hybridfab.machine import load_machine

    machine = load_machine(args.machine)
    parsed = parse_file(args.file)
    est = estimate_parsed(parsed, machine, use_file_limits=not args.profile_limits,
                          heating_s=args.heating_s, cooling=args.cooling)
    for line in warning_lines(parsed, args.file):
        print(line, file=sys.stderr)
    if parsed.rotary_deg is not None and "rotary" not in est.limits:
        print(f"warning: {args.file} turns rotary axes, but machine {machine.name} has no [subtractive] head: "
              f"their speed is not limited in this estimate; give a profile with one (--machine hybrid-gantry)",
              file=sys.stderr)
    if args.json:
        d = est.to_dict()
        d["file"] = str(args.file)
        d["machine"] = machine.name
        d["parser_warnings"] = len(parsed.warnings)
        print(json.dumps(d, indent=1))
        return 0
    print(f"{args.file}: {_hms(est.total_s)} ({est.total_s:.1f} s)")
    rows = [("printing", est.print_s), ("travel", est.travel_s),
            (f"inter-part transitions ({est.transitions})", est.transition_s),
            ("dwell / heating", est.other_s), ("cooling slowdown", est.cooling_s)]
    for name, v in rows:
        share = 100.0 * v / est.total_s if est.total_s else 0.0
        print(f"  {name:<34} {v:10.1f} s  {share:5.1f} %")
    print(f"  limits: {est.limits_source}; corner model {est.limits['corner_model']}")
    if "rotary" in est.limits:
        print("  rotary axes: " + ", ".join(f"{w} {r['max_feed_deg_s']:g} deg/s, {r['max_accel_deg_s2']:g} deg/s^2"
                                            for w, r in est.limits["rotary"].items()))
    if est.reference_s:
        print(f"  the file's own estimate: {_hms(est.reference_s)} "
              f"({100.0 * (est.total_s / est.reference_s - 1):+.2f} %)")
    return 0

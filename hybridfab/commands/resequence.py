"""``hybridfab resequence PLATE.gcode --machine PROFILE --strategy band --out DIR``.

Re-orders an external slicer's multi-part G-code (PrusaSlicer, Cura... labelled or split by
footprint) by the chosen strategy with safe moves between parts; the extrusion stays the same.
"""

from __future__ import annotations


def register(sub) -> None:
    p = sub.add_parser("resequence", help="re-order an external slicer's multi-part G-code",
                       description="Import a multi-part G-code, re-order its layers by strategy with safe "
                                   "lifts between parts, write and verify it. Writes plate.gcode, plan.json "
                                   "and report.html into --out.")
    p.add_argument("gcode", help="the slicer's G-code (several parts, any order)")
    p.add_argument("--machine", default="desktop", help="machine profile name or TOML path (default desktop)")
    p.add_argument("--strategy", default="band", choices=["auto", "layer", "band", "sequential"],
                   help="print strategy (default band)")
    p.add_argument("--out", required=True, help="output folder (created if needed)")
    p.add_argument("--compare", action="store_true", help="evaluate every feasible strategy")
    p.add_argument("--flavor", choices=["marlin", "klipper", "reprap"], help="G-code flavour (default the machine's)")
    p.add_argument("--quiet", action="store_true", help="no progress bars or summary (warnings still shown)")
    p.set_defaults(func=run)


def run(args) -> int:
    import dataclasses

    from hybridfab.additive.plan import run_resequence
    from hybridfab.commands.plan import print_outcome
    from hybridfab.config.plan import PlanSettings
    from hybridfab.machine import load_machine
    from hybridfab.report.plan_report import write_report

    machine = load_machine(args.machine)
    plan = PlanSettings()
    if args.flavor:
        plan = dataclasses.replace(plan, flavor=args.flavor)
    data = run_resequence(args.gcode, machine, args.out, strategy=args.strategy, plan=plan,
                          compare=args.compare, quiet=args.quiet, report=write_report)
    print_outcome(data, args.out, args.quiet)
    v = data.get("verdict")
    return 0 if v is None or v["ok"] else 1

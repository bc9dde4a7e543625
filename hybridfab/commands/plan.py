"""``hybridfab plan JOB.toml --out DIR [--compare]``: the whole print plan.

layout -> slicing -> sequencing -> transitions -> G-code -> verify; writes DIR/plate.gcode,
DIR/plan.json and DIR/report.html.
"""

from __future__ import annotations


def register(sub) -> None:
    p = sub.add_parser("plan", help="plan a print end to end (layout, slicing, sequencing, G-code, verify)",
                       description="Lay out, slice and sequence the parts of a job, plan safe time-optimal "
                                   "moves between them, write the G-code and verify it. Writes plate.gcode, "
                                   "plan.json and report.html into --out.")
    p.add_argument("job", help="job file (TOML)")
    p.add_argument("--out", required=True, help="output folder (created if needed)")
    p.add_argument("--compare", action="store_true",
                   help="evaluate every feasible strategy and tabulate them (auto always compares)")
    p.add_argument("--strategy", choices=["auto", "layer", "band", "sequential"],
                   help="override the job's strategy")
    p.add_argument("--quiet", action="store_true", help="no progress bars or summary")
    p.set_defaults(func=run)


def summary_lines(data: dict, out) -> list[str]:
    lines = [f"strategy {data['strategy']['label']}: {data['strategy']['reason']}",
             f"printing {data['print_time_s'] / 60:.2f} min, cooling slowdown {data['cooling_s'] / 60:.2f} min, "
             f"{data['transitions']} inter-part transitions {data['transition_time_s'] / 60:.3f} min, "
             f"total {data['total_time_s'] / 60:.2f} min"]
    warnings = data.get("warnings") or []
    lines += [f"warning: {w}" for w in warnings[:5]]
    if len(warnings) > 5:
        lines.append(f"... and {len(warnings) - 5} more warnings in {out}/plan.json")
    v = data.get("verdict")
    if v is not None:
        lines.append("verifier: " + ("OK, no violation" if v["ok"] else
                                     f"FAILED, {len(v['violations'])} violation(s); see {out}/plan.json"))
        if v.get("overhangs") is not None:
            from hybridfab.gcode.overhang import describe

            lines.append(describe(v["overhangs"]))
    lines.append(f"wrote {out}/plate.gcode, {out}/plan.json, {out}/report.html")
    return lines


def run(args) -> int:
    from hybridfab.additive.plan import run_plan
    from hybridfab.job import load_job

    job = load_job(args.job)
    if args.strategy:
        job = job.replace(plan=__import__("dataclasses").replace(job.plan, strategy=args.strategy))
    data = run_plan(job, args.out, compare=args.compare, quiet=args.quiet)
    if not args.quiet:
        for line in summary_lines(data, args.out):
            print(line)
    v = data.get("verdict")
    return 0 if v is None or v["ok"] else 1

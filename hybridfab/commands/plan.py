"""``hybridfab plan JOB.toml --out DIR [--compare]``: the whole print plan.

layout -> slicing -> sequencing -> transitions -> G-code -> verify; writes DIR/plate.gcode,
DIR/plan.json and DIR/report.html. A job whose parts carry carvings ([[parts.carve]]) then carves
the printed parts in place (:mod:`hybridfab.hybrid`): DIR/carve/*.ngc, DIR/run.json and, with one
controller for both heads, DIR/hybrid.gcode.
"""

from __future__ import annotations

import sys

from hybridfab.commands.layout import add_job_arguments, load_job_or_plate


def register(sub) -> None:
    p = sub.add_parser("plan", help="plan a print end to end (layout, slicing, sequencing, G-code, verify)",
                       description="Lay out, slice and sequence the parts of a job, plan safe time-optimal "
                                   "moves between them, write the G-code and verify it. Writes plate.gcode, "
                                   "plan.json and report.html into --out. Parts with carvings "
                                   "([[parts.carve]]) are then carved in place: carve/*.ngc, run.json "
                                   "and, with one controller for both heads, hybrid.gcode.")
    add_job_arguments(p)
    p.add_argument("--out", required=True, help="output folder (created if needed)")
    p.add_argument("--compare", action="store_true",
                   help="evaluate every feasible strategy and tabulate them (auto always compares, but skips layer by layer when a lower bound shows it cannot win; --compare builds it too)")
    p.add_argument("--strategy", choices=["auto", "layer", "band", "sequential"],
                   help="override the job's strategy")
    p.add_argument("--quiet", action="store_true", help="no progress bars or summary (warnings still shown)")
    p.set_defaults(func=run)


def summary_lines(data: dict, out) -> list[str]:
    lines = [f"strategy {data['strategy']['label']}: {data['strategy']['reason']}",
             f"printing {data['print_time_s'] / 60:.2f} min, cooling slowdown {data['cooling_s'] / 60:.2f} min, "
             f"{data['transitions']} inter-part transitions {data['transition_time_s'] / 60:.3f} min, "
             f"total {data['total_time_s'] / 60:.2f} min"]
    lines.extend(auto_table_lines(data.get("auto_table")))
    v = data.get("verdict")
    if v is not None:
        lines.append("verifier: " + ("OK, no violation" if v["ok"] else
                                     f"FAILED, {len(v['violations'])} violation(s); see {out}/plan.json"))
        if v.get("overhangs") is not None:
            from hybridfab.gcode.overhang import describe

            lines.append(describe(v["overhangs"]))
    h = data.get("hybrid")
    if h is not None:
        from hybridfab.hybrid import timeline_lines

        lines.extend(timeline_lines(h))
        extra = ", " + ", ".join(f"{out}/{f}" for f in ("run.json", h["files"]["hybrid_gcode"]) if f)
        lines.append(f"wrote {out}/plate.gcode, {out}/carve/ ({len(h['carvings'])} programs){extra}, "
                     f"{out}/plan.json, {out}/report.html")
    else:
        lines.append(f"wrote {out}/plate.gcode, {out}/plan.json, {out}/report.html")
    return lines


def auto_table_lines(table) -> list[str]:
    """``auto``'s table: every (layout, strategy) pair, its transitions and total time."""
    if not table:
        return []
    out = ["auto: layout (spacing x/y mm) / strategy / transitions / total"]
    for r in table:
        sp = "-" if r.get("spacing_mm") is None else "/".join(f"{v:g}" for v in r["spacing_mm"])
        what = (f"{r['transitions']:>7} {r['total_time_s'] / 60:10.2f} min" if "total_time_s" in r
                else r["not_built"] if "not_built" in r else f"impossible: {r['infeasible']}")
        mark = "*" if r.get("chosen") else " "
        out.append(f" {mark} {r['layout']:<10} {sp:>11}  {str(r['strategy'] or '-'):<28} {what}")
    return out


def warning_lines(data: dict, out) -> list[str]:
    """The plan's warnings as printed on stderr (the first five; the rest are in plan.json)."""
    warnings = data.get("warnings") or []
    lines = [f"warning: {w}" for w in warnings[:5]]
    if len(warnings) > 5:
        lines.append(f"warning: ... and {len(warnings) - 5} more warnings in {out}/plan.json")
    return lines


def print_outcome(data: dict, out, quiet: bool) -> None:
    """Warnings on stderr always; the summary on stdout unless ``quiet``."""
    for line in warning_lines(data, out):
        print(line, file=sys.stderr)
    if not quiet:
        for line in summary_lines(data, out):
            print(line)


def run(args) -> int:
    from hybridfab.additive.plan import run_plan
    from hybridfab.hybrid import has_carvings, run_hybrid
    from hybridfab.report.plan_report import write_report

    job = load_job_or_plate(args)
    if args.strategy:
        job = job.replace(plan=__import__("dataclasses").replace(job.plan, strategy=args.strategy))
    plan = run_hybrid if has_carvings(job) else run_plan
    data = plan(job, args.out, compare=args.compare, quiet=args.quiet, report=write_report)
    print_outcome(data, args.out, args.quiet)
    v = data.get("verdict")
    return 0 if v is None or v["ok"] else 1

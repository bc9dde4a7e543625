"""``hybridfab demo --out DIR`` (what ``make demo`` runs): the plan on the bundled examples.

Runs ``plan --compare`` on ``examples/plan/two_towers.toml`` (two 100 mm stepped towers, thesis
Table 10) and ``examples/plan/five_parts.toml`` (tower, pen holder, Moai head, pawn, CAD part,
Table 12) on the desktop profile (20 mm gantry clearance), then ``plan`` on the hybrid job
``examples/hybrid/job.toml`` (a dome and four tags on the hybrid gantry: print, then carve a logo
and serial numbers in place; DIR/hybrid/plate.gcode, carve/*.ngc, run.json, hybrid.gcode), and
prints where the G-code and the reports are.
"""

from __future__ import annotations

from pathlib import Path

ROOT = Path(__file__).resolve().parents[2] / "examples"
EXAMPLES = ROOT / "plan"
#: the demo's jobs: name -> (job file, compare the print strategies)
JOB_FILES = {"two_towers": (EXAMPLES / "two_towers.toml", True), "five_parts": (EXAMPLES / "five_parts.toml", True),
             "hybrid": (ROOT / "hybrid" / "job.toml", False)}
JOBS = tuple(JOB_FILES)


def register(sub) -> None:
    p = sub.add_parser("demo", help="plan the bundled example plates (what `make demo` runs)",
                       description="Plan the bundled example jobs (two towers; five different parts, "
                                   "with every feasible strategy compared; the hybrid job: print, then "
                                   "carve in place) and say where the outputs are.")
    p.add_argument("--out", default="out", help="output folder (default: out)")
    p.add_argument("--only", choices=JOBS, help="run one example only")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.set_defaults(func=run)


def run(args) -> int:
    import sys

    from hybridfab.additive.plan import run_plan
    from hybridfab.commands.plan import summary_lines, warning_lines
    from hybridfab.config.job import load_job
    from hybridfab.errors import UserError
    from hybridfab.hybrid import has_carvings, run_hybrid
    from hybridfab.report.plan_report import write_report

    names = [args.only] if args.only else list(JOBS)
    missing = [str(JOB_FILES[n][0]) for n in names if not JOB_FILES[n][0].is_file()]
    if missing:
        raise UserError(f"the example jobs are missing ({', '.join(missing)}); run the demo from a clone of "
                        f"the repository")
    status = 0
    for name in names:
        path, compare = JOB_FILES[name]
        out = Path(args.out) / name
        print(f"== {name}: {path}")
        job = load_job(path)
        plan = run_hybrid if has_carvings(job) else run_plan
        data = plan(job, out, compare=compare, quiet=args.quiet, report=write_report)
        comparison = data.get("comparison") or {}
        w = max(14, *(len(k) for k in comparison)) if comparison else 14
        for k, v in comparison.items():
            if "infeasible" in v:
                print(f"   {k:{w}s} impossible: {v['infeasible']}")
            elif "not_built" in v:
                print(f"   {k:{w}s} {v['not_built']}")
            else:
                print(f"   {k:{w}s} printing {v['print_s'] / 60:7.2f} min  cooling {v['cooling_s'] / 60:5.2f} min  "
                      f"transitions {v['transitions']:5d} / {v['transition_s'] / 60:6.3f} min  "
                      f"total {v['total_s'] / 60:7.2f} min")
        for line in warning_lines(data, out):
            print("   " + line, file=sys.stderr)
        for line in summary_lines(data, out):
            print("   " + line)
        if data["verdict"] is not None and not data["verdict"]["ok"]:
            status = 1
    reports = [str(Path(args.out) / n / "report.html") for n in names]
    print("open " + (", ".join(reports[:-1]) + " and " + reports[-1] if len(reports) > 1 else reports[0]))
    return status

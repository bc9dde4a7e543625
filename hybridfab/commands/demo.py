"""``hybridfab demo --out DIR`` (what ``make demo`` runs): the print plan on the bundled examples.

Runs ``plan --compare`` on ``examples/plan/two_towers.toml`` (two 100 mm stepped towers, thesis
Table 10) and ``examples/plan/five_parts.toml`` (tower, pen holder, Moai head, pawn, CAD part,
Table 12) on the desktop profile (20 mm gantry clearance) and prints where the G-code and the
reports are.
"""

from __future__ import annotations

from pathlib import Path

EXAMPLES = Path(__file__).resolve().parents[2] / "examples" / "plan"
JOBS = ("two_towers", "five_parts")


def register(sub) -> None:
    p = sub.add_parser("demo", help="plan the bundled example plates (what `make demo` runs)",
                       description="Plan the bundled example jobs (two towers; five different parts) "
                                   "with every feasible strategy compared, and say where the outputs are.")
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
    from hybridfab.report.plan_report import write_report

    if not EXAMPLES.is_dir():
        raise UserError(f"the example jobs are missing ({EXAMPLES}); run the demo from a clone of the repository")
    status = 0
    for name in [args.only] if args.only else JOBS:
        out = Path(args.out) / name
        print(f"== {name}: {EXAMPLES / (name + '.toml')}")
        data = run_plan(load_job(EXAMPLES / f"{name}.toml"), out, compare=True, quiet=args.quiet,
                        report=write_report)
        w = max(14, *(len(k) for k in data["comparison"]))
        for k, v in data["comparison"].items():
            if "infeasible" in v:
                print(f"   {k:{w}s} impossible: {v['infeasible']}")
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
    print(f"open {Path(args.out) / 'two_towers' / 'report.html'} and {Path(args.out) / 'five_parts' / 'report.html'}")
    return status

"""``hybridfab report RESULTS --out DIR``: a benchmark report (Markdown + self-contained HTML)."""

from __future__ import annotations

import sys


def register(sub) -> None:
    p = sub.add_parser("report", help="benchmark report from a sweep's results",
                       description="Write DIR/report.md and a self-contained DIR/report.html (plots "
                                   "embedded) from RESULTS: a results.jsonl, a results.parquet or the sweep directory.")
    p.add_argument("results", help="results.jsonl or results.parquet, or the directory `hybridfab bench` wrote")
    p.add_argument("--out", required=True, help="directory for report.md, report.html and the plots")
    p.add_argument("--tol", type=float, default=1e-3,
                   help="relative tolerance for 'solved' in performance profiles (default 1e-3)")
    p.set_defaults(func=run)


def run(args) -> int:
    from hybridfab.errors import UserError
    from hybridfab.report.bench_report import write_report

    if not (0 <= args.tol < 1):
        raise UserError(f"--tol must be in [0, 1), got {args.tol}")
    from hybridfab.benchmarks.study.store import read_rows, results_path

    paths = write_report(args.results, args.out, tol=args.tol)
    _, bad = read_rows(args.results)
    if bad:
        print(f"warning: {bad} unreadable line(s) of {results_path(args.results)} skipped (an interrupted "
              f"write?); the report says so too", file=sys.stderr)
    print(f"wrote {paths['md']} and {paths['html']}")
    return 0

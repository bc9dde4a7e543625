"""``hybridfab bench STUDY.toml --out DIR`` or ``hybridfab bench STAGE [--instances ...] --out DIR``.

Both run through the study runner (:mod:`hybridfab.benchmarks.study`): a study file as written,
a stage as a one-stage study built from the flags (:mod:`hybridfab.benchmarks.study.stage`),
resumable, on this machine or a Dask cluster, into ``DIR/results.jsonl``; a stage run also writes
``hybridfab report``'s Markdown and HTML into ``DIR/report``.
"""

from __future__ import annotations

from pathlib import Path

from hybridfab.cli import positive_float


def register(sub) -> None:
    from hybridfab.benchmarks.study.stage import STAGES

    listing = "; ".join(f"{s}: {d}" for s, d in STAGES.items())
    p = sub.add_parser("bench", help="benchmark solvers: a study file, or one stage",
                       description="Run a benchmark study (STUDY.toml) or one stage's solvers x instances x "
                                   f"seeds as a study, and write its rows and report. Stages: {listing}.")
    p.add_argument("target", metavar="STAGE_OR_FILE", help=f"a stage ({', '.join(STAGES)}) or a study file")
    p.add_argument("--out", default="out/bench", metavar="DIR", help="output folder (default out/bench)")
    g = p.add_argument_group("stage runs (hybridfab bench STAGE ...)")
    g.add_argument("--instances", nargs="+", metavar="SPEC", help="instance files or specs of the stage")
    g.add_argument("--solvers", help="comma-separated solver names (default: every available one)")
    g.add_argument("--time-limit", type=positive_float, default=10.0, metavar="S", help="per run, s (default 10)")
    g.add_argument("--seeds", type=int, default=1, metavar="K", help="seeds 0..K-1 per run (default 1)")
    g.add_argument("--threads", type=int, default=1, help="backend threads (default 1)")
    g.add_argument("--budget", choices=["time", "work"], default="time",
                   help="time: rows stop on --time-limit (heuristic rows depend on the machine); work: each "
                        "solver's work limit (see `hybridfab solvers`), --time-limit only a cap")
    g.add_argument("--work-limit", type=float, metavar="W",
                   help="with --budget work: every solver's work limit in its own unit (default: each "
                        "solver's default)")
    g.add_argument("--open", action="store_true", help="tsp: open paths instead of closed tours")
    g.add_argument("--pack-metric", default="chebyshev", choices=["chebyshev", "manhattan", "euclidean", "time"],
                   help="pack: tour metric over the rectangle centres (default chebyshev)")
    g.add_argument("--orient-objective", default="robust",
                   choices=["robust", "thesis", "support", "contact", "height"], help="orient: objective")
    g.add_argument("--no-report", action="store_true", help="stage runs: skip DIR/report")
    g = p.add_argument_group("where rows run")
    g.add_argument("--executor", choices=["local", "dask", "serial"], default="local",
                   help="a local process pool (default), a Dask cluster, or one after the other in this "
                        "process (serial)")
    g.add_argument("--scheduler", metavar="URL",
                   help="Dask scheduler address (tcp://HOST:8786); without it, --executor dask starts a "
                        "LocalCluster on loopback")
    g.add_argument("--workers", type=int, metavar="N", help="concurrent rows (default: cores / threads per row)")
    p.set_defaults(func=run)


def run(args) -> int:
    from hybridfab.benchmarks.study import run_study
    from hybridfab.benchmarks.study.stage import STAGES, build_study
    from hybridfab.errors import UserError

    if args.target in STAGES:
        study = build_study(args.target, args)
        code = run_study(args, study=study)
        if code == 0 and not args.no_report:
            from hybridfab.report.bench_report import write_report

            paths = write_report(args.out, Path(args.out) / "report")
            print(f"report: {paths['md']} and {paths['html']}")
        return code
    if args.target.endswith(".toml") or Path(args.target).is_file():
        return run_study(args)
    raise UserError(f"unknown benchmark stage {args.target!r}; known stages: {', '.join(STAGES)} "
                    "(or give a study file)")

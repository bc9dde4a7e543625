"""``hybridfab bench STAGE --instances FILE... --solvers a,b,c --time-limit S [--seeds K] --out DIR``.

Runs every solver on every instance (and seed) of a stage and writes ``DIR/<stage>.json``,
``DIR/<stage>.md``, ``DIR/<stage>.png`` and appends to ``DIR/results.jsonl`` (see
:mod:`hybridfab.benchmarks.harness`). Stages come from the stage modules of
:mod:`hybridfab.benchmarks`. The first argument may instead be a study file, handled by
``hybridfab.benchmarks.study.run_study(args)`` when that module exists.
"""

from __future__ import annotations

import importlib
import importlib.util
import math
from pathlib import Path


def register(sub) -> None:
    from hybridfab.benchmarks import stage_modules

    stages = stage_modules()
    listing = "; ".join(f"{s}: {getattr(m, 'DESCRIPTION', '')}" for s, m in stages.items())
    p = sub.add_parser("bench", help="benchmark solvers of a stage",
                       description="Run solvers x instances x seeds of one stage and write a JSON, "
                                   f"markdown and PNG report. Stages: {listing}.")
    p.add_argument("target", metavar="STAGE_OR_FILE", help=f"a stage ({', '.join(stages)}) or a study file")
    p.add_argument("--instances", nargs="+", metavar="FILE", help="instance files or specs of the stage")
    p.add_argument("--solvers", help="comma-separated solver names (default: every available one)")
    p.add_argument("--time-limit", type=float, default=10.0, metavar="S", help="per run, s (default 10)")
    p.add_argument("--seeds", type=int, default=1, metavar="K", help="seeds 0..K-1 per run (default 1)")
    p.add_argument("--threads", type=int, default=1, help="backend threads (default 1)")
    p.add_argument("--out", default="out/bench", metavar="DIR", help="output folder (default out/bench)")
    p.add_argument("--no-plot", action="store_true", help="skip the PNG")
    g = p.add_argument_group("study file options (hybridfab bench STUDY.toml --out DIR)")
    g.add_argument("--executor", choices=["local", "dask", "serial"], default="local",
                   help="study: run rows in a local process pool (default), on a Dask cluster, or one "
                        "after the other in this process (serial)")
    g.add_argument("--scheduler", metavar="URL",
                   help="study: Dask scheduler address (tcp://HOST:8786); without it, --executor dask "
                        "starts a LocalCluster on loopback")
    g.add_argument("--workers", type=int, metavar="N",
                   help="study: concurrent rows (default: cores / threads per row)")
    for stage, mod in stages.items():
        if hasattr(mod, "add_arguments"):
            mod.add_arguments(p.add_argument_group(f"{stage} options"))
    p.set_defaults(func=run)


def run(args) -> int:
    from hybridfab.benchmarks import stage_modules
    from hybridfab.errors import UserError

    stages = stage_modules()
    if args.target not in stages:
        if (args.target.endswith(".toml") or Path(args.target).is_file()) and \
                importlib.util.find_spec("hybridfab.benchmarks.study"):
            return importlib.import_module("hybridfab.benchmarks.study").run_study(args)
        raise UserError(f"unknown benchmark stage {args.target!r}; known stages: {', '.join(stages)}")
    return run_stage(stages[args.target], args)


def run_stage(mod, args) -> int:
    from hybridfab.benchmarks.harness import run_benchmark, write_reports
    from hybridfab.errors import UserError
    from hybridfab.output import output_dir
    from hybridfab.progress import progress
    from solvers import solvers_for

    stage = mod.STAGE
    t = args.time_limit
    if not (t > 0 and math.isfinite(t)):
        raise UserError(f"--time-limit must be a positive number of seconds, got {t:g}")
    if args.seeds < 1:
        raise UserError(f"--seeds must be at least 1, got {args.seeds}")
    specs = args.instances or (mod.default_instances() if hasattr(mod, "default_instances") else [])
    if not specs:
        raise UserError(f"no instances: give --instances FILE... for stage {stage}")
    instances = mod.load_instances(specs, args)
    output_dir(args.out)   # fail now, not after the runs
    if args.solvers:
        names = [s.strip() for s in args.solvers.split(",") if s.strip()]
    else:
        names = solvers_for(stage, available_only=True)
    if not names:
        raise UserError(f"no solvers for stage {stage}")
    seeds = list(range(args.seeds))
    total = len(instances) * len(names) * len(seeds)
    with progress(f"bench {stage}", total=total) as advance:
        def on_run(row):
            advance(1, description=f"{row['instance']} {row['solver']} s{row['seed']}: {row['status']}")

        rows = run_benchmark(stage, instances, names, time_limit_s=float(t), seeds=seeds,
                             threads=args.threads, on_run=on_run)
    paths = write_reports(stage, rows, args.out, plot=not args.no_plot)
    print(paths["md"].read_text().split("\n\n", 3)[-1].rstrip())
    print()
    for kind, path in paths.items():
        print(f"{kind:>5}: {path}")
    return 0

"""Benchmark studies: a TOML file of instance sets and solvers, swept resumably on this machine
(process pool) or a Dask cluster, reported by ``hybridfab report``.

``hybridfab bench STUDY.toml --out DIR [--executor local|dask] [--scheduler URL]`` lands in
:func:`run_study` (the ``bench`` command hands study files here). From Python::

    from hybridfab.benchmarks.study.sweep import run_sweep
    run_sweep("examples/bench/smoke.toml", "out/smoke")        # DIR/results.jsonl + study.json

Modules: :mod:`.spec` (the file format, strict loading), :mod:`.generators` and ``gen_<stage>``
(built-in instance generators and file loaders), :mod:`.rows` (row planning, keys, solving one
row), :mod:`.executors` (local pool, Dask), :mod:`.store` (JSON lines, Parquet), :mod:`.sweep`.
"""

from __future__ import annotations


def run_study(args, study=None) -> int:
    """CLI adapter: ``args.target`` is the study file (or ``study`` a built one); ``args.out``,
    ``args.executor``, ``args.scheduler``, ``args.workers`` (the last three optional)."""
    from hybridfab.benchmarks.study.sweep import run_sweep
    from hybridfab.errors import UserError

    if getattr(args, "workers", None) is not None and args.workers < 1:
        raise UserError(f"--workers must be at least 1, got {args.workers}")
    executor = getattr(args, "executor", None) or "local"
    summary = run_sweep(study if study is not None else args.target, args.out, executor=executor, scheduler=getattr(args, "scheduler", None),
                        workers=getattr(args, "workers", None), max_rows=getattr(args, "max_rows", None))
    print(f"{summary.planned} rows planned, {summary.skipped} already done, {summary.ran} run "
          f"in {summary.wall_time_s:.1f} s -> {summary.results}")
    if summary.errors:
        print(f"{summary.errors} row(s) ended in error (kept in the results; see the report)")
    if study is None:
        print(f"report: hybridfab report {summary.results.parent} --out {summary.results.parent / 'report'}")
    return 0

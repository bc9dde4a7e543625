"""The shipped benchmark studies: examples/bench/full.toml (all stages, ~10 min on 2 cores), or
examples/bench/smoke.toml with ``--quick`` (under a minute), then their report.

    PYTHONPATH=$PWD python bench/bench_study.py [OUT_DIR] [--quick] [--executor local|dask]

Writes OUT_DIR/study-<name>/results.jsonl (+ study.json, results.parquet) and
OUT_DIR/study-<name>/report/report.{md,html}; prints the sweep's wall time and, per stage and
solver, the status counts, median gap and geometric-mean time. Resumable: a second run only
finishes missing rows (delete the folder for fresh timings). ``HYBRIDFAB_BENCH_QUICK=1`` makes
``bench/run.py`` (``make bench``) run the smoke study.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from hybridfab.benchmarks.study.sweep import run_sweep
from hybridfab.report.bench_analysis import VBS, analyse
from hybridfab.report.bench_report import load_results, write_report

ROOT = Path(__file__).resolve().parents[1]
STUDIES = {"full": ROOT / "examples" / "bench" / "full.toml", "smoke": ROOT / "examples" / "bench" / "smoke.toml",
           "reference": ROOT / "examples" / "bench" / "reference.toml"}


def _pct(g):
    return "-" if g is None else f"{100 * g:.3g}%"


def main(out_dir: Path, quick: bool | None = None, executor: str = "local") -> None:
    if quick is None:
        quick = os.environ.get("HYBRIDFAB_BENCH_QUICK", "") not in ("", "0")
    name = "smoke" if quick else "full"
    sweep_dir = Path(out_dir) / f"study-{name}"
    summary = run_sweep(STUDIES[name], sweep_dir, executor=executor, quiet=True)
    print(f"study {name}: {summary.planned} rows ({summary.skipped} already done, {summary.ran} run, "
          f"{summary.errors} errors) in {summary.wall_time_s:.1f} s wall with executor {executor}")
    paths = write_report(sweep_dir, sweep_dir / "report")
    rows, _, _ = load_results(sweep_dir)
    print(f"{'stage':<11} {'solver':<12} {'runs':>4}  {'statuses':<32} {'solved':>6} {'median gap':>10} "
          f"{'SGM s':>10}")
    for sr in analyse(rows):
        for lab in [*sr.labels, VBS]:
            s = sr.summary(lab)
            counts = ", ".join(f"{v} {k}" for k, v in sorted(s["counts"].items()))
            print(f"{sr.stage:<11} {lab:<12} {s['runs']:>4}  {counts:<32} {s['solved']:>6} "
                  f"{_pct(s['median_gap']):>10} {s['sgm_time_s']:>10.3g}")
    print(f"report: {paths['html']}")


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out_dir", nargs="?", default="out/bench")
    ap.add_argument("--quick", action="store_true", help="the smoke study instead of the full one")
    ap.add_argument("--executor", choices=["local", "dask"], default="local")
    a = ap.parse_args()
    main(Path(a.out_dir), quick=a.quick, executor=a.executor)
    sys.exit(0)

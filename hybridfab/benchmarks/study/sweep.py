"""Run a study: plan its rows, skip the finished ones, run the rest, append as they finish.

``run_sweep(study, out_dir)`` writes ``out_dir/results.jsonl`` (one JSON row per run, appended),
``out_dir/study.json`` (the study's hash, the machine and versions, every run of the sweep) and a
copy of the study file, and at the end ``out_dir/results.parquet`` when pyarrow is installed.
Re-running the same command after an interruption runs only the rows whose key is missing.
"""

from __future__ import annotations

import json
import shutil
import time
from dataclasses import dataclass
from pathlib import Path

from hybridfab.benchmarks.study.environment import environment
from hybridfab.benchmarks.study.executors import EXECUTORS, run_dask, run_local, run_serial
from hybridfab.benchmarks.study.rows import plan_rows
from hybridfab.benchmarks.study.spec import Study, load_study
from hybridfab.benchmarks.study.store import (
    RowWriter,
    finished_keys,
    read_rows,
    results_path,
    write_benchopt_parquet,
    write_parquet,
)
from hybridfab.errors import UserError
from hybridfab.progress import progress

SIDECAR = "study.json"


@dataclass(frozen=True)
class SweepSummary:
    planned: int
    skipped: int
    ran: int
    wall_time_s: float
    errors: int
    results: Path


def _write_sidecar(out: Path, study: Study, executor: str, scheduler: str | None, planned: int) -> None:
    path = out / SIDECAR
    runs = []
    if path.is_file():
        try:
            runs = json.loads(path.read_text()).get("runs", [])
        except ValueError:
            runs = []
    env = environment()
    runs.append({"started": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "executor": executor,
                 "scheduler": scheduler or "", "study_sha256": study.sha256, "planned_rows": planned,
                 **env})
    doc = {"study": study.study.name, "description": study.study.description,
           "study_file": Path(study.path).name if study.path else "", "study_sha256": study.sha256,
           "time_limit_s": {s: study.time_limit_s(s) for s in study.used_stages},
           "threads": {s: study.threads(s) for s in study.used_stages}, "budget": study.study.budget,
           "seeds": {s: list(study.seeds(s)) for s in study.used_stages}, "repetitions": study.study.repetitions,
           **env, "runs": runs}
    path.write_text(json.dumps(doc, indent=1, sort_keys=True))
    if study.path:
        shutil.copyfile(study.path, out / "study.toml")


def run_sweep(study: Study | str | Path, out_dir: str | Path, *, executor: str = "local",
              scheduler: str | None = None, workers: int | None = None, max_rows: int | None = None,
              quiet: bool = False) -> SweepSummary:
    """Run every missing row of ``study``; ``max_rows`` stops after that many new rows."""
    if not isinstance(study, Study):
        study = load_study(study)
    if executor not in EXECUTORS:
        raise UserError(f"unknown executor {executor!r}; known: {', '.join(EXECUTORS)}")
    if scheduler and executor != "dask":
        raise UserError("--scheduler needs --executor dask")
    from hybridfab.output import output_dir

    out = output_dir(out_dir)
    t0 = time.perf_counter()
    tasks = plan_rows(study)
    done = finished_keys(out)
    todo = [t for t in tasks if t.key not in done]
    skipped = len(tasks) - len(todo)
    if max_rows is not None:
        todo = todo[:max(0, max_rows)]
    _write_sidecar(out, study, executor, scheduler, len(tasks))
    threads = max((int(t.options["threads"]) for t in todo), default=1)
    errors = 0
    with RowWriter(out) as writer, progress(f"bench {study.study.name}", len(todo), quiet=quiet) as advance:
        def on_row(row: dict) -> None:
            if row["key"] in done:  # a duplicate (a retried task): keep the first
                return
            nonlocal errors
            done.add(row["key"])
            errors += row.get("status") == "error"
            writer.write(row)
            advance(1)

        if executor == "local":
            run_local(todo, on_row, workers=workers, threads=threads)
        elif executor == "serial":
            run_serial(todo, on_row)
        else:
            run_dask(todo, on_row, scheduler=scheduler, workers=workers, threads=threads)
        ran = writer.count
    rows, _ = read_rows(out)
    write_parquet(rows, out / "results.parquet")
    write_benchopt_parquet(rows, out / "benchopt.parquet")
    return SweepSummary(len(tasks), skipped, ran, time.perf_counter() - t0, errors, results_path(out))

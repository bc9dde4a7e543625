"""Where the rows run: a process pool on this machine, or a Dask cluster.

Both take the planned :class:`~hybridfab.benchmarks.study.rows.Task` list and call ``on_row(row)``
in the calling process as each row finishes (so one writer appends to the results file).
Row content never depends on the executor: a task carries everything it needs (the instance
spec, the options with the seed and thread count) and is rebuilt and solved in the worker.
"""

from __future__ import annotations

import logging
import multiprocessing as mp
import os
from collections.abc import Callable
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool

from hybridfab.benchmarks.study.rows import Task, error_row, run_task
from hybridfab.errors import UserError

EXECUTORS = ("local", "dask", "serial")


def default_workers(threads: int) -> int:
    """Concurrent rows on this machine: cores / threads per row (at least 1)."""
    return max(1, (os.cpu_count() or 1) // max(1, threads))


def _init_worker(threads: int) -> None:
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
        os.environ[var] = str(threads)


def run_serial(tasks: list[Task], on_row: Callable[[dict], None], **_) -> None:
    """Run tasks one after the other in this process (debugging; the single-process reference)."""
    for t in tasks:
        try:
            on_row(run_task(t))
        except Exception as exc:  # an unexpected failure inside run_task itself
            on_row(error_row(t, f"{type(exc).__name__}: {exc}"))


def run_local(tasks: list[Task], on_row: Callable[[dict], None], *, workers: int | None = None,
              threads: int = 1) -> None:
    """Run tasks in a spawned process pool (a worker that dies costs only its own rows)."""
    if not tasks:
        return
    workers = workers or default_workers(threads)
    pending = list(tasks)
    attempts: dict[str, int] = {}
    while pending:
        ctx = mp.get_context("spawn")
        with ProcessPoolExecutor(max_workers=min(workers, len(pending)), mp_context=ctx,
                                 initializer=_init_worker, initargs=(threads,)) as pool:
            futures = {pool.submit(run_task, t): t for t in pending}
            pending = []
            not_done = set(futures)
            broken = False
            while not_done:
                try:
                    done, not_done = wait(not_done, return_when=FIRST_COMPLETED)
                except KeyboardInterrupt:  # keep the rows written so far; drop the queue at once
                    pool.shutdown(wait=False, cancel_futures=True)
                    raise
                for fut in done:
                    task = futures[fut]
                    try:
                        on_row(fut.result())
                    except BrokenProcessPool:
                        broken = True
                        attempts[task.key] = attempts.get(task.key, 0) + 1
                        if attempts[task.key] >= 2:
                            on_row(error_row(task, "the worker process died while solving", "crashed"))
                        else:
                            pending.append(task)
                    except Exception as exc:  # an unexpected failure inside run_task itself
                        on_row(error_row(task, f"{type(exc).__name__}: {exc}"))
            if broken:
                pool.shutdown(wait=False, cancel_futures=True)


def run_dask(tasks: list[Task], on_row: Callable[[dict], None], *, scheduler: str | None = None,
             workers: int | None = None, threads: int = 1) -> None:
    """Run tasks on a Dask cluster: ``scheduler`` (tcp://HOST:8786), or a LocalCluster on loopback.

    Each row is one task; when the workers advertise a ``threads`` resource, a task asks for
    its thread count (so a worker never runs more solver threads than it declared).
    """
    try:
        from dask.distributed import Client, LocalCluster, as_completed
    except ImportError:
        raise UserError("--executor dask needs dask.distributed: pip install 'dask[distributed]'") from None
    if not tasks:
        return
    cluster = None
    try:
        if scheduler:
            try:
                client = Client(scheduler, timeout="20s")
            except (OSError, TimeoutError) as exc:
                raise UserError(f"cannot reach the Dask scheduler {scheduler}: {exc}") from None
        else:
            n = workers or default_workers(threads)
            cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, host="127.0.0.1",
                                   dashboard_address=None, silence_logs=logging.ERROR,
                                   resources={"threads": threads})
            client = Client(cluster)
        with client:
            info = client.scheduler_info().get("workers", {})
            has_threads = any("threads" in (w.get("resources") or {}) for w in info.values())
            futures = {}
            for t in tasks:
                extra = {"resources": {"threads": int(t.options.get("threads", 1))}} if has_threads else {}
                fut = client.submit(run_task, t, key=f"bench-row-{t.key}", pure=False, **extra)
                futures[fut] = t
            for fut in as_completed(futures):
                task = futures[fut]
                try:
                    on_row(fut.result())
                except Exception as exc:  # KilledWorker, a lost connection, ...
                    on_row(error_row(task, f"{type(exc).__name__}: {exc}", "crashed"))
    finally:
        if cluster is not None:
            cluster.close()

"""Run a function in a spawned child process, so that a crash (segfault, abort) inside a
native backend becomes an outcome instead of killing the caller, and a deadline is enforced
by killing the child.

``fn`` and its arguments must be picklable (a module-level function)."""

from __future__ import annotations

import multiprocessing as mp
import signal
import time
import traceback
from dataclasses import dataclass
from typing import Any


@dataclass
class ChildOutcome:
    kind: str          # "ok" | "error" (raised) | "crash" (died) | "timeout" (killed)
    value: Any = None
    message: str = ""
    wall_s: float = 0.0


def _child_main(conn, fn, args, timeout_s):
    # SIGALRM's default action ends the process even inside native code that holds the GIL:
    # the child cannot outlive a parent that was killed before it could kill the child
    if hasattr(signal, "alarm"):
        signal.alarm(int(timeout_s) + 10)
    try:
        conn.send(("ok", fn(*args)))
    except BaseException as exc:  # report everything; the parent decides
        conn.send(("error", f"{type(exc).__name__}: {exc}\n{traceback.format_exc()}"))
    finally:
        conn.close()


def run_in_child(fn, args: tuple, timeout_s: float) -> ChildOutcome:
    """``fn(*args)`` in a fresh process; killed after ``timeout_s`` seconds."""
    ctx = mp.get_context("spawn")
    recv, send = ctx.Pipe(duplex=False)
    proc = ctx.Process(target=_child_main, args=(send, fn, args, timeout_s), daemon=True)
    t0 = time.perf_counter()
    proc.start()
    send.close()
    try:
        if recv.poll(max(0.0, timeout_s)):
            try:
                kind, value = recv.recv()
            except (EOFError, OSError):
                proc.join(5)
                return ChildOutcome("crash", message=f"the child process died (exit code {proc.exitcode})",
                                    wall_s=time.perf_counter() - t0)
            proc.join(5)
            if kind == "ok":
                return ChildOutcome("ok", value=value, wall_s=time.perf_counter() - t0)
            return ChildOutcome("error", message=value, wall_s=time.perf_counter() - t0)
        return ChildOutcome("timeout", message=f"killed after {timeout_s:.3g} s",
                            wall_s=time.perf_counter() - t0)
    finally:
        if proc.is_alive():
            proc.kill()
            proc.join(5)
        recv.close()

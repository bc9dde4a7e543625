"""Progress bars for long work (rich), silent when stderr is not a terminal or quiet is set."""

from __future__ import annotations

import contextlib
import sys


@contextlib.contextmanager
def progress(description: str, total: float | None = None, *, quiet: bool = False):
    """Yield ``advance(n=1, description=None)``; draws a rich bar on a terminal only."""
    if quiet or not sys.stderr.isatty():
        yield lambda n=1, description=None: None
        return
    from rich.progress import (
        BarColumn,
        Progress,
        TaskProgressColumn,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    with Progress(TextColumn("{task.description}"), BarColumn(), TaskProgressColumn(),
                  TimeElapsedColumn(), TimeRemainingColumn(), transient=False) as bar:
        task = bar.add_task(description, total=total)

        def advance(n: float = 1, description: str | None = None):
            kw = {"description": description} if description else {}
            bar.update(task, advance=n, **kw)

        yield advance

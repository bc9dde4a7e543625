"""Solver benchmarks: the generic harness (:mod:`hybridfab.benchmarks.harness`) and one module
per stage that turns command-line instance arguments into harness instances.

A stage module ``hybridfab/benchmarks/<stage>.py`` is discovered by ``hybridfab bench`` when it
defines:

``STAGE``                      the stage name (``"tsp"``, ``"pack"``...)
``DESCRIPTION``                one line for ``--help``
``load_instances(paths, args)``  -> list of :class:`~hybridfab.benchmarks.harness.Instance`
``add_arguments(group)``       optional: stage-specific flags (prefix their help with the stage)
``default_instances()``        optional: instance arguments used when ``--instances`` is omitted

Adding a stage never edits this package's other files.
"""

from __future__ import annotations

import importlib
import pkgutil
from types import ModuleType

#: modules of this package that are not stage modules
NOT_STAGES = {"harness", "plot", "study"}


def stage_modules() -> dict[str, ModuleType]:
    """STAGE -> module, for every stage module of this package."""
    import hybridfab.benchmarks as pkg

    out = {}
    for info in sorted(pkgutil.iter_modules(pkg.__path__), key=lambda i: i.name):
        if info.name.startswith("_") or info.name in NOT_STAGES:
            continue
        mod = importlib.import_module(f"{pkg.__name__}.{info.name}")
        stage = getattr(mod, "STAGE", None)
        if stage:
            out[stage] = mod
    return out

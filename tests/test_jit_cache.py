"""Compiled kernels never crash an import when numba cannot write its cache.

A service user with a read-only install and no writable HOME leaves numba no cache folder:
``numba.njit(cache=True)`` then raises at import time. The project's ``njit`` falls back to a
private temporary folder, then to no cache. Both are exercised here in a fresh interpreter,
with the source folder's ``__pycache__`` blocked (a regular file of that name) and HOME,
XDG_CACHE_HOME under a regular file; for the last step the temporary folder is taken as
unwritable too (as root every real folder is writable, so that step is simulated).
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np

KERNEL = '''
from formulations._jit import njit

@njit
def double(x):
    return 2 * x
'''

PLAIN = '''
import numba

@numba.njit(cache=True)
def double(x):
    return 2 * x
'''

REPO = Path(__file__).resolve().parents[1]


def _run(tmp_path: Path, source: str, tmpdir_ok: bool) -> subprocess.CompletedProcess:
    prelude = "" if tmpdir_ok else "import formulations._jit as j; j._FALLBACK.append(None); "
    mod = tmp_path / "mod"
    mod.mkdir(exist_ok=True)
    (mod / "__pycache__").write_text("not a folder")  # numba's in-tree cache cannot be made
    (mod / "kern.py").write_text(source)
    blocker = tmp_path / "blocker"
    blocker.write_text("a file, so nothing can be created below it")
    tmp = tmp_path / "tmp"
    tmp.mkdir(exist_ok=True)
    env = {k: v for k, v in os.environ.items() if not k.startswith("NUMBA_")}
    env.update(HOME=str(blocker / "home"), XDG_CACHE_HOME=str(blocker / "cache"),
               TMPDIR=str(tmp), PYTHONDONTWRITEBYTECODE="1",
               PYTHONPATH=os.pathsep.join([str(mod), str(REPO)]))
    code = prelude + "import kern, numba; print(kern.double(21), numba.config.CACHE_DIR or '-')"
    return subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                          timeout=120)


def test_plain_numba_cache_crashes_in_this_setup(tmp_path):
    """The control: the setup below really leaves numba's own locators nowhere to write."""
    r = _run(tmp_path, PLAIN, tmpdir_ok=True)
    assert r.returncode != 0
    assert "cannot cache function" in r.stderr


def test_falls_back_to_a_private_temporary_cache(tmp_path):
    r = _run(tmp_path, KERNEL, tmpdir_ok=True)
    assert r.returncode == 0, r.stderr
    value, cache_dir = r.stdout.split()
    assert value == "42"
    assert Path(cache_dir).parent == tmp_path / "tmp"
    assert list(Path(cache_dir).rglob("*.nbi")), "the kernel was cached in the fallback folder"


def test_compiles_without_a_cache_when_nothing_is_writable(tmp_path):
    r = _run(tmp_path, KERNEL, tmpdir_ok=False)
    assert r.returncode == 0, r.stderr
    assert r.stdout.split() == ["42", "-"]


def _kernel_modules() -> list[str]:
    """Every project module that defines numba kernels (they all import formulations._jit)."""
    mods = []
    for pkg in ("formulations", "solvers", "hybridfab"):
        for path in (REPO / pkg).rglob("*.py"):
            text = path.read_text()
            if path.name != "_jit.py" and "formulations._jit import njit" in text:
                mods.append(".".join(path.relative_to(REPO).with_suffix("").parts))
    return sorted(mods)


def test_every_kernel_goes_through_the_fallback_decorator():
    offenders = []
    for pkg in ("formulations", "solvers", "hybridfab"):
        for path in (REPO / pkg).rglob("*.py"):
            if path.name == "_jit.py":
                continue
            if re.search(r"^\s*(import numba|from numba)", path.read_text(), re.M):
                offenders.append(str(path.relative_to(REPO)))
    assert not offenders, f"use formulations._jit.njit, not numba directly: {offenders}"
    assert len(_kernel_modules()) >= 3


def _signatures() -> dict[str, int]:
    import importlib

    import numba

    out = {}
    for name in _kernel_modules():
        for attr, obj in vars(importlib.import_module(name)).items():
            if isinstance(obj, numba.core.registry.CPUDispatcher):
                out[f"{name}.{attr}"] = len(obj.signatures)
    return out


def test_warmup_compiles_what_real_calls_use():
    """`hybridfab warmup` (run by make after the install) leaves nothing to compile on first
    use: after it, a real two_opt solve, the plan's tour evaluator, a G-code estimate (and its
    parse), a path written as G-code, an orientation and a verification add no compiled signature
    to any kernel."""
    from formulations.tsp import TourProblem
    from formulations.tsp.fast import shortest_tour
    from hybridfab.commands.warmup import steps
    from hybridfab.gcode.estimate import estimate_file
    from solvers import SolveOptions, get_solver

    for _, step in steps():
        step()
    before = _signatures()
    rng = np.random.default_rng(3)
    get_solver("tsp", "two_opt").solve(TourProblem(points=rng.random((60, 2)) * 100),
                                       SolveOptions(time_limit_s=0.5, seed=1))
    get_solver("tsp", "two_opt").solve(TourProblem(points=rng.random((30, 2)) * 100, closed=False),
                                       SolveOptions(time_limit_s=0.5, seed=1))
    for n in (6, 11, 40):
        shortest_tour(rng.random((n, n)) * 10, closed=False, start=0)
        shortest_tour(rng.random((n, n)) * 10)
    for path in sorted((REPO / "tests" / "data" / "gcode").glob("*.gcode"))[:3]:
        estimate_file(path)
    from hybridfab.gcode.writer import GCodeEmitter
    from hybridfab.machine import load_machine
    from hybridfab.toolpath import Path
    from hybridfab.toolpath.features import Feature

    for relative_e in (True, False):     # the compiled path writer, as a plan's writer calls it
        em = GCodeEmitter(load_machine("desktop"), relative_e=relative_e)
        em.path(Path(np.array([[0.0, 0, 0.2], [10, 0, 0.2], [10, 10, 0.2]]), [0.3, 0.3], 30.0, Feature.PERIMETER,
                     0.45, 0.2))
    import trimesh

    from hybridfab.additive.orient import orient_part
    from hybridfab.config.job import OrientSection

    orient_part(trimesh.creation.cylinder(radius=8.0, height=30.0, sections=24), "auto", OrientSection())
    from hybridfab.gcode.verify import verify_file
    from hybridfab.machine import load_machine

    for path in sorted((REPO / "tests" / "data" / "gcode").glob("prusa_*.gcode"))[:2]:
        verify_file(path, load_machine("desktop"))
    after = _signatures()
    new = {k: after[k] - before.get(k, 0) for k in after if after[k] != before.get(k, 0)}
    assert not new, f"compiled on first use, after the warm-up: {new}"

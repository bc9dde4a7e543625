"""The committed lock file is current: it pins, with hashes, a version of every dependency that
pyproject.toml asks for (its runtime dependencies and the test extra). `make lock` rewrites it."""

from __future__ import annotations

import re
import tomllib
from pathlib import Path

from packaging.markers import default_environment
from packaging.requirements import Requirement
from packaging.utils import canonicalize_name

ROOT = Path(__file__).resolve().parents[1]


def _pins() -> dict[str, list[tuple[str, str]]]:
    """name -> [(version, marker text)] for every pin of the lock (a universal lock may pin a
    package once per platform)."""
    text = (ROOT / "requirements.txt").read_text()
    pins: dict[str, list[tuple[str, str]]] = {}
    for block in re.split(r"\n(?=\S)", text):
        m = re.match(r"([A-Za-z0-9_.\-]+)==([^\s;\\]+)\s*(?:;\s*([^\\\n]+))?", block)
        if not m:
            continue
        assert "--hash=sha256:" in block, f"{m.group(1)} is pinned without a hash"
        pins.setdefault(canonicalize_name(m.group(1)), []).append((m.group(2), (m.group(3) or "").strip()))
    return pins


def _requirements() -> list[Requirement]:
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    return [Requirement(r) for r in project["dependencies"] + project["optional-dependencies"]["test"]]


def test_lock_pins_every_dependency_within_its_range():
    pins = _pins()
    env = default_environment() | {"python_version": "3.11", "python_full_version": "3.11.7"}
    stale = []
    for req in _requirements():
        if req.marker is not None and not req.marker.evaluate(env):
            continue
        versions = [v for v, _ in pins.get(canonicalize_name(req.name), [])]
        if not versions:
            stale.append(f"{req.name} is not in the lock")
        elif not any(req.specifier.contains(v, prereleases=True) for v in versions):
            stale.append(f"{req} but the lock pins {', '.join(versions)}")
    assert not stale, "requirements.txt is stale (run `make lock`): " + "; ".join(stale)


def test_makefile_installs_from_the_lock_with_hashes():
    makefile = (ROOT / "Makefile").read_text()
    assert "--require-hashes -r $(LOCK)" in makefile
    assert "LOCK   := requirements.txt" in makefile


def test_lock_was_written_from_this_pyproject():
    """`make lock` records the sha256 of the pyproject.toml it read on the lock's first line: a
    pyproject.toml edited since (dependencies, extras, tool settings) needs `make lock` again."""
    import hashlib

    first = (ROOT / "requirements.txt").read_text().splitlines()[0]
    digest = hashlib.sha256((ROOT / "pyproject.toml").read_bytes()).hexdigest()
    assert first == f"# written from pyproject.toml sha256 {digest}", (
        "requirements.txt was written from another pyproject.toml: run `make lock`")

"""The documentation: generated pages are current, runnable blocks run, relative links resolve.

A fenced block right after a line ``<!-- runnable -->`` is run: ``python`` blocks with this
interpreter, ``sh`` blocks with bash (the interpreter's folder first on PATH, so ``hybridfab`` is
this checkout's; ``$TMPDIR`` is a fresh folder for outputs), both from the repository root.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PAGES = sorted([ROOT / "README.md", *(ROOT / "docs").rglob("*.md")])
BLOCK = re.compile(r"^<!-- runnable -->\n```(python|sh)\n(.*?)^```", re.M | re.S)
LINK = re.compile(r"\]\(([^)#\s]+)(#[^)]*)?\)")


def runnable_blocks():
    out = []
    for page in PAGES:
        text = page.read_text()
        for m in BLOCK.finditer(text):
            line = text.count("\n", 0, m.start()) + 2
            out.append(pytest.param(m.group(1), m.group(2), id=f"{page.relative_to(ROOT)}:{line}"))
    return out


BLOCKS = runnable_blocks()


def test_there_are_runnable_blocks_in_every_kind():
    kinds = {p.values[0] for p in BLOCKS}
    assert kinds == {"python", "sh"} and len(BLOCKS) >= 6, [p.id for p in BLOCKS]


@pytest.mark.parametrize("lang, code", BLOCKS)
def test_runnable_block_runs(lang, code, tmp_path):
    env = {**os.environ, "PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""),
           "PATH": str(Path(sys.executable).parent) + os.pathsep + os.environ.get("PATH", ""),
           "TMPDIR": str(tmp_path), "MPLBACKEND": "Agg"}
    cmd = [sys.executable, "-c", code] if lang == "python" else ["bash", "-euo", "pipefail", "-c", code]
    r = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, f"exit {r.returncode}\n{r.stdout[-2000:]}\n{r.stderr[-3000:]}"


@pytest.mark.parametrize("page", PAGES, ids=lambda p: str(p.relative_to(ROOT)))
def test_relative_links_resolve(page):
    missing = []
    for m in LINK.finditer(page.read_text()):
        target = m.group(1)
        if re.match(r"[a-z]+:", target):
            continue
        if not (page.parent / target).exists():
            missing.append(target)
    assert not missing, f"{page.relative_to(ROOT)} links to missing files: {missing}"


def test_every_docs_page_is_reachable_from_the_index():
    index = (ROOT / "docs" / "index.md").read_text()
    linked = {(ROOT / "docs" / m.group(1)).resolve() for m in LINK.finditer(index)}
    pages = {p.resolve() for p in (ROOT / "docs").rglob("*.md")} - {(ROOT / "docs" / "index.md").resolve()}
    assert not sorted(str(p.relative_to(ROOT)) for p in pages - linked)


def test_generated_reference_pages_are_current():
    from hybridfab.docgen import PAGES as GEN
    from hybridfab.docgen import pages

    for key, text in pages().items():
        assert GEN[key].read_text() == text, (f"{GEN[key].relative_to(ROOT)} is out of date: "
                                              "run python -m hybridfab.docgen")


def test_cli_reference_covers_every_command_and_option():
    from hybridfab.cli import build_parser
    from hybridfab.docgen import _subparsers

    page = (ROOT / "docs" / "reference" / "cli.md").read_text()
    for name, p in _subparsers(build_parser()).items():
        assert f"\n## {name}\n" in page
        for a in p._actions:
            for opt in a.option_strings:
                if opt not in ("-h", "--help"):
                    assert f"`{opt}`" in page, (name, opt)


def test_solvers_markdown_lists_every_registered_solver(capsys):
    from hybridfab.cli import main
    from solvers import describe_all

    assert main(["solvers", "--markdown"]) == 0
    out = capsys.readouterr().out
    for r in describe_all():
        assert f"| {r['stage']} | `{r['name']}` |" in out
    assert main(["solvers", "--markdown", "--stage", "tsp"]) == 0
    rows = [ln for ln in capsys.readouterr().out.splitlines() if ln.startswith("| tsp |")]
    assert len(rows) == len([r for r in describe_all() if r["stage"] == "tsp"])

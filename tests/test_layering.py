"""formulations <- solvers <- hybridfab: imports go downward only (also an import-linter
contract in pyproject.toml; this test reads every import statement with ast)."""

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
FORBIDDEN = {"formulations": {"solvers", "hybridfab"}, "solvers": {"hybridfab"}}


def _imports(path: Path):
    tree = ast.parse(path.read_text(), filename=str(path))
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                yield node.lineno, a.name.split(".")[0]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            yield node.lineno, node.module.split(".")[0]


@pytest.mark.parametrize("package", sorted(FORBIDDEN))
def test_no_upward_imports(package):
    bad = []
    for path in sorted((ROOT / package).rglob("*.py")):
        for line, top in _imports(path):
            if top in FORBIDDEN[package]:
                bad.append(f"{path.relative_to(ROOT)}:{line} imports {top}")
    assert not bad, "\n".join(bad)


def test_the_checker_sees_an_upward_import(tmp_path):
    f = tmp_path / "x.py"
    f.write_text("import os\nfrom hybridfab.cli import main\n")
    assert (2, "hybridfab") in list(_imports(f))


def test_import_linter_contracts_hold(tmp_path, monkeypatch, capsys):
    """Both contracts of pyproject.toml: the three packages, and the layers inside hybridfab
    (entry points > driver > additive | subtractive | dnc > gcode > shared domain data)."""
    cli = pytest.importorskip("importlinter.cli", reason="import-linter (a test dependency) is not installed")
    monkeypatch.chdir(ROOT)
    monkeypatch.syspath_prepend(str(ROOT))
    code = cli.lint_imports(config_filename=str(ROOT / "pyproject.toml"), cache_dir=str(tmp_path), no_logo=True)
    out = capsys.readouterr().out
    assert "inside hybridfab" in out and "0 broken" in out, out
    assert code == 0, out

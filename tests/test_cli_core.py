"""The command line's shared behaviour: discovery, one-line errors, exit codes."""

import json
import subprocess
import sys

from hybridfab.cli import main


def test_solvers_json(capsys):
    assert main(["solvers", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert isinstance(rows, list)
    for r in rows:
        assert r["kind"] in ("exact", "heuristic") and isinstance(r["available"], bool)


def test_no_command_is_usage_error(capsys):
    assert main([]) == 2


def test_module_entry_point():
    out = subprocess.run([sys.executable, "-m", "hybridfab", "--version"], capture_output=True,
                         text=True, check=True)
    assert out.stdout.startswith("hybridfab ")

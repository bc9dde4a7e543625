"""``--out`` folders: one that cannot be written into fails before any work with one line and
exit code 2 (no PermissionError traceback), and a failed run leaves no empty folder behind.

The tests run as root, which ignores permission bits: a folder is made unwritable with chmod and
``os.access`` answers as a regular user would (the check the code makes for a non-root user).
"""

from __future__ import annotations

import os
import time
from pathlib import Path

import pytest

from hybridfab.cli import main

ROOT = Path(__file__).resolve().parents[1]
EX = ROOT / "examples"
CARVE = ["carve", "--mesh", f"{EX}/carve/dome.stl", "--image", f"{EX}/carve/logo.png"]


@pytest.fixture
def locked(tmp_path, monkeypatch):
    d = tmp_path / "locked"
    d.mkdir()
    d.chmod(0o555)
    real = os.access

    def access(path, mode, *a, **k):      # as a non-root user would be answered
        if Path(path).resolve() == d.resolve() and mode & os.W_OK:
            return False
        return real(path, mode, *a, **k)

    monkeypatch.setattr(os, "access", access)
    yield d
    d.chmod(0o755)


@pytest.mark.parametrize("argv", [
    ["layout", f"{EX}/layout/two_towers.toml"],
    ["plan", f"{EX}/layout/two_towers.toml"],
    [*CARVE],
    ["bench", "tsp", "--instances", "random:5"],
    ["resequence", f"{ROOT}/tests/data/gcode/prusa_two_objects.gcode"],
], ids=["layout", "plan", "carve", "bench", "resequence"])
def test_an_unwritable_out_folder_fails_at_once(argv, locked, capsys):
    t = time.perf_counter()
    assert main([*argv, "--out", str(locked)]) == 2
    assert time.perf_counter() - t < 10         # before the work (plan used to fail only after it, ~9 s)
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "cannot write into output folder" in err[0] and "permission denied" in err[0]
    assert list(locked.iterdir()) == []


def test_a_failed_run_leaves_no_empty_out_folder(tmp_path, capsys):
    job = tmp_path / "job.toml"
    job.write_text('machine = "desktop"\n[[parts]]\nmesh = "missing.stl"\n')
    out = tmp_path / "new" / "out"
    assert main(["resequence", str(tmp_path / "nope.gcode"), "--out", str(out)]) == 2
    assert not (tmp_path / "new").exists()
    existing = tmp_path / "existing"
    existing.mkdir()
    assert main(["resequence", str(tmp_path / "nope.gcode"), "--out", str(existing)]) == 2
    assert existing.is_dir()                    # a folder the user had is never removed
    assert "not found" in capsys.readouterr().err


def test_only_empty_folders_of_this_command_are_removed(tmp_path):
    from hybridfab.output import forget_created_dirs, output_dir, remove_created_dirs

    forget_created_dirs()
    kept = output_dir(tmp_path / "a" / "b")
    (kept / "result.json").write_text("{}")          # a failed run keeps what it wrote
    empty = output_dir(tmp_path / "c" / "d")
    remove_created_dirs()
    assert (kept / "result.json").is_file() and not (tmp_path / "c").exists()
    done = output_dir(tmp_path / "e")
    forget_created_dirs()                              # the next command starts
    remove_created_dirs()
    assert done.is_dir() and not empty.exists()

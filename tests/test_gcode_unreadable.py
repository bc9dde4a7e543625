"""Lines the G-code model cannot read, or does not understand, are never passed over silently.

A command the parser cannot read fully (``G1 X300.0.1``) is one a controller may run anyway
(Marlin reads it as X300): ``verify`` fails on it, ``stream`` refuses the file before sending
anything, ``resequence`` refuses it. A command read but not modelled (``M999``) is named in the
verdict ("NOT CHECKED") and in ``stream --dry-run``; ``resequence`` refuses rather than drop it.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from hybridfab.cli import main
from hybridfab.gcode.parser import parse_gcode

ROOT = Path(__file__).resolve().parents[1]
TWO = ROOT / "tests" / "data" / "gcode" / "prusa_two_objects.gcode"

BASE = ["G21", "G90", "M83", "G28", "G1 Z0.2 F600", "G1 X50 Y50 F3000", "G1 X60 Y50 E0.5", "{odd}",
        "G1 X70 Y60 E0.5"]


def _file(tmp_path: Path, odd: str) -> Path:
    f = tmp_path / "job.gcode"
    f.write_text("\n".join(BASE).format(odd=odd) + "\n")
    return f


def _run(argv) -> int:
    try:
        return main([str(a) for a in argv])
    except SystemExit as exc:
        return exc.code


@pytest.mark.parametrize("odd", ["G1 X300.0.1 Y10 E5", "G1 X1.2.3", "G1 X", "G2 X10 Y10", "G4 S1.2.3", "G1 Xinf",
                                 "G1 X1 E-nan", "G92 Xinf", "G2 X10 Y10 I1e999 J0"])
def test_parser_marks_what_it_cannot_read(odd):
    p = parse_gcode("\n".join(BASE).format(odd=odd))
    assert [w.line for w in p.unreadable] == [8]
    assert p.not_modelled == []


def test_unknown_commands_are_not_modelled_not_unreadable():
    p = parse_gcode("\n".join(BASE).format(odd="M999"))
    assert p.unreadable == [] and [w.line for w in p.not_modelled] == [8]


@pytest.mark.parametrize("odd", ["G1 X300.0.1 Y10 E5", "G1 X1.2.3"])
def test_verify_fails_on_an_unreadable_line(odd, tmp_path, capsys):
    assert _run(["verify", _file(tmp_path, odd)]) == 1
    out = capsys.readouterr().out
    assert "line 8: unreadable" in out and "FAILED" in out and "OK" not in out


def test_verify_of_the_clean_line_still_fails_outside_the_bed(tmp_path, capsys):
    assert _run(["verify", _file(tmp_path, "G1 X300 Y10 E5")]) == 1
    assert "outside_bed" in capsys.readouterr().out


def test_verify_names_the_lines_it_did_not_check(tmp_path, capsys):
    assert _run(["verify", _file(tmp_path, "M999\nG77 X1")]) == 0
    out = capsys.readouterr().out
    assert "NOT CHECKED: 2 line(s) not understood" in out and "line(s) 8, 9" in out


def test_verify_json_lists_the_unchecked_lines(tmp_path, capsys):
    import json

    assert _run(["verify", _file(tmp_path, "M999"), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["not_checked_lines"] == [8]


@pytest.mark.parametrize("dry", [True, False])
def test_stream_refuses_an_unreadable_line_before_sending(dry, tmp_path, capsys):
    f = _file(tmp_path, "G1 X300.0.1 Y10 E5")
    argv = ["stream", f, "--dry-run"] if dry else ["stream", f, "--port", "socket://127.0.0.1:9"]
    assert _run(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "line 8 cannot be read" in err[0]
    assert not Path(str(f) + ".dnc.json").exists()


def test_stream_dry_run_lists_lines_not_understood(tmp_path, capsys):
    assert _run(["stream", _file(tmp_path, "M999"), "--dry-run"]) == 0
    out = capsys.readouterr().out
    assert "1 line(s) not understood by the G-code model, sent as written: line 8" in out


def _two_objects_with(tmp_path: Path, odd: str) -> Path:
    lines = TWO.read_text().splitlines()
    lines.insert(271, odd)      # inside the first object's layers
    f = tmp_path / "two.gcode"
    f.write_text("\n".join(lines) + "\n")
    return f


@pytest.mark.parametrize("odd, phrase", [("G1 X128.0.1 Y97.7 E2.6", "line 272 cannot be read"),
                                          ("M999", "resequencing would drop them")])
def test_resequence_refuses_what_it_would_drop(odd, phrase, tmp_path, capsys):
    out = tmp_path / "out"
    assert _run(["resequence", _two_objects_with(tmp_path, odd), "--out", out, "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and phrase in err[0] and "272" in err[0]

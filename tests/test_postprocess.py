"""`hybridfab postprocess`: the slicers' post-processing contract, end to end with PrusaSlicer.

PrusaSlicer runs each post-processing line as a shell command with the G-code path appended,
the settings in SLIC3R_* variables; the file must be rewritten in place and the exit code is 0
unless something is really wrong (a non-zero code aborts the export).
"""

from __future__ import annotations

import os
import re
import shlex
import shutil
import stat
import subprocess
import sys
from pathlib import Path

import pytest
import trimesh

from hybridfab.additive.postprocess import (
    NotImprovable,
    machine_from_slicer,
    parse_bed_shape,
    postprocess_file,
)
from hybridfab.cli import main
from hybridfab.gcode.moves import Kind
from hybridfab.gcode.parser import parse_file
from hybridfab.machine import load_machine

DATA = Path(__file__).parent / "data" / "gcode"
ROOT = Path(__file__).resolve().parents[1]
PRUSA = shutil.which("prusa-slicer")
ENV = {"SLIC3R_BED_SHAPE": "0x0,200x0,200x200,0x200", "SLIC3R_EXTRUDER_CLEARANCE_RADIUS": "20",
       "SLIC3R_EXTRUDER_CLEARANCE_HEIGHT": "20"}


def extruded(path) -> float:
    m = parse_file(path).moves
    return float(m.de[(m.kind == Kind.PRINT) & (m.de > 0)].sum())


def transitions(path) -> int:
    from hybridfab.gcode.estimate import estimate_file

    return estimate_file(path, load_machine("desktop")).transitions


def test_bed_shape_and_clearances_come_from_the_slicer():
    assert parse_bed_shape("0x0,250x0,250x210,0x210") == (250.0, 210.0)
    with pytest.raises(NotImprovable, match="not a rectangle"):
        parse_bed_shape("0x0,100x0,100x100,50x150,0x100")
    with pytest.raises(NotImprovable, match="0x0"):
        parse_bed_shape("-5x-5,200x-5,200x200,-5x200")
    base = load_machine("desktop")
    m, used, moves = machine_from_slicer(base, {**ENV, "SLIC3R_EXTRUDER_CLEARANCE_RADIUS": "35",
                                                "SLIC3R_EXTRUDER_CLEARANCE_HEIGHT": "12",
                                                "SLIC3R_GCODE_FLAVOR": "klipper",
                                                "SLIC3R_MAX_PRINT_HEIGHT": "180",
                                                "SLIC3R_RETRACT_LENGTH": "0.6,0.6"})
    assert (m.bed.x_mm, m.bed.y_mm, m.bed.z_mm) == (200, 200, 180)
    assert m.limits[0][1] == 200 and m.limits[2][1] == 180
    assert m.gantry_clearance_mm == 12
    ext = [b for b in m.head.boxes if not b.spans_x]
    assert [(b.x_min_mm, b.x_max_mm, b.y_min_mm, b.y_max_mm) for b in ext] == [(-35, 35, -35, 35)]
    assert m.gcode.flavor == "klipper" and moves == {"retract_mm": 0.6}
    assert any("clearance radius 35" in u for u in used)
    # nothing in the environment: the profile as it is
    same, used, moves = machine_from_slicer(base, {})
    assert same == base and used == [] and moves == {}


def test_one_part_is_left_unchanged_with_exit_0(tmp_path, capsys):
    f = tmp_path / "pawn.gcode.pp"
    shutil.copy(DATA / "prusa_pawn_estimate.gcode", f)
    before = f.read_bytes()
    assert main(["postprocess", str(f)]) == 0
    assert f.read_bytes() == before
    assert "left unchanged: 1 printed part" in capsys.readouterr().err


def test_parts_too_close_are_left_unchanged_and_say_why(tmp_path, capsys):
    f = tmp_path / "two.gcode.pp"
    shutil.copy(DATA / "prusa_two_objects.gcode", f)
    before = f.read_bytes()
    out = postprocess_file(f, load_machine("desktop"), strategy="band", env={})
    assert not out.changed and f.read_bytes() == before
    assert "left unchanged" in out.message and "too close" in out.message


@pytest.mark.parametrize("args, needle", [
    (["postprocess", "/nonexistent/x.gcode.pp"], "not found"),
    (["postprocess", "--machine", "nosuch", "x.gcode"], "nosuch"),
])
def test_real_errors_exit_non_zero_with_one_line(args, needle, capsys):
    assert main(args) == 2
    err = capsys.readouterr().err.strip()
    assert needle in err and len(err.splitlines()) == 1


def test_rewrite_is_atomic_and_keeps_extrusion_and_labels(tmp_path):
    f = tmp_path / "plate.gcode.pp"
    _plate_gcode(f)
    os.chmod(f, 0o640)
    ino, e0 = f.stat().st_ino, extruded(f)
    out = postprocess_file(f, load_machine("desktop"), env=ENV)
    assert out.changed, out.message
    assert f.stat().st_ino != ino                       # a new file renamed over the old one
    assert stat.S_IMODE(f.stat().st_mode) == 0o640
    assert [p.name for p in tmp_path.iterdir()] == ["plate.gcode.pp"]   # no temporary left
    text = f.read_text()
    assert text.startswith("; hybridfab postprocess: ")
    assert "; verifier: OK" in text and "no violation" in text
    assert abs(extruded(f) - e0) < 1e-3
    assert out.numbers["transitions_after"] < out.numbers["transitions_before"]
    # labels of both parts and the slicer's start code and config footer survive
    for name in ("a.stl", "b.stl"):
        assert f"; printing object {name}" in text and f'A"{name}' in text
    assert "; prusaslicer_config = end" in text and "M109" in text
    # labels open and close in pairs, never nested (the slicer's own closing label is not kept)
    depth = 0
    for ln in text.splitlines():
        if ln.startswith("; printing object"):
            depth += 1
        elif ln.startswith("; stop printing object"):
            depth -= 1
        assert depth in (0, 1), ln
    assert depth == 0


def test_progress_lines_are_retimed_for_the_new_order(tmp_path):
    """PrusaSlicer's M73 progress lines travel with their blocks; after re-ordering they are
    recomputed, so the printer's percentage only goes up and the time left only goes down."""
    f = tmp_path / "plate.gcode.pp"
    _plate_gcode(f, "--remaining-times", "--gcode-flavor", "marlin2")
    n0 = sum(ln.startswith("M73") for ln in f.read_text().splitlines())
    out = postprocess_file(f, load_machine("desktop"), env=ENV)
    assert out.changed, out.message
    rows = [re.match(r"M73 P(\d+) R(\d+)$", ln) for ln in f.read_text().splitlines() if ln.startswith("M73 P")]
    assert n0 > 20 and all(rows)
    pct = [int(m.group(1)) for m in rows]
    left = [int(m.group(2)) for m in rows]
    assert pct == sorted(pct) and pct[0] == 0 and pct[-1] == 100
    assert left == sorted(left, reverse=True) and left[-1] == 0
    assert f"; progress (M73): {n0} lines re-timed" in f.read_text()


def _active_state_at_layers(text: str) -> dict:
    """{(part, layer): (hotend, bed)} in effect at the first extrusion of each block."""
    hot = bed = block = None
    out = {}
    for ln in text.splitlines():
        m = re.match(r"(M104|M109|M140|M190) S([0-9.]+)", ln)
        if m:
            if m.group(1) in ("M104", "M109"):
                hot = float(m.group(2))
            else:
                bed = float(m.group(2))
        m = re.match(r"; part (\S+) layer (\d+)/", ln)
        if m:
            block = (m.group(1), int(m.group(2)))
        elif block is not None and re.match(r"G1 X\S+ Y\S+ E", ln):
            out[block] = (hot, bed)
            block = None
    return out


def test_first_layer_temperatures_follow_every_part(tmp_path):
    """PrusaSlicer sets the first-layer temperatures in the start code and the others at layer 2;
    a part printed after another one finished must get its first-layer temperatures back."""
    f = tmp_path / "plate.gcode.pp"
    _plate_gcode(f, "--first-layer-temperature", "215", "--temperature", "205",
                 "--first-layer-bed-temperature", "65", "--bed-temperature", "60")
    out = postprocess_file(f, load_machine("desktop"), env=ENV)
    assert out.changed, out.message
    states = _active_state_at_layers(f.read_text())
    for part in ("a.stl", "b.stl"):
        assert states[(part, 1)] == (215.0, 65.0), part
        assert states[(part, 2)] == (205.0, 60.0), part
    # heating back up waits; cooling down does not
    assert "M109 S215 ; this layer's temperature" in f.read_text()


def _stls(folder: Path) -> list[Path]:
    """A 10 mm box at (60, 60) and a Ø 8 mm cylinder at (150, 120), 3 mm tall."""
    out = []
    for name, mesh, (x, y) in (("a.stl", trimesh.creation.box((10, 10, 3)), (60, 60)),
                               ("b.stl", trimesh.creation.cylinder(radius=4, height=3, sections=48), (150, 120))):
        mesh.apply_translation((x, y, 1.5))
        out.append(folder / name)
        mesh.export(out[-1])
    return out


def _plate_gcode(f: Path, *extra: str) -> None:
    """The end-to-end test's plate, sliced by PrusaSlicer (the fixtures' parts are too close for
    bands, so there is no stored plate to fall back on)."""
    if PRUSA:
        stls = _stls(f.parent)
        subprocess.run([PRUSA, "--export-gcode", "--merge", "--dont-arrange", "--gcode-label-objects", *extra,
                        *map(str, stls),
                        "--output", str(f)], check=True, capture_output=True, timeout=120)
        for s in stls:
            s.unlink()
        return
    pytest.skip("prusa-slicer is not installed: no test plate with parts far enough apart")


def _export(tmp_path: Path, plate: Path, out: Path, post: str | None, *extra: str):
    cmd = [PRUSA, "--export-gcode", "--dont-arrange", "--gcode-label-objects", *extra]
    if post is not None:
        cmd += ["--post-process", post]
    env = {**os.environ, "PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    return subprocess.run([*cmd, str(plate), "--output", str(out)], capture_output=True, text=True,
                          timeout=300, env=env, cwd=tmp_path)


@pytest.mark.backend
@pytest.mark.slow
def test_prusaslicer_export_with_postprocess_end_to_end(tmp_path):
    if PRUSA is None:
        pytest.skip("prusa-slicer is not installed (Debian package prusa-slicer)")
    stls = _stls(tmp_path)
    plate = tmp_path / "plate.3mf"
    subprocess.run([PRUSA, "--export-3mf", "--merge", "--dont-arrange", *map(str, stls), "--output", str(plate)],
                   check=True, capture_output=True, timeout=120)
    plain, post = tmp_path / "plain.gcode", tmp_path / "post.gcode"
    r = _export(tmp_path, plate, plain, None)
    assert r.returncode == 0, r.stderr
    line = f"{shlex.quote(sys.executable)} -m hybridfab postprocess --machine desktop --strategy auto --check-cancel 2"
    r = _export(tmp_path, plate, post, line)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    text = post.read_text()
    # PrusaSlicer's command line exits 0 even when the script fails: its log says so
    assert text.startswith("; hybridfab postprocess: "), r.stdout[-3000:] + r.stderr[-3000:]
    assert "; verifier: OK" in text
    assert "settings from the slicer: bed 200 x 200 mm" in text      # PrusaSlicer's default bed
    assert "; cancel-object check: 3 sets of up to 2 parts cancelled, the rest verified each time" in text
    assert abs(extruded(post) - extruded(plain)) < 1e-3
    assert transitions(post) < transitions(plain)
    first = text.splitlines()[0]
    assert "plan (auto: " in first and (": band " in first or ": sequential " in first), first
    # the independent verifier, run again on the written file, finds nothing
    assert main(["verify", str(post), "--machine", "desktop"]) == 0


@pytest.mark.backend
@pytest.mark.slow
def test_prusaslicer_export_left_unchanged_when_the_head_is_too_big(tmp_path):
    """A clearance radius of 90 mm makes bands and sequential impossible on this plate: the export
    goes on with the slicer's own file, byte for byte (a wrapper keeps a copy of what the script
    was given: PrusaSlicer's output differs slightly from one run to the next)."""
    if PRUSA is None:
        pytest.skip("prusa-slicer is not installed (Debian package prusa-slicer)")
    stls = _stls(tmp_path)
    wrap = tmp_path / "wrap.py"
    wrap.write_text("import shutil, subprocess, sys\n"
                    "shutil.copy(sys.argv[-1], sys.argv[-1] + '.given')\n"
                    "r = subprocess.run([sys.executable, '-m', 'hybridfab', 'postprocess', sys.argv[-1]],\n"
                    "                   capture_output=True, text=True)\n"
                    "open(sys.argv[-1] + '.stderr', 'w').write(r.stderr)\n"
                    "sys.exit(r.returncode)\n")
    post = tmp_path / "post.gcode"
    line = f"{shlex.quote(sys.executable)} {shlex.quote(str(wrap))}"
    r = _export(tmp_path, stls[0], post, line, "--merge", "--extruder-clearance-radius", "90", str(stls[1]))
    assert r.returncode == 0, r.stderr
    given = Path(str(post) + ".given")
    assert given.is_file(), "PrusaSlicer did not run the post-processing script"
    assert post.read_bytes() == given.read_bytes()
    err = Path(str(post) + ".stderr").read_text()
    assert err.startswith("hybridfab postprocess: file left unchanged: ") and "reaches 91.0 mm" in err
    assert len(err.strip().splitlines()) == 1


@pytest.mark.parametrize("out, needle", [("-", "--out - is not supported"), (None, "use 'hybridfab postprocess FILE'")])
def test_resequence_out_points_to_postprocess(tmp_path, capsys, out, needle):
    """The slicers' way of calling a script (the file as the last argument) is postprocess; the
    folder-writing resequence says so instead of making a folder named '-'."""
    f = tmp_path / "x.gcode.pp"
    shutil.copy(DATA / "prusa_two_objects.gcode", f)
    target = out if out is not None else str(f)
    assert main(["resequence", str(f), "--out", target, "--quiet"]) == 2
    assert needle in capsys.readouterr().err
    assert not (tmp_path / "-").exists() and not Path("-").exists()

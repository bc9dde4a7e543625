"""The independent verifier: clean real G-code passes, hand-made bad G-code is caught."""

import json
from pathlib import Path

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from hybridfab.cli import main
from hybridfab.gcode.parser import parse_gcode
from hybridfab.gcode.verify import Verifier, _window_max
from hybridfab.machine import load_machine

DATA = Path(__file__).parent / "data" / "gcode"
DESKTOP = load_machine("desktop")


def _square_layers(x0, y0, size, z_top, layer=0.2, start_line=""):
    """G-code printing a solid-outline square prism with its corner at (x0, y0)."""
    out = []
    e = 0.0
    z = layer
    while z <= z_top + 1e-9:
        out.append(f"G1 X{x0:.3f} Y{y0:.3f} F9000")   # travel first, then down/up to the layer
        out.append(f"G1 Z{z:.3f} F600")
        for x, y in ((x0 + size, y0), (x0 + size, y0 + size), (x0, y0 + size), (x0, y0)):
            e += 0.4
            out.append(f"G1 X{x:.3f} Y{y:.3f} E{e:.5f} F1800")
        z += layer
    return out, e


def _program(*blocks):
    lines = ["G21", "G90", "M82", "G92 E0"]
    e_off = 0.0
    for i, (body, e_used) in enumerate(blocks):
        lines.append(f"M486 S{i}")
        lines.append("G92 E0")
        lines += body
        e_off += e_used
    lines.append("M486 S-1")
    return "\n".join(lines) + "\n"


def _verify(text, machine=DESKTOP):
    return Verifier(machine).verify(parse_gcode(text))


def test_real_prusaslicer_plate_is_clean():
    for name in ("prusa_two_objects.gcode", "prusa_pawn_estimate.gcode"):
        parsed = parse_gcode((DATA / name).read_text())
        v = Verifier(DESKTOP).verify(parsed)
        assert v.ok, [str(x) for x in v.violations[:5]]
        assert v.moves_checked > 100 and v.max_height_mm > 2


def test_layer_by_layer_two_parts_is_clean():
    # two 10 mm towers 30 mm apart printed layer by layer (interleaved blocks)
    lines = ["G21", "G90", "M83"]
    for k in range(1, 51):
        z = 0.2 * k
        for x0 in (50.0, 90.0):
            lines += [f"G1 Z{z:.3f} F600", f"G1 X{x0} Y50 F9000",
                      f"G1 X{x0 + 10} Y50 E0.4 F1800", f"G1 X{x0 + 10} Y60 E0.4",
                      f"G1 X{x0} Y60 E0.4", f"G1 X{x0} Y50 E0.4"]
    v = _verify("\n".join(lines) + "\n")
    assert v.ok, [str(x) for x in v.violations[:3]]
    assert abs(v.max_height_mm - 10.0) < 1e-6


def test_travel_through_printed_part():
    body, e = _square_layers(50, 50, 10, 4.0)
    text = _program((body, e)) + "G1 Z10 F600\nG1 X30 Y55 F9000\nG1 Z0.5 F600\nG1 X80 Y55 F9000\n"
    v = _verify(text)
    kinds = {x.kind for x in v.violations}
    assert "travel_through_part" in kinds
    bad = [x for x in v.violations if x.kind == "travel_through_part"]
    assert [x.line for x in bad] == [len(text.splitlines())]  # the crossing move only
    plunge = _program((body, e)) + "G1 Z0.5 F600\n"   # straight down into the part
    assert any(x.kind == "travel_through_part" for x in _verify(plunge).violations)


def test_gantry_over_taller_part():
    tall, e1 = _square_layers(30, 100, 10, 25.0, layer=1.0)
    low, e2 = _square_layers(180, 100, 10, 0.4)   # 140 mm away in X, same Y band
    v = _verify(_program((tall, e1), (low, e2)))
    hits = [x for x in v.violations if x.kind == "head_collision"]
    assert hits and all("gantry" in x.message for x in hits)
    # the same plate with the low part far away in Y passes the gantry check
    low_far, e3 = _square_layers(180, 20, 10, 0.4)
    assert _verify(_program((tall, e1), (low_far, e3))).ok


def test_extruder_box_next_to_taller_part():
    tall, e1 = _square_layers(50, 50, 10, 10.0, layer=1.0)
    near, e2 = _square_layers(70, 50, 10, 0.4)    # 10 mm gap < the 20 mm extruder box
    v = _verify(_program((tall, e1), (near, e2)))
    assert any(x.kind == "head_collision" and "extruder" in x.message for x in v.violations)


def test_outside_bed_and_soft_limits():
    text = "G21\nG90\nM83\nG1 Z0.2 F600\nG1 X10 Y-2 F3000\nG1 X60 Y-2 E2 F1200\nG1 X300 Y10 F9000\n"
    v = _verify(text)
    kinds = [(x.line, x.kind) for x in v.violations]
    assert (6, "outside_bed") in kinds       # purge line below the bed edge
    assert (7, "soft_limit") in kinds         # X300 beyond the 250 mm axis


def test_printing_while_retracted():
    text = ("G21\nG90\nM83\nG1 Z0.2 F600\nG1 X10 Y10 F3000\nG1 X20 Y10 E1 F1200\n"
            "G1 E-2 F2400\nG1 X30 Y10 F9000\nG1 X40 Y10 E1 F1200\n")
    v = _verify(text)
    assert [(x.line, x.kind) for x in v.violations] == [(9, "extrusion")]
    ok = text.replace("G1 X40 Y10 E1 F1200", "G1 E2 F2400\nG1 X40 Y10 E1 F1200")
    assert _verify(ok).ok


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(0, 50), min_size=1, max_size=40), st.integers(-12, 12), st.integers(0, 12))
def test_window_max_matches_brute_force(values, a, width):
    arr = np.array(values)
    b = a + width
    got = _window_max(arr, a, b, axis=0)
    want = np.array([max([arr[j] for j in range(i + a, i + b + 1) if 0 <= j < len(arr)], default=0.0)
                     for i in range(len(arr))])
    assert np.allclose(got, want)


def test_cli_exit_codes(tmp_path, capsys):
    good = tmp_path / "good.gcode"
    good.write_text((DATA / "prusa_two_objects.gcode").read_text())
    assert main(["verify", str(good), "--machine", "desktop"]) == 0
    assert "OK" in capsys.readouterr().out
    bad = tmp_path / "bad.gcode"
    bad.write_text("G21\nG90\nG1 X400 Y10 F9000\n")
    assert main(["verify", str(bad), "--json"]) == 1
    d = json.loads(capsys.readouterr().out)
    assert d["ok"] is False and d["violations"][0]["line"] == 3
    assert main(["verify", str(tmp_path / "missing.gcode")]) == 2

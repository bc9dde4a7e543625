"""RS274/NGC 5-axis programs (as ``carve`` writes them): G93 inverse-time feeds are timed as
1 / F minutes per move, rotary words are tracked, and ``verify`` checks the joints against the
subtractive head's travel (or refuses a machine without one) instead of the printer's limits."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hybridfab.cli import main
from hybridfab.gcode.estimate import estimate_parsed
from hybridfab.gcode.parser import parse_gcode
from hybridfab.machine import load_machine

HEAD = ["G21", "G90", "G17", "G93", "M3 S12000"]


def _program(moves: list[str]) -> str:
    return "\n".join(HEAD + moves + ["M5", "G94", "M2"]) + "\n"


def test_g93_feed_is_one_over_minutes_and_rotary_words_are_tracked():
    p = parse_gcode(_program(["G0 X100 Y100 Z-80 B0 C0", "G1 X110 Y100 Z-80 B5 C10 F60",
                              "G1 X110 Y100 Z-80 B5 C40 F30"]))
    assert p.five_axis and p.warnings == []
    mv = np.flatnonzero(p.moves.is_motion)
    assert np.allclose(p.rotary_deg[mv[-2:]], [[0, 5, 10], [0, 5, 40]])
    assert np.allclose(p.move_time_s[mv[-2:]], [1.0, 2.0])        # F60 = 1/60 min = 1 s
    assert np.isnan(p.move_time_s[mv[-3]])                        # the rapid has no commanded time
    assert p.moves.feed_mm_s[mv[-2]] == pytest.approx(10.0)       # 10 mm in 1 s


@settings(max_examples=25, deadline=None)
@given(st.lists(st.tuples(st.floats(-20, 20), st.floats(-20, 20), st.floats(0.5, 200)), min_size=1, max_size=8))
def test_estimate_of_g93_moves_is_at_least_their_commanded_time(moves):
    lines = ["G0 X200 Y200 Z-50"] + [f"G1 X{200 + x:.3f} Y{200 + y:.3f} Z-50 C{x:.2f} F{f:.3f}" for x, y, f in moves]
    p = parse_gcode(_program(lines))
    est = estimate_parsed(p, load_machine("hybrid-gantry"))
    sel = np.isfinite(p.move_time_s)
    commanded = sum(60.0 / float(f"{f:.3f}") for _, _, f in moves)   # the F words as written
    assert est.row_time_s[sel].sum() >= commanded - 1e-9
    # slow moves (> 1 s each) are not stretched by acceleration by more than a few percent
    if all(f < 30 for _, _, f in moves):
        assert est.row_time_s[sel].sum() <= commanded * 1.05 + 0.5


def test_a_rotary_only_move_takes_its_commanded_time():
    p = parse_gcode(_program(["G0 X200 Y200 Z-50", "G1 X200 Y200 Z-50 C90 F6"]))   # 10 s turning C
    est = estimate_parsed(p, load_machine("hybrid-gantry"))
    # commanded 10 s (C at 9 deg/s), plus C's ramps up and down at 720 deg/s^2
    assert est.row_time_s[np.flatnonzero(p.moves.is_motion)[-1]] == pytest.approx(10.0 + 9 / 720)


def test_g93_g1_without_f_is_unreadable():
    p = parse_gcode(_program(["G0 X200 Y200 Z-50", "G1 X210 Y200 Z-50"]))
    assert [w.line for w in p.unreadable] == [7]


def test_arcs_outside_the_xy_plane_are_unreadable():
    p = parse_gcode("G21\nG90\nG18\nG2 X10 Z0 I5 K0\n")
    assert [w.line for w in p.unreadable] == [4]


def _verify(tmp_path, text, *extra):
    f = tmp_path / "c.gcode"
    f.write_text(text)
    return main(["verify", str(f), *extra])


def test_verify_checks_the_subtractive_head_travel(tmp_path, capsys):
    # hybrid-gantry: joint Z travel = tip limits [0, 360] - 120 mm offset = [-120, 240]
    ok = _program(["G0 X400 Y300 Z-84.625 B-6 C-31", "G1 X401 Y300 Z-90 B-7 C-30 F600"])
    assert _verify(tmp_path, ok, "--machine", "hybrid-gantry") == 0
    out = capsys.readouterr().out
    assert out.startswith("OK:") and "subtractive head's travel" in out and "NOT checked for collisions" in out
    bad = _program(["G0 X400 Y300 Z-130 B-6 C-31", "G1 X401 Y300 Z-90 B95 C-30 F600"])
    assert _verify(tmp_path, bad, "--machine", "hybrid-gantry", "--json") == 1
    v = json.loads(capsys.readouterr().out)
    msgs = [x["message"] for x in v["violations"]]
    assert any("Z=-130.000 outside the subtractive head's Z travel [-120, 240]" in m for m in msgs)
    assert any("tilt B=95.000 deg" in m for m in msgs)


def test_verify_refuses_a_5_axis_program_on_a_machine_without_a_head(tmp_path, capsys):
    assert _verify(tmp_path, _program(["G0 X400 Y300 Z-84 B0 C0"]), "--machine", "desktop") == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "has no [subtractive] head" in err[0] and "hybrid-gantry" in err[0]


def test_a_marlin_file_is_not_5_axis():
    p = parse_gcode("G21\nG90\nM83\nG1 X10 Y10 F3000\nG1 X20 Y20 E1\n")
    assert not p.five_axis and p.move_time_s is None


# -- rotary axes within the profile's limits ([subtractive] rotary_feed_deg_s, rotary_accel_deg_s2)

def _rotary_time(moves: list[str], machine="hybrid-gantry", head=None) -> float:
    p = parse_gcode("\n".join((head or HEAD) + ["G0 X200 Y200 Z-50 B0 C0"] + moves + ["M5", "G94", "M2"]) + "\n")
    est = estimate_parsed(p, load_machine(machine))
    mv = np.flatnonzero(p.moves.is_motion)
    return float(est.row_time_s[mv[1:]].sum())


def test_hybrid_gantry_has_rotary_limits():
    sub = load_machine("hybrid-gantry").subtractive
    assert sub.rotary_feed_deg_s == (90.0, 180.0) and sub.rotary_accel_deg_s2 == (360.0, 720.0)


@pytest.mark.parametrize("move", ["G0 X200 Y200 Z-50 B90 C0",          # a rapid (G93 mode)
                                  "G1 X200 Y200 Z-50 B90 C0 F6000"])  # commanded 0.01 s
def test_a_pure_b_move_of_90_deg_takes_90_over_its_rate_plus_the_ramps(move):
    v, a = 90.0, 360.0                                            # hybrid-gantry's B limits
    assert _rotary_time([move]) == pytest.approx(90 / v + v / a)  # 1.25 s


def test_a_short_rotary_move_never_reaches_full_speed():
    assert _rotary_time(["G0 X200 Y200 Z-50 B10 C0"]) == pytest.approx(2 * (10 / 360) ** 0.5)


def test_the_slower_axis_sets_the_time_and_commanded_time_is_the_floor():
    # B 90 deg (1.25 s) and C 90 deg (0.5 + 0.25 = 0.75 s) together: B's time
    assert _rotary_time(["G0 X200 Y200 Z-50 B90 C90"]) == pytest.approx(1.25)
    # G93 F6: 10 s commanded, the axis turns at 9 deg/s and ramps up and down (9/360 s)
    assert _rotary_time(["G1 X200 Y200 Z-50 B90 C0 F6"]) == pytest.approx(10 + 9 / 360)


def test_a_run_of_small_steps_cruises_at_the_axis_speed():
    steps = [f"G0 X200 Y200 Z-50 B{k} C0" for k in range(1, 91)]
    assert _rotary_time(steps) == pytest.approx(90 / 90 + 90 / 360)
    back = steps + [f"G0 X200 Y200 Z-50 B{90 - k} C0" for k in range(1, 91)]   # turns back: stops
    assert _rotary_time(back) == pytest.approx(2 * 1.25)


def test_g94_rotary_only_feed_is_degrees_per_minute():
    head = ["G21", "G90", "G17", "G94", "M3 S12000"]
    # F600 deg/min = 10 deg/s: 9 s, plus the ramps at 10 deg/s
    assert _rotary_time(["G1 X200 Y200 Z-50 B90 C0 F600"], head=head) == pytest.approx(9 + 10 / 360)


def test_rotary_limits_are_checked_on_load(tmp_path):
    from importlib.resources import files

    from hybridfab.errors import UserError

    text = (files("hybridfab") / "profiles" / "hybrid-gantry.toml").read_text()
    p = tmp_path / "m.toml"
    p.write_text(text.replace("rotary_feed_deg_s = [90, 180]", "rotary_feed_deg_s = [90, 0]"))
    with pytest.raises(UserError, match="rotary_feed_deg_s must be two positive numbers"):
        load_machine(p)


def test_g94_moves_keep_their_rotary_positions():
    p = parse_gcode("G21\nG90\nG94\nG0 X200 Y200 Z-50 B0 C0\nG1 X200 Y200 Z-50 B90 C0 F600\nG1 X210 C30\nM2\n")
    assert np.allclose(p.rotary_deg[np.flatnonzero(p.moves.is_motion)], [[0, 0, 0], [0, 90, 0], [0, 90, 30]])


def test_estimate_cli_names_the_rotary_limits(tmp_path, capsys):
    f = tmp_path / "b.ngc"
    f.write_text(_program(["G0 X200 Y200 Z-50 B0 C0", "G0 X200 Y200 Z-50 B90 C0"]))
    assert main(["estimate", str(f), "--machine", "hybrid-gantry"]) == 0
    out = capsys.readouterr()
    assert "rotary axes: B 90 deg/s, 360 deg/s^2, C 180 deg/s, 720 deg/s^2" in out.out
    assert main(["estimate", str(f), "--machine", "desktop"]) == 0
    assert "has no [subtractive] head: their speed is not limited" in capsys.readouterr().err


def test_verify_sees_the_tilt_of_g94_moves(tmp_path, capsys):
    """A units-per-minute (G94) program's moves carry their B/C positions (they used to read 0)."""
    g94 = ["G21", "G90", "G17", "G94", "M3 S12000", "G0 X400 Y300 Z-84.625 B-6 C-31",
           "G1 X401 Y300 Z-90 B95 C-30 F600", "M5", "M2"]
    f = tmp_path / "g94.ngc"
    f.write_text("\n".join(g94) + "\n")
    assert main(["verify", str(f), "--machine", "hybrid-gantry", "--json"]) == 1
    assert any("tilt B=95.000 deg" in x["message"] for x in json.loads(capsys.readouterr().out)["violations"])

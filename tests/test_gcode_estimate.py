"""The time estimator: PrusaSlicer's own estimates, hand-computed blocks, corner models, cooling."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from hybridfab.cli import main
from hybridfab.gcode.estimate import estimate_file, estimate_moves, estimate_parsed, find_transitions
from hybridfab.gcode.moves import Kind
from hybridfab.gcode.parser import parse_file, parse_gcode
from hybridfab.gcode.planner import PlannerLimits

DATA = Path(__file__).parent / "data" / "gcode"
PRUSA_FILES = sorted(DATA.glob("prusa_*.gcode"))


def lim(**kw) -> PlannerLimits:
    base = dict(max_feed_mm_s=[500, 500, 12, 120], max_accel_mm_s2=[9000, 9000, 500, 10000],
                jerk_mm_s=[10, 10, 0.2, 2.5], accel_print_mm_s2=1000, accel_travel_mm_s2=1000,
                accel_retract_mm_s2=1000)
    base.update(kw)
    return PlannerLimits(**base)


def run(moves, limits, kind=Kind.TRAVEL, **kw):
    d = np.asarray(moves, dtype=float)
    d = np.c_[d, np.zeros((len(d), 4 - d.shape[1]))] if d.shape[1] < 4 else d
    return estimate_moves(d, np.full(len(d), 100.0), np.full(len(d), kind), limits, **kw)


@pytest.mark.golden
@pytest.mark.parametrize("path", PRUSA_FILES, ids=lambda p: p.name)
def test_agrees_with_prusaslicer_estimate(path):
    est = estimate_file(path)
    assert est.reference_s, "fixture lost its '; estimated printing time (normal mode)' line"
    assert "PrusaSlicer configuration" in est.limits_source
    # within 2 % (the target); measured within 0.15 % on these fixtures
    assert abs(est.total_s / est.reference_s - 1) < 0.02, (est.total_s, est.reference_s)
    parts = est.print_s + est.travel_s + est.transition_s + est.other_s + est.cooling_s
    assert parts == pytest.approx(est.total_s)


def test_two_object_file_counts_inter_part_transitions():
    layered = estimate_file(DATA / "prusa_two_objects.gcode")
    sequential = estimate_file(DATA / "prusa_two_objects_sequential.gcode")
    assert layered.transitions >= 10 and layered.transition_s > 0
    assert sequential.transitions < layered.transitions


def test_single_move_by_hand_classic_jerk():
    # 100 mm X at 100 mm/s, a = 1000: entry and exit at the jerk speed 10 mm/s
    est = run([[100, 0, 0]], lim())
    t_ramp = (100 - 10) / 1000
    d_ramp = (100 ** 2 - 10 ** 2) / 2000
    assert est.total_s == pytest.approx(2 * t_ramp + (100 - 2 * d_ramp) / 100, rel=1e-9)
    assert est.travel_s == pytest.approx(est.total_s)


def test_per_axis_limits_cap_speed_and_acceleration():
    # Z at F100 is capped at 12 mm/s and 500 mm/s^2, safe speed 0.2
    est = run([[0, 0, 10]], lim())
    v, a, vs = 12.0, 500.0, 0.2
    t = 2 * (v - vs) / a + (10 - (v * v - vs * vs) / a) / v
    assert est.total_s == pytest.approx(t, rel=1e-9)


def test_junction_deviation_corner_speed():
    L, a, jd = 50.0, 1000.0, 0.013
    est = run([[L, 0, 0], [0, L, 0]], lim(corner_model="junction_deviation", junction_deviation_mm=jd))
    s = math.sin(math.pi / 4)
    vj = math.sqrt(a * jd * s / (1 - s))
    # each move: from rest (first) / to rest (last) and the corner at vj, cruise 100
    t_move = (100 / a) + (100 - vj) / a + (L - (100 ** 2) / (2 * a) - (100 ** 2 - vj ** 2) / (2 * a)) / 100
    assert est.total_s == pytest.approx(2 * t_move, rel=1e-6)


def test_klipper_square_corner_is_scv():
    L, a, scv = 50.0, 1000.0, 5.0
    est = run([[L, 0, 0], [0, L, 0]], lim(corner_model="klipper", square_corner_velocity_mm_s=scv,
                                           minimum_cruise_ratio=0.0))
    t_move = (100 / a) + (100 - scv) / a + (L - (100 ** 2) / (2 * a) - (100 ** 2 - scv ** 2) / (2 * a)) / 100
    assert est.total_s == pytest.approx(2 * t_move, rel=1e-6)
    slower = run([[L, 0, 0], [0, L, 0]], lim(corner_model="klipper", minimum_cruise_ratio=0.9))
    assert slower.total_s > est.total_s


def test_m204_and_dwell_change_time():
    text = "G21\nG90\nM83\nG1 X100 F6000\nM204 P200 T200\nG1 X0\nG4 S2\n"
    p = parse_gcode(text)
    est = estimate_parsed(p)
    fast = estimate_parsed(parse_gcode("G21\nG90\nM83\nG1 X100 F6000\nG1 X0\n"))
    assert est.other_s == pytest.approx(2.0)
    assert est.total_s - 2.0 > fast.total_s + 0.2


def test_find_transitions():
    P, T = Kind.PRINT, Kind.TRAVEL
    kind = np.array([P, P, T, T, P, T, P, T, P])
    part = np.array([0, 0, 0, 1, 1, 1, 1, 0, 0])
    tr = find_transitions(kind, part)
    assert tr.tolist() == [-1, -1, 0, 0, -1, -1, -1, 1, -1]


def test_cooling_slows_short_layers_to_the_minimum():
    moves = [[10, 0, 0, 0.5]] * 4
    layer = np.zeros(4, dtype=int)
    plain = run(moves, lim(), kind=Kind.PRINT, layer=layer)
    cooled = run(moves, lim(), kind=Kind.PRINT, layer=layer, min_layer_time_s=2.0, min_print_speed_mm_s=1.0)
    assert plain.total_s < 2.0
    assert cooled.total_s == pytest.approx(2.0, rel=1e-6)
    assert cooled.cooling_s == pytest.approx(2.0 - plain.total_s, rel=1e-6)
    floor = run(moves, lim(), kind=Kind.PRINT, layer=layer, min_layer_time_s=100.0, min_print_speed_mm_s=50.0)
    assert floor.total_s < 100.0    # not slower than the minimum print speed allows


def test_cli_estimate_json_and_errors(capsys):
    assert main(["estimate", str(DATA / "prusa_pawn_estimate.gcode"), "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    for k in ("total_s", "print_s", "travel_s", "transition_s", "transitions", "limits_source"):
        assert k in d
    assert abs(d["vs_reference"]) < 0.02
    assert main(["estimate", str(DATA / "prusa_two_objects.gcode"), "--profile-limits"]) == 0
    assert "machine profile desktop" in capsys.readouterr().out
    assert main(["estimate", "missing.gcode"]) == 2


def test_parser_move_table_adapter_matches_plain_arrays():
    p = parse_file(DATA / "prusa_two_objects.gcode")
    m = p.moves
    d = np.c_[m.end - m.start, m.de]
    est = estimate_moves(d, m.feed_mm_s, m.kind, lim(accel_print_mm_s2=1500, accel_travel_mm_s2=1500,
                                                     accel_retract_mm_s2=1500),
                         dwell_s=m.dwell_s, part=m.part, layer=m.layer, codes=m.code)
    ref = estimate_parsed(p, use_file_limits=False)
    assert est.total_s == pytest.approx(ref.total_s, rel=1e-9)

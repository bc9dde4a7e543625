"""The compiled planner (hybridfab.gcode.planner_fast) equals the pure-Python reference planner."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hybridfab.gcode.estimate import estimate_moves, estimate_parsed, limits_from_prusa_config
from hybridfab.gcode.moves import Kind
from hybridfab.gcode.parser import parse_file, parse_gcode
from hybridfab.gcode.planner import PlannerLimits

DATA = Path(__file__).parent / "data" / "gcode"
PRUSA_FILES = sorted(DATA.glob("prusa_*.gcode"))
MODELS = ("jerk", "junction_deviation", "klipper")


def _assert_same(a, b):
    ra, rb = a.row_time_s, b.row_time_s
    assert np.allclose(ra, rb, rtol=1e-9, atol=1e-12)
    for k in ("total_s", "print_s", "travel_s", "transition_s", "other_s", "cooling_s"):
        assert getattr(a, k) == pytest.approx(getattr(b, k), rel=1e-9, abs=1e-12), k
    assert a.transitions == b.transitions
    assert np.allclose(a.layer_s, b.layer_s, rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize("path", PRUSA_FILES, ids=lambda p: p.name)
@pytest.mark.parametrize("lookahead", ["prusaslicer25", "marlin"])
def test_fast_equals_reference_on_fixtures(path, lookahead):
    p = parse_file(path)
    fast = estimate_parsed(p, lookahead=lookahead, cooling=True, engine="fast")
    ref = estimate_parsed(p, lookahead=lookahead, cooling=True, engine="reference")
    _assert_same(fast, ref)


@pytest.mark.parametrize("model", MODELS)
def test_fast_equals_reference_per_corner_model(model):
    p = parse_file(DATA / "prusa_two_objects.gcode")
    base = PlannerLimits(max_feed_mm_s=[500, 500, 12, 120], max_accel_mm_s2=[9000, 9000, 500, 10000],
                         jerk_mm_s=[10, 10, 0.2, 2.5])
    lim, _ = limits_from_prusa_config(p.config, base)
    lim = replace(lim, corner_model=model, minimum_cruise_ratio=0.5)
    m = p.moves
    d = np.c_[m.end - m.start, m.de]
    cmds: dict = {}
    for c in p.commands:
        if c.code in ("M201", "M203", "M204", "M205"):
            cmds.setdefault(int(c.row), []).append((c.code, dict(c.params)))
    kw = dict(dwell_s=m.dwell_s, part=m.part, layer=m.layer, codes=m.code, commands=cmds)
    for la in ("prusaslicer25", "marlin"):
        fast = estimate_moves(d, m.feed_mm_s, m.kind, lim, lookahead=la, engine="fast", **kw)
        ref = estimate_moves(d, m.feed_mm_s, m.kind, lim, lookahead=la, engine="reference", **kw)
        _assert_same(fast, ref)


def test_limit_changes_mid_stream_are_applied_in_place():
    text = ("G21\nG90\nM83\nG1 X100 F6000\nM204 P200 T200\nG1 X0\nM205 X2 Y2\nG1 X50 Y30\n"
            "M205 J0.02\nG1 X0 Y0\nG4 S1\nG28 X0\nG1 X20 E1 F1200\n")
    p = parse_gcode(text)
    _assert_same(estimate_parsed(p, engine="fast"), estimate_parsed(p, engine="reference"))


@st.composite
def move_streams(draw):
    n = draw(st.integers(1, 400))
    rng = np.random.default_rng(draw(st.integers(0, 2 ** 31)))
    d = rng.normal(0, draw(st.sampled_from([0.2, 2.0, 30.0])), (n, 4))
    d[:, 2] *= rng.random(n) < 0.2
    d[:, 3] = np.where(rng.random(n) < 0.6, np.abs(d[:, 3]) * 0.05, np.where(rng.random(n) < 0.5, 0.0, d[:, 3]))
    d[rng.random(n) < 0.05, :3] = 0.0
    kind = np.where(d[:, 3] > 0, Kind.PRINT, Kind.TRAVEL)
    other = rng.random(n) < 0.02
    kind[other] = Kind.OTHER
    d[other] = 0.0
    feed = rng.uniform(1, 300, n)
    return d, feed, kind, draw(st.sampled_from(MODELS)), draw(st.sampled_from(["prusaslicer25", "marlin"]))


@settings(max_examples=40, deadline=None)
@given(move_streams())
def test_fast_equals_reference_on_random_streams(stream):
    d, feed, kind, model, la = stream
    lim = PlannerLimits(max_feed_mm_s=[200, 200, 12, 60], max_accel_mm_s2=[3000, 2000, 300, 5000],
                        jerk_mm_s=[8, 8, 0.4, 2.5], corner_model=model, minimum_cruise_ratio=0.5)
    codes = np.where(kind == Kind.OTHER, "M400", "G1").astype(object)
    fast = estimate_moves(d, feed, kind, lim, codes=codes, lookahead=la, engine="fast")
    ref = estimate_moves(d, feed, kind, lim, codes=codes, lookahead=la, engine="reference")
    _assert_same(fast, ref)


def test_unknown_engine_is_refused():
    with pytest.raises(ValueError, match="engine"):
        estimate_moves(np.zeros((1, 4)), np.ones(1), np.array([Kind.TRAVEL]),
                       PlannerLimits([1, 1, 1, 1], [1, 1, 1, 1], [1, 1, 1, 1]), engine="turbo")

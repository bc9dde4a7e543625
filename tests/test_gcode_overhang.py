"""The verifier's overhang check: extrusion resting on nothing is found, what rests on the layer
below (within the angle), on the bed, or bridges between two anchors is not."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hybridfab.cli import main
from hybridfab.commands.plan import summary_lines
from hybridfab.gcode.overhang import check_overhangs
from hybridfab.gcode.parser import parse_gcode
from hybridfab.gcode.verify import Verifier
from hybridfab.machine import load_machine

DESKTOP = load_machine("desktop")
H = 0.2
W = 0.45


class Program:
    """PrusaSlicer-style G-code: layer marks, ;TYPE:/;WIDTH:/;HEIGHT: labels, relative E."""

    def __init__(self):
        self.lines = ["G21", "G90", "M83", "G92 E0"]
        self.layer = 0

    def new_layer(self):
        self.layer += 1
        z = round(self.layer * H, 3)
        self.lines += [";LAYER_CHANGE", f";Z:{z:g}", f";HEIGHT:{H:g}", f"G1 Z{z:g} F600"]
        return self

    def path(self, pts, label="Perimeter"):
        self.lines += [f";TYPE:{label}", f";WIDTH:{W:g}", f"G1 X{pts[0][0]:.3f} Y{pts[0][1]:.3f} F9000"]
        for (x0, y0), (x1, y1) in zip(pts[:-1], pts[1:]):
            e = 0.033 * np.hypot(x1 - x0, y1 - y0)
            self.lines.append(f"G1 X{x1:.3f} Y{y1:.3f} E{e:.5f} F1800")
        return len(self.lines)          # 1-based line of the last move

    def square(self, x0, y0, size, label="Perimeter"):
        return self.path([(x0, y0), (x0 + size, y0), (x0 + size, y0 + size), (x0, y0 + size), (x0, y0)], label)

    def solid(self, x0, y0, size, label="Solid infill"):
        """A filled square: its outline and lines every 0.4 mm."""
        self.square(x0, y0, size)
        ys = np.arange(y0 + 0.4, y0 + size - 0.2, 0.4)
        pts = [pt for k, y in enumerate(ys) for pt in ([(x0, y), (x0 + size, y)][::1 - 2 * (k % 2)])]
        return self.path(pts, label)

    def text(self):
        return "\n".join(self.lines) + "\n"


def _tower(p, layers, x0=50, y0=50, size=10):
    for _ in range(layers):
        p.new_layer()
        p.square(x0, y0, size)
    return p


def _check(p, **kw):
    return check_overhangs(parse_gcode(p.text()), **kw)


def test_a_tower_on_the_bed_has_no_overhang():
    r = _check(_tower(Program(), 6))
    assert r.unsupported_mm == 0 and r.lines == [] and r.extruded_path_mm > 200


def test_mid_air_ledge_is_flagged_with_its_lines():
    p = _tower(Program(), 5)
    p.new_layer()
    p.square(50, 50, 10)
    last = p.path([(70, 50), (80, 50)])          # 10 mm away from everything below
    r = _check(p)
    assert r.unsupported_mm == pytest.approx(10.0, abs=0.3)
    assert r.lines == [last]
    assert "10.0 mm" in r.summary() and str(last) in r.summary()


@pytest.mark.parametrize("shift, flagged", [(0.15, False), (0.35, False), (0.6, True), (1.0, True)])
def test_staircase_within_the_angle_is_accepted_beyond_it_flagged(shift, flagged):
    # every layer one shift further in +x: reach is w/2 + h tan 45 = 0.425 mm
    p = Program()
    for k in range(8):
        p.new_layer()
        p.square(50 + k * shift, 50, 10)
    r = _check(p)
    assert (r.unsupported_mm > 5) == flagged, r.summary()
    if not flagged:
        assert r.unsupported_mm == 0


def test_threshold_angle_widens_the_reach():
    p = Program()
    for k in range(6):
        p.new_layer()
        p.square(50 + 0.6 * k, 50, 10)
    assert _check(p, threshold_deg=45).unsupported_mm > 5
    assert _check(p, threshold_deg=70).unsupported_mm == 0      # 0.225 + 0.2 tan 70 = 0.77 mm


def _pillars(p, layers=5):
    for _ in range(layers):
        p.new_layer()
        p.solid(40, 50, 5)
        p.solid(60, 50, 5)
    p.new_layer()
    return p


def test_anchored_bridge_is_accepted():
    p = _pillars(Program())
    p.path([(42, 52), (62, 52)], label="Bridge infill")       # 14 mm over air, both ends on pillars
    r = _check(p)
    assert r.unsupported_mm == 0, r.summary()
    assert r.excused_bridge_mm == pytest.approx(20 - 5 - 2 * 0.425, abs=0.3)


def test_the_same_line_not_labelled_bridge_is_flagged_past_the_longest_span():
    p = _pillars(Program())
    p.path([(42, 52), (62, 52)], label="Solid infill")        # 14.15 mm over air: longer than 10 mm
    r = _check(p)
    assert r.unsupported_mm == pytest.approx(20 - 5 - 2 * 0.425, abs=0.3)
    assert r.excused_bridge_mm == 0
    assert _check(p, bridge_span_mm=15).unsupported_mm == 0    # a slicer bridging 15 mm spans


def _anchors(p, gap, x0=45.0, layers=3):
    """Two short lines across x (at x0 and x0 + gap) on ``layers`` layers: a bridge's anchors."""
    for _ in range(layers):
        p.new_layer()
        p.path([(x0, 47), (x0, 57)])
        p.path([(x0 + gap, 57), (x0 + gap, 47)])
    p.new_layer()
    return p


def test_a_short_anchored_span_of_any_feature_is_a_bridge():
    for label in ("Solid infill", "Overhang perimeter", "Support material", "External perimeter"):
        p = _anchors(Program(), 3.0)
        p.path([(44.7, 52), (48.3, 52)], label=label)              # across a 3 mm gap, held on both sides
        r = _check(p)
        assert r.unsupported_mm == 0, (label, r.summary())
        assert r.excused_bridge_mm == pytest.approx(3 - 2 * 0.425, abs=0.25)
        assert r.excused_by_feature == {label: pytest.approx(r.excused_bridge_mm)}
        assert r.to_dict()["excused_by_feature"] == {label: pytest.approx(r.excused_bridge_mm, abs=1e-3)}


def test_a_span_with_one_end_in_air_is_flagged():
    p = _anchors(Program(), 3.0)
    p.path([(44.7, 52), (47, 52)], label="Solid infill")           # starts on an anchor, ends over the gap
    r = _check(p)
    assert r.unsupported_mm == pytest.approx(47 - 45.425, abs=0.25) and r.excused_bridge_mm == 0
    q = _anchors(Program(), 3.0)
    q.path([(47, 52), (48.3, 52)], label="Solid infill")           # starts in air
    assert _check(q).unsupported_mm == pytest.approx(47.575 - 47, abs=0.25)


def test_a_cantilevered_overhang_with_a_free_end_is_flagged():
    p = _tower(Program(), 5)
    p.new_layer()
    p.square(50, 50, 10)
    p.path([(60, 55), (63, 55)], label="Overhang perimeter")       # sticks out 3 mm from the tower's wall
    r = _check(p)
    assert r.unsupported_mm == pytest.approx(3 - 0.425, abs=0.25) and r.excused_bridge_mm == 0


def test_a_curved_stretch_between_anchors_is_not_a_bridge():
    # out from the tower's wall and back in a half circle: both ends anchored, but it turns 180 deg
    p = _tower(Program(), 5)
    p.new_layer()
    t = np.linspace(-np.pi / 2, np.pi / 2, 25)
    p.path([(60 + 2.5 * np.cos(a), 55 + 2.5 * np.sin(a)) for a in t], label="Overhang perimeter")
    r = _check(p)
    assert r.unsupported_mm > 4 and r.excused_bridge_mm < 0.5, r.summary()
    # a U-turn over air between two anchors: each leg is straight, the stretch is not
    q = _anchors(Program(), 3.0)
    q.path([(44.7, 52), (46.5, 52), (46.5, 52.4), (44.7, 52.4)], label="Solid infill")
    assert _check(q).unsupported_mm > 1.5


def test_a_part_floating_above_the_bed_is_flagged():
    p = Program()
    p.layer = 10                                                   # 2 mm up, nothing under its first layer
    p.new_layer()
    first = [p.path([(50, 50 + y), (53, 50 + y)], label="Solid infill") for y in (0.0, 0.4, 0.8)]
    for _ in range(3):                                             # the layers above rest on it
        p.new_layer()
        p.path([(50, 50), (53, 50)], label="Solid infill")
    r = _check(p)
    assert r.unsupported_mm == pytest.approx(9.0, abs=1e-6) and r.excused_bridge_mm == 0
    assert r.lines == first
    # the same straight lines on the bed rest on it
    q = Program()
    q.new_layer()
    for y in (0.0, 0.4, 0.8):
        q.path([(50, 50 + y), (53, 50 + y)], label="Solid infill")
    assert _check(q).unsupported_mm == 0


@settings(max_examples=40, deadline=None)
@given(gap=st.floats(1.0, 16.0), span=st.floats(0.0, 14.0), yaw=st.floats(0, 180),
       label=st.sampled_from(["Solid infill", "Perimeter", "Support material"]))
def test_a_straight_line_over_two_anchors_is_excused_iff_its_span_is_short(gap, span, yaw, label):
    """Anchors ``gap`` apart (lines across the bridge): the stretch over air is gap - 2 reach long,
    excused iff at most ``span`` (the pieces of 0.2 mm blur the edge: values near it not drawn)."""
    from hypothesis import assume

    stretch = gap - 2 * (W / 2 + H)
    assume(abs(stretch - span) > 0.45)
    c, s = np.cos(np.radians(yaw)), np.sin(np.radians(yaw))

    def at(u, v):
        return (80 + u * c - v * s, 80 + u * s + v * c)

    p = Program()
    for _ in range(3):
        p.new_layer()
        p.path([at(0, -4), at(0, 4)])
        p.path([at(gap, 4), at(gap, -4)])
    p.new_layer()
    p.path([at(0.2, 0), at(gap - 0.2, 0)], label=label)         # its ends over the anchors
    r = _check(p, bridge_span_mm=span)
    if stretch <= span:
        assert r.unsupported_mm == 0 and r.excused_bridge_mm == pytest.approx(stretch, abs=0.25), r.summary()
    else:
        assert r.unsupported_mm == pytest.approx(stretch, abs=0.25) and r.excused_bridge_mm == 0, r.summary()


def test_cantilever_bridge_is_flagged():
    p = _pillars(Program())
    p.path([(42, 52), (52, 52)], label="Bridge infill")       # ends in air
    r = _check(p)
    assert r.unsupported_mm == pytest.approx(52 - 45.425, abs=0.3)
    assert r.by_feature == {"Bridge infill": pytest.approx(r.unsupported_mm)}


def test_a_bridge_turning_back_is_two_cantilevers():
    p = _pillars(Program())
    p.path([(42, 52), (52, 52), (42, 53)], label="Bridge infill")   # out and back: the tip hangs
    assert _check(p).unsupported_mm > 10


def test_support_below_counts_and_a_contact_gap_is_bridged():
    p = Program()
    for _ in range(4):
        p.new_layer()
        p.square(50, 50, 10)
        p.solid(60.4, 50, 13.6, label="Support material")
    p.new_layer()                                              # contact distance: one empty layer
    p.square(50, 50, 10)
    p.new_layer()
    p.square(50, 50, 10)
    p.path([(60, 51), (74, 51), (74, 53), (60, 53)], label="External perimeter")
    r = _check(p)
    assert r.unsupported_mm == 0, r.summary()
    q = Program()
    for _ in range(6):
        q.new_layer()
        q.square(50, 50, 10)
    q.path([(60, 51), (74, 51), (74, 53), (60, 53)], label="External perimeter")
    assert _check(q).unsupported_mm > 20                       # the same without the support


@settings(max_examples=15, deadline=None)
@given(st.floats(-30, 30), st.floats(-30, 30), st.floats(0.0, 1.2))
def test_translation_does_not_change_the_measure(dx, dy, shift):
    from hypothesis import assume

    # a piece (0.2 mm, midpoints 0.1, 0.3, ... from a corner) whose distance to the layer below's
    # corner, shift - d, is the reach to within the G-code's 3-decimal rounding flips with the
    # offset (shift 0.52553: 0.42553 vs 0.425); those shifts are not drawn
    assume(min(abs(shift - (0.1 + 0.2 * m) - (W / 2 + H)) for m in range(8)) > 3e-3)
    def build(ox, oy):
        p = Program()
        for k in range(5):
            p.new_layer()
            p.square(60 + ox + k * shift, 60 + oy, 8)
        p.path([(60 + ox, 60 + oy), (60 + ox - 5, 60 + oy)])
        return _check(p)

    a, b = build(0, 0), build(dx, dy)
    assert b.unsupported_mm == pytest.approx(a.unsupported_mm, abs=0.45)
    # the G-code writes coordinates to 3 decimals: each of the 21 segments' length moves by up to
    # ~1.4e-3 mm with the rounding of its ends (dx = 0.0625, shift = 0.0005: 165.002 vs 164.998)
    assert b.extruded_path_mm == pytest.approx(a.extruded_path_mm, abs=21 * 1.5e-3)


def _ledge_file(tmp_path):
    p = _tower(Program(), 5)
    p.new_layer()
    p.square(50, 50, 10)
    p.path([(70, 50), (80, 50)])
    f = tmp_path / "ledge.gcode"
    f.write_text(p.text())
    return f


def test_verify_warns_by_default_and_strict_makes_it_a_violation(tmp_path, capsys):
    f = _ledge_file(tmp_path)
    assert main(["verify", str(f)]) == 0
    cap = capsys.readouterr()
    assert "warning: overhangs: 10.0 mm" in cap.err and "OK:" in cap.out
    assert main(["verify", str(f), "--strict"]) == 1
    cap = capsys.readouterr()
    assert "overhang" in cap.out and "FAILED" in cap.out
    assert main(["verify", str(f), "--strict", "--json"]) == 1
    d = json.loads(capsys.readouterr().out)
    assert d["counts"] == {"overhang": 1} and d["overhangs"]["unsupported_mm"] == pytest.approx(10, abs=0.3)
    assert main(["verify", str(f), "--strict", "--no-overhangs"]) == 0
    capsys.readouterr()


def test_verify_rejects_a_bad_threshold(tmp_path, capsys):
    f = _ledge_file(tmp_path)
    assert main(["verify", str(f), "--overhang-deg", "95"]) == 2
    assert "overhang threshold" in capsys.readouterr().err


def test_plan_verdict_mentions_overhangs(tmp_path):
    p = _tower(Program(), 5)
    p.new_layer()
    p.square(50, 50, 10)
    p.path([(70, 50), (80, 50)])
    verdict = Verifier(DESKTOP).verify(parse_gcode(p.text()))
    data = {"strategy": {"label": "layer", "reason": "r"}, "print_time_s": 60, "cooling_s": 0, "transitions": 0,
            "transition_time_s": 0, "total_time_s": 60, "verdict": verdict.to_dict()}
    text = "\n".join(summary_lines(data, tmp_path))
    assert "verifier: OK" in text and "overhangs: 10.0 mm" in text
    clean = Verifier(DESKTOP).verify(parse_gcode(_tower(Program(), 3).text()))
    data["verdict"] = clean.to_dict()
    assert "overhangs: none" in "\n".join(summary_lines(data, tmp_path))


def _brute_force_unsupported(layers, reach):
    """Unsupported length by brute force: every piece midpoint against every move of the two
    layers below (all layers 0.2 mm: the check's window), exact point-to-segment distances."""
    from hybridfab.gcode.overhang import QUERY_STEP_MM, _pieces, _segment_distance

    total = 0.0
    for k in range(1, len(layers)):
        segs = np.array([s for lay in layers[max(0, k - 2):k] for s in lay]).reshape(-1, 2, 2)
        mine = np.array(layers[k]).reshape(-1, 2, 2)
        _, q, length = _pieces(mine[:, 0], mine[:, 1], QUERY_STEP_MM)
        if not len(segs):
            total += length.sum()
            continue
        d = np.min([_segment_distance(q, np.repeat(s[None, 0], len(q), 0), np.repeat(s[None, 1], len(q), 0))
                    for s in segs], axis=0)
        total += length[d > reach].sum()
    return total


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 2 ** 31))
def test_the_fast_measure_equals_brute_force(seed):
    rng = np.random.default_rng(seed)
    p, layers = Program(), []
    for _ in range(4):
        p.new_layer()
        segs = []
        for _ in range(int(rng.integers(1, 5))):
            # as the G-code writes them (3 decimals): a piece near the reach flips with rounding
            a, b = np.round(rng.uniform(40, 52, 2), 3), np.round(rng.uniform(40, 52, 2), 3)
            if np.hypot(*(b - a)) < 0.5:
                continue
            p.path([tuple(a), tuple(b)])
            segs.append((tuple(a), tuple(b)))
        layers.append(segs)
    r = _check(p, bridge_span_mm=0.0)          # the measure alone: no unlabelled bridge excused
    expected = _brute_force_unsupported(layers, W / 2 + H)
    assert r.unsupported_mm == pytest.approx(expected, abs=0.25), (r.unsupported_mm, expected)


def _vase(flare_per_rev, revs=30, n=120, r0=10.0):
    """Three ring layers, then a spiral rising 0.2 mm per turn whose radius grows by ``flare_per_rev``."""
    lines = ["G21", "G90", "M83"]
    for k in range(3):
        z = round(H * (k + 1), 3)
        lines += [";LAYER_CHANGE", f";Z:{z:g}", f";HEIGHT:{H:g}", f"G1 Z{z:g}", f"G1 X{50 + r0} Y50 F9000",
                  ";TYPE:External perimeter", f";WIDTH:{W:g}"]
        lines += [f"G1 X{50 + r0 * np.cos(a):.3f} Y{50 + r0 * np.sin(a):.3f} E0.01"
                  for a in 2 * np.pi * np.arange(1, n + 1) / n]
    for k in range(1, revs * n):
        a, r = 2 * np.pi * k / n, r0 + flare_per_rev * k / n
        lines.append(f"G1 X{50 + r * np.cos(a):.3f} Y{50 + r * np.sin(a):.3f} Z{3 * H + H * k / n:.4f} E0.01")
    return parse_gcode("\n".join(lines) + "\n")


@pytest.mark.parametrize("flare, flagged", [(0.0, False), (0.3, False), (0.8, True)])
def test_spiral_vase_rising_along_its_moves(flare, flagged):
    r = check_overhangs(_vase(flare))
    assert (r.fraction > 0.9) if flagged else (r.unsupported_mm == 0), r.summary()


def test_support_interface_spans_the_sparse_support_lines():
    p = Program()
    for _ in range(4):
        p.new_layer()
        for x in (50, 52.5, 55):                                  # sparse support: lines 2.5 mm apart
            p.path([(x, 50), (x, 60)], label="Support material")
    p.new_layer()
    p.path([(50, 51), (55, 51), (55, 52), (50, 52)], label="Support material interface")
    r = _check(p)
    assert r.unsupported_mm == 0 and r.excused_bridge_mm > 2, r.summary()
    q = Program()                                                  # an interface line running off the support
    for _ in range(4):
        q.new_layer()
        q.path([(50, 50), (50, 60)], label="Support material")
    q.new_layer()
    q.path([(50, 51), (56, 51)], label="Support material interface")
    assert _check(q).unsupported_mm == pytest.approx(6 - 0.425, abs=0.3)


def test_verify_takes_the_longest_bridge_span(tmp_path, capsys):
    p = _anchors(Program(), 3.0)
    p.path([(44.7, 52), (48.3, 52)], label="Solid infill")          # 2.15 mm over air, anchored
    f = tmp_path / "span.gcode"
    f.write_text(p.text())
    assert main(["verify", str(f), "--strict", "--json"]) == 0
    d = json.loads(capsys.readouterr().out)["overhangs"]
    assert d["unsupported_mm"] == 0 and d["excused_by_feature"] == {"Solid infill": pytest.approx(2.2, abs=0.25)}
    assert main(["verify", str(f), "--strict", "--bridge-span-mm", "0"]) == 1
    assert "overhang" in capsys.readouterr().out
    assert main(["verify", str(f), "--bridge-span-mm", "-1"]) == 2
    assert "bridge span" in capsys.readouterr().err


def test_the_summary_line_gives_the_bridges_apart():
    p = _anchors(Program(), 3.0)
    p.path([(44.7, 52), (48.3, 52)], label="Solid infill")
    r = _check(p)
    assert r.summary() == ("overhangs: none (every extrusion within 45 deg of the layer below, or one of "
                           "2 mm of straight bridges anchored at both ends)")
    q = _anchors(Program(), 3.0)
    q.path([(44.7, 52), (48.3, 52)], label="Solid infill")
    q.path([(47, 55), (50, 55)], label="Solid infill")             # from over the gap, off the anchor
    r = _check(q)
    assert r.summary().startswith("overhangs: 2.") and r.summary().endswith("; 2 mm of straight bridges anchored "
                                                                           "at both ends allowed")


def test_a_loop_goes_on_through_its_seam():
    # a loop round two anchors 3 mm apart, its seam over the gap: the span through the seam is a
    # bridge; the same path not closed (its last move stopping short) has two free ends
    p = _anchors(Program(), 3.0)
    p.path([(46.5, 50), (48, 50), (48, 54), (45, 54), (45, 50), (46.5, 50)], label="Support material")
    r = _check(p)
    assert r.unsupported_mm == 0, r.summary()
    assert r.excused_bridge_mm == pytest.approx(2 * (3 - 2 * 0.425), abs=0.3)
    q = _anchors(Program(), 3.0)
    q.path([(46.5, 50), (48, 50), (48, 54), (45, 54), (45, 50), (46.2, 50)], label="Support material")
    assert _check(q).unsupported_mm == pytest.approx(3 - 2 * 0.425 - 0.3, abs=0.3)

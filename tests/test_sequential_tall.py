"""One by one with parts taller than the gantry clearance: the pairwise rule, the Y column, the
verifier's gantry band."""

from __future__ import annotations

import dataclasses
import re

import numpy as np
import pytest
import trimesh
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hybridfab.additive.layout import column_centres
from hybridfab.additive.plan import StrategyImpossible, move_settings, order_islands, plan_plate
from hybridfab.additive.sequence import descend_early
from hybridfab.additive.slicing import slice_mesh
from hybridfab.additive.strategy import column_gap_mm, pair_conflict, sequential_order
from hybridfab.additive.transitions import Clearance, MoveTimer, move_waypoints
from hybridfab.config.plan import PlanSettings
from hybridfab.config.slicing import SliceSettings
from hybridfab.gcode.parser import parse_gcode
from hybridfab.gcode.verify import Verifier
from hybridfab.machine import Head, load_machine
from hybridfab.toolpath import Plate

DESKTOP = load_machine("desktop")
SLICE = SliceSettings(perimeters=1, top_layers=1, bottom_layers=1, infill_density=0.2, layer_height_mm=0.3,
                      first_layer_height_mm=0.3)
FAST = PlanSettings(estimate=False, tsp_solver=None, band_divisors=(1,))


def low_gantry(clearance_mm: float):
    """The desktop profile with the gantry lowered, so that few-mm parts are "tall"."""
    boxes = tuple(dataclasses.replace(b, z_min_mm=clearance_mm) if b.spans_x else b for b in DESKTOP.head.boxes)
    return dataclasses.replace(DESKTOP, head=Head(boxes))


def make_plate(shapes, machine):
    """shapes: (kind, size_mm, height_mm, x, y) -> a sliced Plate, names, footprints, heights."""
    parts = []
    for i, (_, size, h, x, y) in enumerate(shapes):
        mesh = trimesh.creation.box((size, size, h))
        mesh.apply_translation((x, y, h / 2))
        parts.append(order_islands(slice_mesh(mesh, SLICE, machine, name=f"p{i}", cooling=False)))
    return Plate(parts), [p.name for p in parts], [p.footprint() for p in parts], [p.height_mm for p in parts]

BOXES = DESKTOP.head.boxes          # extruder +-20 mm from the tip, gantry y -20..20 from 20 mm


def rect(x, y, size=34.0):
    return (x, y, x + size, y + size)


def test_a_tall_part_behind_beside_or_in_front_of_the_next():
    H = [100.0, 100.0]
    a = rect(100, 100)
    # behind (larger Y), 25 mm apart: outside the gantry's 20 mm band (+1 mm margin)
    assert pair_conflict(0, 1, H, [a, rect(100, 159)], BOXES) is None
    # in front (smaller Y), 25 mm apart: the same
    assert pair_conflict(0, 1, H, [a, rect(100, 41)], BOXES) is None
    # beside in X, 60 mm away: the extruder misses, the gantry spans X and hits
    b = pair_conflict(0, 1, H, [a, rect(194, 100)], BOXES)
    assert b is not None and b.name == "gantry"
    # in front but only 15 mm away: the extruder box (from the tip up) hits first
    b = pair_conflict(0, 1, H, [a, rect(100, 51)], BOXES)
    assert b is not None and b.name == "extruder"
    # a short finished part (10 mm, below the gantry's 20 mm - 1 mm) beside the next is safe
    assert pair_conflict(0, 1, [10.0, 100.0], [a, rect(194, 100)], BOXES) is None
    # ... but not the other way round: the rule depends on the order
    assert pair_conflict(1, 0, [10.0, 100.0], [a, rect(194, 100)], BOXES).name == "gantry"


def test_order_follows_the_pairwise_constraints():
    # the tall part stands beside the short one (same Y band): the short one must go first even
    # though it is listed second; the third part is behind in Y and goes last (tallest)
    H = [100.0, 10.0, 120.0]
    bb = [rect(100, 40), rect(194, 40), rect(100, 150)]
    order, top, why = sequential_order(H, DESKTOP, 1.0, ["tall", "short", "back"], bb)
    assert why == "" and list(order) == [1, 0, 2] and top == 100
    # two tall parts side by side in X: no order works; the reason names the pair and the box
    order, _, why = sequential_order([100.0, 90.0], DESKTOP, 1.0, ["left", "right"],
                                     [rect(20, 80), rect(190, 80)])
    assert "right and left cannot be printed one after the other in either order" in why
    assert "head box 'gantry' (20 mm above the tip)" in why and "move them apart along Y" in why


def test_column_layout_separates_every_ordered_pair():
    sizes = np.array([[34.0, 34.0], [20.0, 30.0], [34.0, 34.0]])
    H = [100.0, 60.0, 80.0]
    gap = column_gap_mm(DESKTOP, 80.0)
    assert gap == 21
    order, _, why = sequential_order(H, DESKTOP, 1.0, ["a", "b", "c"], sizes_mm=sizes)
    assert why == "" and list(order) == [1, 2, 0]
    c = column_centres(sizes, order, gap, (250.0, 210.0), 3.0)
    bb = np.c_[c - sizes / 2, c + sizes / 2]
    assert np.all(bb[:, :2] >= 3 - 1e-9) and np.all(bb[:, 2] <= 247) and np.all(bb[:, 3] <= 207)
    # printed in order along Y: no box reaches an earlier part
    for i, j in zip(order[:-1], order[1:]):
        assert bb[j, 1] - bb[i, 3] == pytest.approx(gap)
    o2, _, why = sequential_order(H, DESKTOP, 1.0, ["a", "b", "c"], bb)
    assert why == "" and list(o2) == list(order)
    # the column does not fit: the reason says how much Y it needs
    assert column_centres(np.tile([34.0, 34.0], (6, 1)), range(6), gap, (250.0, 210.0), 3.0) is None


def _square(x0, y0, size, z):
    pts = [(x0, y0), (x0 + size, y0), (x0 + size, y0 + size), (x0, y0 + size), (x0, y0)]
    return [f"G1 X{x:.2f} Y{y:.2f} Z{z:.2f} E0.5" for x, y in pts[1:]], pts[0]


def _two_part_gcode(b_xy) -> str:
    """Part A (a 20 mm square wall, 30 mm tall, at x 40 y 50) then part B (one layer) at ``b_xy``."""
    lines = ["G21", "G90", "M83", "G1 Z0.2 F600"]
    for k in range(15):
        z = 0.2 + 2.0 * k
        body, (x, y) = _square(40, 50, 20, z)
        lines += [f"G0 X{x:.2f} Y{y:.2f} Z{z:.2f}"] + body
    lines.append("G0 Z31")
    bx, by = b_xy
    body, (x, y) = _square(bx, by, 20, 0.2)
    lines += [f"G0 X{x:.2f} Y{y:.2f} Z31", "G0 Z0.2"] + body
    return "\n".join(lines) + "\n"


def test_verifier_checks_the_gantry_as_a_band_in_y():
    v = Verifier(DESKTOP, cell_mm=0.5)
    # 25 mm behind A in Y and 140 mm away in X: outside the 40 mm band, no violation (a slab
    # model of the gantry would call this a collision)
    ok = v.verify(parse_gcode(_two_part_gcode((180, 95))))
    assert ok.ok, ok.violations[:3]
    # B moved 10 mm behind A: the gantry, 20 mm above the tip, passes over A's 30 mm
    bad = v.verify(parse_gcode(_two_part_gcode((180, 80))))
    assert not bad.ok and set(bad.counts) == {"head_collision"}
    assert all("'gantry'" in x.message for x in bad.violations)


def _sequential_column(machine, heights, size=16.0):
    """A plate in a one-by-one column (parts far apart in X, so only the gantry's band matters)."""
    ms = move_settings(FAST, SLICE)
    order, top, why = sequential_order(heights, machine, 1.0, [f"p{i}" for i in range(len(heights))],
                                       sizes_mm=np.full((len(heights), 2), size))
    assert why == ""
    gap = column_gap_mm(machine, top) + 1.0
    c = column_centres(np.full((len(heights), 2), size), order, gap, (machine.bed.x_mm, machine.bed.y_mm), 3)
    c[:, 0] = np.where(np.arange(len(heights)) % 2 == 0, 40.0, 200.0)   # alternate far left / right
    shapes = [("box", size, h, x, y) for h, (x, y) in zip(heights, c)]
    plate, names, fps, H = make_plate(shapes, machine)
    return plan_plate(plate, machine, fps, names, H, FAST, ms, requested="sequential")


def test_tall_parts_in_a_column_print_one_by_one_and_verify_clean():
    machine = low_gantry(5.0)          # 8 mm parts are taller than the 5 mm gantry clearance
    out = _sequential_column(machine, [8.0, 8.0, 6.0])
    assert out.schedule.strategy == "sequential" and out.schedule.transitions == 2
    assert out.verdict.ok, out.verdict.violations[:3]
    # the travel into the next part lifts above the part just finished (+ 1 mm hop), no higher,
    # and goes down as soon as the boxes clear it: its third waypoint lies before the target
    sched = out.schedule
    for i in np.flatnonzero(sched.inter):
        W = sched.waypoints[i]
        prev = sched.sequence[i - 1][0]
        assert W[1, 2] == pytest.approx([8.0, 8.0, 6.0][prev] + 1.0, abs=0.35)
        assert np.linalg.norm(W[2, :2] - W[3, :2]) > 1.0 and W[3, 2] < W[2, 2]


def test_early_descent_is_shorter_and_safe():
    machine = low_gantry(5.0)
    shapes = [("box", 16.0, 8.0, 40.0, 40.0), ("box", 16.0, 6.0, 200.0, 120.0)]
    plate, names, fps, H = make_plate(shapes, machine)
    clearance = Clearance(fps, machine)
    p = np.array([40.0, 40.0, 8.0])
    q = np.array([200.0, 120.0, 0.3])
    W = move_waypoints(p, q, 9.0)
    E = descend_early(W, clearance, np.array([8.0, 0.0]), 1.0)
    # lowered once the gantry's band (20 mm + 1 mm margin, 5 mm above the tip) has left the
    # 8 mm part 0 (y up to about 48) behind: at about y = 69, not at the target
    assert np.allclose(E[[0, 1, 3]], W[[0, 1, 3]]) and E[2, 2] == 9.0
    assert E[2, 1] == pytest.approx(fps[0].bounds[3] + 21, abs=0.1)
    timer = MoveTimer(machine, move_settings(FAST, SLICE))
    t = timer.times(np.array([W, E]), np.array([True, True]))
    assert t[1] < t[0]
    # a target under a box's reach of a finished part: no early descent (the move stays as it is)
    near = np.array([40.0, 62.0, 0.3])
    W2 = move_waypoints(p, near, 9.0)
    assert np.array_equal(descend_early(W2, clearance, np.array([8.0, 0.0]), 1.0), W2)


def _centre_y(text: str, part: int) -> float:
    m = parse_gcode(text).moves
    return float(np.mean(m.end[m.part == part, 1]))


def test_verifier_catches_a_planned_part_moved_into_the_band():
    machine = low_gantry(5.0)
    out = _sequential_column(machine, [8.0, 8.0])
    assert out.verdict.ok
    lines = out.gcode.splitlines()
    second = out.schedule.sequence[-1][0]
    label = f"printing object p{second}"
    start = next(i for i, t in enumerate(lines) if label in t)
    # the second part moves 12 mm toward the first in Y: now inside the gantry's band
    first = out.schedule.sequence[0][0]
    dy = -12.0 if _centre_y(out.gcode, second) > _centre_y(out.gcode, first) else 12.0

    def shift(t):
        return re.sub(r"(?<=\sY)(-?\d+\.?\d*)", lambda m: f"{float(m.group(1)) + dy:.3f}", t) \
            if t.startswith(("G0 ", "G1 ")) else t

    moved = "\n".join(lines[:start] + [shift(t) for t in lines[start:]]) + "\n"
    v = Verifier(machine).verify(parse_gcode(moved))
    assert not v.ok and "head_collision" in v.counts
    assert any("'gantry'" in x.message for x in v.violations)


@st.composite
def tall_plates(draw):
    n = draw(st.integers(2, 3))
    cells = draw(st.permutations(range(8)))[:n]
    shapes = []
    for c in cells:
        size = draw(st.floats(4.0, 8.0))
        h = draw(st.sampled_from([1.0, 2.2, 4.0, 7.0]))
        x, y = 30 + 60 * (c % 4), 30 + 40 * (c // 4) + draw(st.floats(0, 30))
        shapes.append(("box", size, h, x, y))
    return shapes


@settings(max_examples=8, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(tall_plates())
def test_every_sequential_plan_verifies_clean(shapes):
    """Parts above and below a 3 mm gantry clearance anywhere on the bed: the planner's one-by-one
    plan (when it finds one) has n - 1 transitions and the independent verifier finds nothing."""
    machine = low_gantry(3.0)
    plate, names, fps, H = make_plate(shapes, machine)
    ms = move_settings(FAST, SLICE)
    try:
        out = plan_plate(plate, machine, fps, names, H, FAST, ms, requested="sequential")
    except StrategyImpossible as exc:
        assert "cannot be printed one after the other" in str(exc) or "no one-by-one order" in str(exc)
        return
    assert out.schedule.transitions == len(shapes) - 1
    assert out.verdict.ok, out.verdict.violations[:3]


def test_unchanged_rule_for_a_machine_without_a_gantry_band():
    # the gantry made a slab (Y reach beyond the bed): the old rule falls out of the exact one
    boxes = tuple(dataclasses.replace(b, y_min_mm=-500, y_max_mm=500) if b.spans_x else b for b in BOXES)
    m = dataclasses.replace(DESKTOP, head=dataclasses.replace(DESKTOP.head, boxes=boxes))
    _, _, why = sequential_order([100.0, 100.0], m, 1.0, ["a", "b"], [rect(100, 10), rect(100, 160)])
    assert "head box 'gantry'" in why


def test_two_tower_example_lays_out_one_by_one_on_the_desktop_bed():
    from pathlib import Path

    from hybridfab.additive.layout import plan_layout
    from hybridfab.config.job import load_job

    job = load_job(Path(__file__).parents[1] / "examples" / "layout" / "two_towers.toml")
    lay = plan_layout(job)
    assert lay.strategy.name == "sequential" and lay.strategy.column_gap_mm == 26
    bb = np.array([p.min_rect for p in lay.parts])
    H = [p.height_mm for p in lay.parts]
    assert min(H) > 99
    # along Y, 26 mm apart, inside the 250 x 210 mm bed; the exact rule accepts the placement
    lo, hi = sorted(range(2), key=lambda k: bb[k, 1])
    assert bb[hi, 1] - bb[lo, 3] == pytest.approx(26, abs=1e-6)
    assert bb[:, :2].min() >= 0 and bb[:, 2].max() <= 250 and bb[:, 3].max() <= 210
    order, _, why = sequential_order(H, lay.machine, 1.0, ["a", "b"], bb)
    assert why == "" and len(order) == 2


def test_an_infeasible_plate_names_the_pair_and_the_box():
    machine = low_gantry(5.0)
    # two 8 mm parts side by side in X, 150 mm apart (the extruder misses): the gantry band
    # covers both Y ranges whichever is printed first
    plate, names, fps, H = make_plate([("box", 12.0, 8.0, 50.0, 100.0), ("box", 12.0, 7.0, 200.0, 104.0)],
                                      machine)
    with pytest.raises(StrategyImpossible, match=r"strategy 'sequential' is impossible on this plate: p1 and "
                                                 r"p0 cannot be printed one after the other in either order: "
                                                 r"head box 'gantry' \(5 mm above the tip\) reaches p1"):
        plan_plate(plate, machine, fps, names, H, FAST, move_settings(FAST, SLICE), requested="sequential")
    # the same parts 40 mm apart in Y: one by one, the lower first
    plate, names, fps, H = make_plate([("box", 12.0, 8.0, 50.0, 60.0), ("box", 12.0, 7.0, 200.0, 112.0)],
                                      machine)
    out = plan_plate(plate, machine, fps, names, H, FAST, move_settings(FAST, SLICE), requested="sequential")
    assert [k for k, _ in out.schedule.sequence][0] == 1 and out.schedule.transitions == 1 and out.verdict.ok


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.floats(5, 60), st.floats(5, 40), st.floats(1, 120)), min_size=2, max_size=6),
       st.sampled_from(["desktop", "hybrid-gantry"]))
def test_a_column_that_fits_is_always_a_valid_one_by_one_plate(parts, profile):
    """Whatever the sizes and heights: the layout's column, when it fits, passes the exact
    pairwise rule in the order the layout assumed."""
    machine = load_machine(profile)
    sizes = np.array([[w, d] for w, d, _ in parts])
    H = [h for _, _, h in parts]
    names = [f"p{i}" for i in range(len(parts))]
    order, top, why = sequential_order(H, machine, 1.0, names, sizes_mm=sizes)
    if why:
        return
    gap = max(column_gap_mm(machine, top), 6.0)
    c = column_centres(sizes, order, gap, (machine.bed.x_mm, machine.bed.y_mm), 3.0)
    if c is None:
        return
    bb = np.c_[c - sizes / 2, c + sizes / 2]
    o2, _, why2 = sequential_order(H, machine, 1.0, names, bb)
    assert why2 == ""
    # the layout's order is valid for the pairs: no box reaches an earlier part
    pos = {int(k): r for r, k in enumerate(order)}
    for i in range(len(H)):
        for j in range(len(H)):
            if i != j and pos[i] < pos[j]:
                assert pair_conflict(i, j, H, bb, machine.head.boxes) is None


def test_a_travel_above_the_z_travel_is_refused():
    # 100 mm parts under a 100.5 mm Z travel: the move between them must lift to 101 mm
    m = dataclasses.replace(DESKTOP, axes=dataclasses.replace(DESKTOP.axes, z_max_mm=100.5))
    assert m.limits[2][1] == 100.5
    _, _, why = sequential_order([100.0, 100.0], m, 1.0, ["a", "b"], [rect(100, 10), rect(100, 100)])
    assert why == ("the travel from a to b must lift to 101.0 mm, above the 100.5 mm Z travel of "
                   "machine 'desktop'")
    _, _, why = sequential_order([100.0, 100.0], DESKTOP, 1.0, ["a", "b"], [rect(100, 10), rect(100, 100)])
    assert why == ""


def test_short_parts_beside_the_tall_ones_print_one_by_one():
    """Two 24 mm parts and three 3 mm ones, 30 mm squares: all five in one column along Y would
    need 5 x 30 + 4 x 21 mm, more than the 210 mm bed; only the tall ones must stand apart along
    Y, so the sequential pack stage places them and the plan prints one by one, n - 1 moves,
    verified."""
    from formulations.pack.sequential import ClearanceBox, SequentialPackProblem
    from hybridfab.additive.strategy import evaluate_strategies
    from solvers import SolveOptions, get_solver

    H = [24.0, 3.0, 24.0, 3.0, 3.0]
    sizes = np.full((5, 2), 30.0)
    seq = evaluate_strategies(H, sizes, DESKTOP, spacing_mm=0.0)["sequential"]
    assert not isinstance(seq, str) and seq.column_gap_mm == 21
    boxes = tuple(ClearanceBox(b.name, b.z_min_mm, b.x_min_mm, b.x_max_mm, b.y_min_mm, b.y_max_mm, b.spans_x)
                  for b in DESKTOP.head.boxes)
    p = SequentialPackProblem(sizes, H, boxes, bed_mm=(250, 210), edge_mm=3, margin_mm=2.0)
    r = get_solver("sequential", "cpsat").solve(p, SolveOptions(time_limit_s=1.5))
    assert r.status.has_solution, r.log
    c = r.solution.centres
    shapes = [("box", 30.0, h, x, y) for h, (x, y) in zip(H, c)]
    plate, names, fps, heights = make_plate(shapes, DESKTOP)
    out = plan_plate(plate, DESKTOP, fps, names, heights, FAST, move_settings(FAST, SLICE), requested="sequential",
                     prefer_order=r.solution.order)
    assert out.schedule.transitions == 4 and out.verdict.ok, out.verdict.violations[:3]
    # printed in the stage's order
    seen = []
    for k, _ in out.schedule.sequence:
        if not seen or seen[-1] != k:
            seen.append(k)
    assert seen == list(r.solution.order)

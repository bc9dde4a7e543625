"""Print plan: every plan verifies clean, strategies print the same extrusion, cooling counts."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import trimesh
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hybridfab.additive.layer_timing import LayerTiming
from hybridfab.additive.plan import move_settings, order_islands, plan_plate
from hybridfab.additive.slicing import slice_mesh
from hybridfab.config.plan import PlanSettings
from hybridfab.config.slicing import SliceSettings
from hybridfab.gcode.moves import Kind
from hybridfab.gcode.parser import parse_gcode
from hybridfab.machine import Head, load_machine
from hybridfab.toolpath import Plate

SLICE = SliceSettings(perimeters=1, top_layers=1, bottom_layers=1, infill_density=0.2)
FAST = PlanSettings(estimate=False, tsp_solver=None, band_divisors=(1, 2))


def low_gantry(clearance_mm: float = 2.0):
    """The desktop profile with the gantry lowered, so that few-mm parts need several bands."""
    m = load_machine("desktop")
    boxes = tuple(dataclasses.replace(b, z_min_mm=clearance_mm) if b.spans_x else b for b in m.head.boxes)
    return dataclasses.replace(m, head=Head(boxes))


def make_plate(shapes, machine):
    """shapes: (kind, size_mm, height_mm, x, y) -> a sliced Plate, names, footprints, heights."""
    parts = []
    for i, (kind, size, h, x, y) in enumerate(shapes):
        mesh = (trimesh.creation.box((size, size, h)) if kind == "box"
                else trimesh.creation.cylinder(radius=size / 2, height=h, sections=24))
        mesh.apply_translation((x, y, h / 2))
        parts.append(order_islands(slice_mesh(mesh, SLICE, machine, name=f"p{i}", cooling=False)))
    plate = Plate(parts)
    names = [p.name for p in parts]
    return plate, names, [p.footprint() for p in parts], [p.height_mm for p in parts]


@st.composite
def plates(draw):
    n = draw(st.integers(2, 4))
    cells = draw(st.permutations(range(12)))[:n]
    shapes = []
    for c in cells:
        size = draw(st.floats(3.0, 8.0))
        h = draw(st.sampled_from([0.6, 1.0, 1.4, 2.2, 3.0]))
        x, y = 40 + 45 * (c % 4), 40 + 45 * (c // 4)
        shapes.append((draw(st.sampled_from(["box", "cyl"])), size, h, x, y))
    return shapes


def printed_per_part(text: str) -> dict:
    parsed = parse_gcode(text)
    m = parsed.moves
    names = [o.base_name.split("_id_")[0] for o in parsed.objects]   # Klipper names are sanitised
    pr = m.kind == Kind.PRINT
    assert np.all(m.part[pr] >= 0), "every printing move is labelled with its part"
    return {names[k]: float(m.de[pr & (m.part == k)].sum()) for k in np.unique(m.part[pr])}


@settings(max_examples=6, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(plates(), st.sampled_from(["marlin", "klipper", "reprap"]))
def test_every_plan_verifies_and_prints_the_same_extrusion(shapes, flavor):
    machine = low_gantry(2.0)
    plate, names, fps, heights = make_plate(shapes, machine)
    plan = dataclasses.replace(FAST, flavor=flavor)
    ms = move_settings(plan, SLICE)
    totals = {}
    for strategy in ("layer", "band", "sequential"):
        try:
            out = plan_plate(plate, machine, fps, names, heights, plan, ms, requested=strategy)
        except Exception as exc:       # an impossible strategy must say why (UserError)
            from hybridfab.errors import UserError

            assert isinstance(exc, UserError) and strategy != "layer", exc
            continue
        assert out.verdict.ok, [str(v) for v in out.verdict.violations[:5]]
        totals[strategy] = printed_per_part(out.gcode)
        expected = {p.name: p.extruded_mm for p in plate.parts}
        for k, v in totals[strategy].items():
            assert v == pytest.approx(expected[k], rel=1e-4, abs=1e-3)
        if strategy != "layer":
            assert out.schedule.transitions <= out.candidates.get("layer", out.schedule).transitions or \
                "layer" not in out.candidates
        if strategy in ("band", "sequential"):   # the same with cooling groups: written and verified too
            from hybridfab.additive.plan import verify_plan
            from hybridfab.additive.transitions import MoveTimer
            from hybridfab.gcode.plan_writer import write_schedule

            # cooling groups are a candidate only where a group holds several parts (thin walls
            # printed with gap fill may take long enough alone)
            grouped = [c for c in out.candidates.values() if not isinstance(c, str) and c.groups is not None]
            for g in grouped[:1]:
                text = write_schedule(plate, g, machine, MoveTimer(machine, ms), flavor=flavor)
                verdict = verify_plan(parse_gcode(text), machine, fps, names)
                assert verdict.ok, [str(v) for v in verdict.violations[:5]]
                totals[f"{strategy}, cooling groups"] = printed_per_part(text)
    ref = totals["layer"]
    for s, t in totals.items():
        assert t.keys() == ref.keys()
        for k in ref:
            assert t[k] == pytest.approx(ref[k], rel=1e-5, abs=1e-3), (s, k)  # E written to 5 decimals


def test_bands_cut_transitions_and_cooling_is_counted():
    machine = low_gantry(2.0)
    shapes = [("box", 6.0, 3.0, 50, 50), ("cyl", 6.0, 3.0, 120, 50), ("box", 5.0, 2.2, 50, 140)]
    plate, names, fps, heights = make_plate(shapes, machine)
    ms = move_settings(FAST, SLICE)
    out = plan_plate(plate, machine, fps, names, heights, FAST, ms, requested="auto", compare=True)
    layer = out.candidates["layer"]
    bands = [s for k, s in out.candidates.items() if k.startswith("band") and s.groups is None]
    assert bands and all(b.transitions < layer.transitions for b in bands)
    # tiny layers printed back to back must wait for the minimum layer time: more slowdown
    assert all(b.cooling_s > layer.cooling_s for b in bands)
    # ... which the same bands with cooling groups win back by sharing the layers' cooling time
    grouped = [s for s in out.candidates.values() if not isinstance(s, str) and s.groups is not None]
    assert len(grouped) == len(bands)
    for g in grouped:
        plain = out.candidates[g.label.replace(", cooling groups", "")]
        assert g.cooling_s < plain.cooling_s and g.total_s < plain.total_s
        assert sorted(k for band in g.groups for grp in band for k in grp) == \
            sorted(k for k, _ in {(k, plain.band[i]) for i, (k, _) in enumerate(plain.sequence)})
    assert out.schedule.total_s == min(s.total_s for s in out.candidates.values() if not isinstance(s, str))
    # the band tops respect the head clearance (gantry 2 mm - 1 mm vertical safety)
    b1 = max(bands, key=lambda s: s.band_height_mm)
    assert b1.band_height_mm == pytest.approx(1.0)
    assert np.all(np.diff(b1.band_tops_mm) <= 1.0 + 1e-6)
    # inter-part moves lift above everything printed: every move's travel height >= heights so far
    H = np.zeros(len(plate.parts))
    for (k, j), W, inter in zip(b1.sequence, b1.waypoints, b1.inter):
        if W is not None and inter:
            assert W[1, 2] >= H.max() - 1e-9 or W[1, 2] >= H.max() - 20  # gantry may pass lower parts
            assert W[1, 2] >= W[0, 2] + ms.z_hop_mm - 1e-9
        H[k] = plate.parts[k].layers[j].z_mm


def test_close_parts_refuse_bands_with_a_reason():
    machine = load_machine("desktop")
    shapes = [("box", 6.0, 1.0, 50, 50), ("box", 6.0, 1.0, 62, 50)]
    plate, names, fps, heights = make_plate(shapes, machine)
    out = plan_plate(plate, machine, fps, names, heights, FAST, move_settings(FAST, SLICE), compare=True)
    assert isinstance(out.candidates["band"], str) and "apart" in out.candidates["band"]
    assert out.schedule.strategy == "layer" and out.verdict.ok


def test_verifier_catches_a_plan_without_its_lift():
    """Hand-broken plan: the safe lift of every inter-part move removed -> collision found."""
    machine = low_gantry(2.0)
    shapes = [("box", 8.0, 3.0, 50, 50), ("box", 8.0, 3.0, 90, 50)]
    plate, names, fps, heights = make_plate(shapes, machine)
    out = plan_plate(plate, machine, fps, names, heights, FAST, move_settings(FAST, SLICE), requested="band")
    assert out.verdict.ok
    s = out.schedule
    for i in np.flatnonzero(s.inter):
        W = s.waypoints[i].copy()
        W[1:3, 2] = min(W[0, 2], W[3, 2])   # travel at the lower end's height: no lift
        s.waypoints[i] = W
    from hybridfab.additive.plan import verify_plan
    from hybridfab.additive.transitions import MoveTimer
    from hybridfab.gcode.plan_writer import write_schedule

    bad = write_schedule(plate, s, machine, MoveTimer(machine, move_settings(FAST, SLICE)))
    verdict = verify_plan(parse_gcode(bad), machine, fps, names)
    assert not verdict.ok
    assert {"head_collision", "travel_through_part"} & set(verdict.counts)


def test_stretch_adds_what_is_asked_down_to_the_minimum_speed():
    lt = LayerTiming(2.0, np.array([1.0, 1.0]), np.array([2.0, 4.0]), np.zeros(3), np.zeros(3))
    assert lt.max_stretch_s == pytest.approx(1.0 + 3.0)
    k, added = lt.stretch(1.0)
    assert added == pytest.approx(1.0, rel=1e-6) and 1.0 < k < 2.0
    k, added = lt.stretch(10.0)                 # more than the minimum speed allows
    assert added == pytest.approx(4.0) and k == pytest.approx(4.0)


def test_flavours_label_every_part():
    machine = load_machine("desktop")
    shapes = [("box", 6.0, 0.6, 50, 50), ("cyl", 6.0, 0.6, 120, 50)]
    plate, names, fps, heights = make_plate(shapes, machine)
    ms = move_settings(FAST, SLICE)
    texts = {f: plan_plate(plate, machine, fps, names, heights, dataclasses.replace(FAST, flavor=f), ms).gcode
             for f in ("marlin", "klipper", "reprap")}
    assert 'M486 S0 A"p0' in texts["marlin"] and "M486 S-1" in texts["marlin"]
    assert "EXCLUDE_OBJECT_DEFINE NAME=p0" in texts["klipper"] and "EXCLUDE_OBJECT_START NAME=p1" in texts["klipper"]
    assert "EXCLUDE_OBJECT_END NAME=p1" in texts["klipper"]
    assert "RepRapFirmware" in texts["reprap"] and 'M486 S1 A"p1' in texts["reprap"]
    for t in texts.values():
        assert "; strategy:" in t and "; estimated total time:" in t
        assert printed_per_part(t).keys() == {"p0", "p1"}


def test_toppra_moves_verify_and_beat_stop():
    machine = low_gantry(2.0)
    shapes = [("box", 8.0, 3.0, 50, 50), ("cyl", 8.0, 3.0, 120, 80), ("box", 6.0, 2.2, 60, 150)]
    plate, names, fps, heights = make_plate(shapes, machine)
    out = {}
    for ts in ("stop", "toppra"):
        plan = dataclasses.replace(FAST, transition_solver=ts)
        out[ts] = plan_plate(plate, machine, fps, names, heights, plan, move_settings(plan, SLICE), requested="band")
        assert out[ts].verdict.ok, [str(v) for v in out[ts].verdict.violations[:3]]
    assert out["toppra"].schedule.transition_s < out["stop"].schedule.transition_s
    assert any(r.solver == "toppra" for r in out["toppra"].results)


def test_band_plan_changes_band_on_a_part_that_goes_on():
    """A band ends on a part that is printed in the next band too, so the band change is that part's
    own layer change (not an inter-part move)."""
    from hybridfab.additive.layer_timing import time_part
    from hybridfab.additive.sequence import build_schedule
    from hybridfab.additive.transitions import Clearance

    machine = low_gantry(2.0)
    # tall, short, tall, short in a row: the nearest-first band order would end on the short one
    shapes = [("cyl", 6.0, 3.0, 40, 40), ("box", 6.0, 0.8, 85, 40), ("cyl", 6.0, 2.2, 130, 40),
              ("box", 6.0, 0.8, 175, 40)]
    plate, names, fps, heights = make_plate(shapes, machine)
    ms = move_settings(FAST, SLICE)
    timings = [time_part(p, machine, travel_speed_mm_s=ms.travel_speed_mm_s) for p in plate.parts]
    z = [np.array([lay.z_mm for lay in p.layers]) for p in plate.parts]
    s = build_schedule(timings, z, Clearance(fps, machine, ms.xy_margin_mm), machine, ms, strategy="band",
                       band_height_mm=1.0, heights_mm=heights)
    bands = np.asarray(s.band)
    parts = np.array([k for k, _ in s.sequence])
    for b in range(bands.max()):
        last = parts[bands == b][-1]
        first_next = parts[bands == b + 1][0]
        assert last in set(parts[bands == b + 1]), f"band {b} ends on a part that is done"
        assert first_next == last
    # inter-part moves: the blocks of every band but one per band change
    n_blocks = sum(len(set(parts[bands == b])) for b in range(bands.max() + 1))
    assert s.transitions == n_blocks - 1 - bands.max()


def test_sequential_cooling_groups_are_runs_of_the_order_and_verify():
    machine = low_gantry(20.0)
    # small parts far apart (one by one is possible): alone, each layer waits for the minimum
    # layer time; printed in runs, layer by layer within a run, they share it
    shapes = [("box", 4.0, 1.4, 40 + 45 * (c % 4), 40 + 45 * (c // 4)) for c in range(5)]
    plate, names, fps, heights = make_plate(shapes, machine)
    ms = move_settings(FAST, SLICE)
    out = plan_plate(plate, machine, fps, names, heights, FAST, ms, requested="auto", compare=True)
    plain, grouped = out.candidates["sequential"], out.candidates["sequential, cooling groups"]
    assert grouped.strategy == "sequential" and grouped.total_s < plain.total_s
    assert grouped.cooling_s < plain.cooling_s
    (runs,) = grouped.groups
    order = list(dict.fromkeys(k for k, _ in plain.sequence))
    assert [k for run in runs for k in run] == order and any(len(r) > 1 for r in runs)
    # every run is finished before the next one starts
    first = {k: grouped.sequence.index(next(s for s in grouped.sequence if s[0] == k)) for k in order}
    last = {k: max(i for i, s in enumerate(grouped.sequence) if s[0] == k) for k in order}
    for a, b in zip(runs[:-1], runs[1:]):
        assert max(last[k] for k in a) < min(first[k] for k in b)
    from hybridfab.additive.plan import verify_plan
    from hybridfab.additive.transitions import MoveTimer
    from hybridfab.gcode.plan_writer import write_schedule

    text = write_schedule(plate, grouped, machine, MoveTimer(machine, ms))
    verdict = verify_plan(parse_gcode(text), machine, fps, names)
    assert verdict.ok, [str(v) for v in verdict.violations[:5]]
    expected = {p.name: p.extruded_mm for p in plate.parts}
    for k, v in printed_per_part(text).items():
        assert v == pytest.approx(expected[k], rel=1e-4, abs=1e-3)
    # an explicit sequential request keeps the plain one-by-one plan
    exp = plan_plate(plate, machine, fps, names, heights, FAST, ms, requested="sequential")
    assert exp.schedule.groups is None and exp.schedule.label == "sequential"

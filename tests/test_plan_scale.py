"""What makes a 100-part plate plan fast must not change its answers: the verifier's footprint
masks over their bounding box only and its running maximum, layer times shared by translated
copies, the memoised cooling-group model and the band orders' programme run once per layout.
Each is compared with the straightforward computation it replaces."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from matplotlib.path import Path as MplPath

from hybridfab.additive.layer_timing import time_part, time_parts
from hybridfab.additive.plan import move_settings, plan_plate, verify_plan
from hybridfab.additive.sequence import build_schedule
from hybridfab.additive.transitions import Clearance, MoveTimer
from hybridfab.gcode import checks
from hybridfab.gcode.parser import parse_gcode
from hybridfab.gcode.plan_writer import write_schedule
from hybridfab.gcode.verify import PartFootprint, Verifier, _Grid
from hybridfab.machine import load_machine
from tests.test_plan_sequence import FAST, SLICE, low_gantry, make_plate

DESKTOP = load_machine("desktop")


def _full_grid_masks(grid, parts, names):
    """The footprint masks as the verifier first computed them: every cell centre of the grid
    tested against every polygon (in the (mask, row, column) form the checks take)."""
    ys = grid.y0 + (np.arange(grid.ny) + 0.5) * grid.cell
    xs = grid.x0 + (np.arange(grid.nx) + 0.5) * grid.cell
    cx, cy = np.meshgrid(xs, ys)
    centres = np.c_[cx.ravel(), cy.ravel()]
    out = {}
    for fp in parts:
        idx = checks._match_label(fp.name, names)
        if idx is None:
            continue
        inside = MplPath(fp.polygon).contains_points(centres).reshape(grid.ny, grid.nx)
        if inside.any():
            out[idx] = (inside, 0, 0)
    return out


@settings(max_examples=30, deadline=None)
@given(st.lists(st.tuples(st.floats(-40, 290), st.floats(-40, 250), st.floats(0.3, 60), st.floats(0.3, 60),
                          st.floats(0, 3.1)), min_size=1, max_size=4),
       st.sampled_from([0.5, 1.0, 2.0]))
def test_footprint_masks_equal_the_full_grid_test(rects, cell):
    # rotated rectangles anywhere, partly or wholly off the grid included
    grid = _Grid(DESKTOP, cell)
    parts = []
    for i, (x, y, w, h, a) in enumerate(rects):
        c, s = np.cos(a), np.sin(a)
        corners = np.array([[-w, -h], [w, -h], [w, h], [-w, h]]) / 2 @ np.array([[c, s], [-s, c]]) + (x, y)
        parts.append(PartFootprint(f"p{i}", corners))
    names = [p.name for p in parts]
    fast = checks._part_masks(grid, parts, names)
    full = _full_grid_masks(grid, parts, names)
    assert set(fast) == set(full)
    for k, (sub, y0, x0) in fast.items():
        whole = np.zeros((grid.ny, grid.nx), dtype=bool)
        whole[y0:y0 + sub.shape[0], x0:x0 + sub.shape[1]] = sub
        assert np.array_equal(whole, full[k][0])


@settings(max_examples=20, deadline=None)
@given(st.integers(0, 2 ** 31))
def test_running_maximum_is_the_maps_maximum(seed):
    rng = np.random.default_rng(seed)
    grid = _Grid(DESKTOP, 2.0)
    for _ in range(int(rng.integers(1, 10))):
        if rng.random() < 0.5:
            xy = rng.uniform([0, 0], [250, 210], (int(rng.integers(1, 30)), 2))
            grid.raise_to(xy, rng.uniform(0, 50, len(xy)), np.zeros(len(xy), dtype=np.int64))
        else:
            sub = rng.random((int(rng.integers(1, 9)), int(rng.integers(1, 9)))) < 0.6
            grid.raise_window(sub, int(rng.integers(0, grid.ny - 10)), int(rng.integers(0, grid.nx - 10)),
                              float(rng.uniform(0, 50)), 1)
        assert grid.hmax == grid.h.max()


def _plate_gcode():
    machine = low_gantry(2.0)
    shapes = [("box", 8.0, 3.0, 50, 50), ("cyl", 8.0, 3.0, 90, 50), ("box", 6.0, 1.4, 130, 90)]
    plate, names, fps, heights = make_plate(shapes, machine)
    out = plan_plate(plate, machine, fps, names, heights, FAST, move_settings(FAST, SLICE), requested="band")
    return machine, plate, names, fps, out


def _verdicts(monkeypatch, text, machine, fps, names):
    fast = verify_plan(parse_gcode(text), machine, fps, names).to_dict()
    with monkeypatch.context() as mp:
        mp.setattr(checks, "_part_masks", _full_grid_masks)
        ref = verify_plan(parse_gcode(text), machine, fps, names).to_dict()
    return fast, ref


def test_planted_violation_verdict_unchanged(monkeypatch):
    machine, plate, names, fps, out = _plate_gcode()
    fast, ref = _verdicts(monkeypatch, out.gcode, machine, fps, names)
    assert fast == ref and fast["ok"]
    # plant a violation: the inter-part moves without their lift
    s = out.schedule
    for i in np.flatnonzero(s.inter):
        W = s.waypoints[i].copy()
        W[1:3, 2] = min(W[0, 2], W[3, 2])
        s.waypoints[i] = W
    bad = write_schedule(plate, s, machine, MoveTimer(machine, move_settings(FAST, SLICE)))
    fast, ref = _verdicts(monkeypatch, bad, machine, fps, names)
    assert not fast["ok"] and {"head_collision", "travel_through_part"} & set(fast["counts"])
    assert fast == ref
    # a travel through the inside of a part's footprint, low: only the footprint says it is material
    lines = out.gcode.splitlines()
    fp = np.asarray(fps[0].exterior.coords)
    cx, cy = fp.mean(axis=0)
    last_print = max(i for i, line in enumerate(lines) if line.startswith("G1") and " E" in line)
    planted = lines[:last_print + 1] + ["G1 Z0.3 F600", f"G1 X{cx - 20:.3f} Y{cy:.3f} F9000",
                                        f"G1 X{cx + 20:.3f} Y{cy:.3f} F9000"] + lines[last_print + 1:]
    fast, ref = _verdicts(monkeypatch, "\n".join(planted) + "\n", machine, fps, names)
    assert fast == ref
    assert any(v["kind"] == "travel_through_part" and v["line"] == last_print + 4 for v in fast["violations"])


def test_copies_share_the_layer_timing_of_the_part_they_were_moved_from():
    machine = low_gantry(2.0)
    plate, names, fps, heights = make_plate([("cyl", 8.0, 1.4, 50, 50)], machine)
    base = plate.parts[0]
    once = base.translated(30.0, 7.5)
    twice = once.translated(-12.25, 40.0)
    parts = [base, once, twice]
    shared = time_parts(parts, machine)
    for p, ts in zip(parts, shared):
        own = time_part(p, machine)
        assert len(own) == len(ts)
        for a, b in zip(own, ts):
            assert np.array_equal(a.start, b.start, equal_nan=True) and np.array_equal(a.end, b.end, equal_nan=True)
            assert abs(a.time_s - b.time_s) <= 1e-9 * max(1.0, a.time_s)
            assert np.allclose(a.print_row_s, b.print_row_s, rtol=1e-12, atol=1e-12)
            assert np.array_equal(a.kmax, b.kmax)


def test_band_orders_memo_and_cooling_model_memo_change_nothing():
    from hybridfab.additive import cooling_groups

    machine = low_gantry(2.0)
    # small parts: alone their layers are shorter than the minimum layer time, grouped they share it
    shapes = [("box", 4.0, 2.2, 40 + 45 * (c % 4), 40 + 45 * (c // 4)) for c in range(6)]
    plate, names, fps, heights = make_plate(shapes, machine)
    ms = move_settings(FAST, SLICE)
    timings = time_parts(plate.parts, machine, travel_speed_mm_s=ms.travel_speed_mm_s)
    z = [np.array([lay.z_mm for lay in p.layers]) for p in plate.parts]
    clearance = Clearance(fps, machine, ms.xy_margin_mm)
    memo: dict = {}
    kw = dict(strategy="band", band_height_mm=1.0, heights_mm=heights)
    with_memo = [build_schedule(timings, z, clearance, machine, ms, memo=memo, groups=g, **kw) for g in (False, True)]
    assert memo   # the programme ran once and was reused
    original = cooling_groups._BandModel.cost
    try:
        cooling_groups._BandModel.cost = cooling_groups._BandModel._cost      # no memo of the model
        without = [build_schedule(timings, z, clearance, machine, ms, groups=g, **kw) for g in (False, True)]
    finally:
        cooling_groups._BandModel.cost = original
    assert with_memo[1].groups is not None and any(len(g) > 1 for band in with_memo[1].groups for g in band)
    for a, b in zip(with_memo, without):
        assert a.sequence == b.sequence and a.groups == b.groups
        assert a.total_s == b.total_s and a.transitions == b.transitions


def test_verifier_checks_are_timed():
    machine, plate, names, fps, out = _plate_gcode()
    v = Verifier(machine).verify(parse_gcode(out.gcode), [PartFootprint(n, np.asarray(f.exterior.coords)[:-1])
                                                          for n, f in zip(names, fps)])
    assert set(v.cpu_s) == {"limits", "extrusion", "collisions", "overhangs"}
    assert all(t >= 0 for t in v.cpu_s.values()) and "cpu_s" not in v.to_dict()
    assert {"verify", "verify.collisions", "parse", "gcode"} <= set(out.stage_cpu_s)


def test_overhang_check_in_a_forked_process_gives_the_same_verdict():
    machine, plate, names, fps, out = _plate_gcode()
    parsed = parse_gcode(out.gcode)
    parts = [PartFootprint(n, np.asarray(f.exterior.coords)[:-1]) for n, f in zip(names, fps)]
    here = Verifier(machine, parallel_rows=10 ** 12).verify(parsed, parts)
    forked = Verifier(machine, parallel_rows=0).verify(parsed, parts)
    assert here.overhangs is not None and here.overhangs.extruded_path_mm > 0
    assert forked.to_dict() == here.to_dict()


@settings(max_examples=200, deadline=None)
@given(st.lists(st.sampled_from([0.0, 1.0, -3.5, 1e-4, 4.9e-4, 5.2e-4, 100.0, np.inf, -np.inf, np.nan]),
                min_size=6, max_size=6), st.lists(st.floats(-1e-3, 1e-3), min_size=3, max_size=3))
def test_writers_closeness_test_is_numpys(values, jitter):
    from hybridfab.gcode.writer import _close

    a = np.array(values[:3])
    b = np.array(values[3:]) + np.array(jitter)
    for x, y in ((a, b), (a, a), (a, a + np.array(jitter))):
        assert _close(x, y) == bool(np.allclose(x, y, atol=5e-4, equal_nan=False))


def test_batched_feeds_equal_one_move_at_a_time():
    machine = load_machine("hybrid-gantry")
    timer = MoveTimer(machine, move_settings(FAST, SLICE))
    rng = np.random.default_rng(3)
    W = rng.uniform(-50, 50, (40, 4, 3))
    W[::5, 1] = W[::5, 0]            # zero-length segments
    W[::7, :, 2] = 3.0                # flat moves
    batch = timer.feeds(W)
    for w, f in zip(W, batch):
        assert np.array_equal(timer.feeds(w), f)
    # and the times (the cooling-group model prices its moves in batches)
    retract = np.arange(len(W)) % 3 == 0
    times = timer.times(W, retract)
    for w, r, t in zip(W, retract, times):
        assert timer.times(w[None], np.array([r]))[0] == t


def test_translated_path_equals_the_checked_construction():
    from dataclasses import replace

    from hybridfab.toolpath import Feature, Path

    p = Path.extrusion(np.array([[0.0, 0.0], [3.0, 1.0], [2.0, 5.0]]), 0.4, feature=Feature.PERIMETER,
                       width_mm=0.45, height_mm=0.2, speed_mm_s=40.0)
    q = p.translated(12.5, -3.25, 0.2)
    ref = replace(p, xyz=p.xyz + (12.5, -3.25, 0.2), e_mm=p.e_mm.copy(), feed_mm_s=p.feed_mm_s.copy(),
                  width_mm=p.width_mm.copy())
    assert type(q) is Path and q.feature is ref.feature and q.label == ref.label and q.before == ref.before
    for name in ("xyz", "e_mm", "feed_mm_s", "width_mm"):
        a, b = getattr(q, name), getattr(ref, name)
        assert a.dtype == b.dtype and a.shape == b.shape and np.array_equal(a, b)
        assert not np.shares_memory(a, getattr(p, name))
    assert q.height_mm == ref.height_mm


def _required_reference(c: Clearance, p, q, H, hop_mm, skip=None) -> float:
    """Clearance.required_mm as first written: every live part tested against every box's swept hull."""
    import shapely

    H = np.asarray(H, dtype=float)
    live = H > 0
    if skip is not None:
        live[skip] = False
    need = 0.0
    y0, y1 = min(p[1], q[1]), max(p[1], q[1])
    for box, (x0, x1, by0, by1) in c.boxes:
        cand = live & (H + hop_mm - box.z_min_mm > need)
        if not np.any(cand):
            continue
        if box.spans_x:
            hit = cand & (c.ymax >= y0 + by0) & (c.ymin <= y1 + by1)
        else:
            corners = np.array([[x0, by0], [x1, by0], [x1, by1], [x0, by1]])
            swept = shapely.MultiPoint(np.vstack([corners + p[:2], corners + q[:2]])).convex_hull
            hit = cand & np.array([bool(swept.intersects(poly)) for poly in c.polys])
        if np.any(hit):
            need = max(need, float(np.max(H[hit])) + hop_mm - box.z_min_mm)
    return need


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 2 ** 31))
def test_required_height_equals_the_hull_test_of_every_part(seed):
    import shapely

    rng = np.random.default_rng(seed)
    machine = load_machine(["desktop", "hybrid-gantry"][seed % 2])
    n = int(rng.integers(1, 9))
    span = np.array([machine.bed.x_mm, machine.bed.y_mm]) / (1 if seed % 3 else 6)
    fps = []
    for _ in range(n):
        c = rng.uniform(0, span)
        w, h = rng.uniform(2, 40, 2)
        fps.append(shapely.box(c[0] - w / 2, c[1] - h / 2, c[0] + w / 2, c[1] + h / 2)
                   if rng.random() < 0.8 else shapely.Polygon())
    clearance = Clearance(fps, machine, float(rng.uniform(0, 3)))
    for _ in range(10):
        H = np.where(rng.random(n) < 0.7, rng.uniform(0, 150, n), 0.0)
        p, q = np.r_[rng.uniform(0, span), 1.0], np.r_[rng.uniform(0, span), 2.0]
        hop = float(rng.choice([0.0, 0.6]))
        skip = int(rng.integers(0, n)) if rng.random() < 0.3 else None
        assert clearance.required_mm(p, q, H, hop, skip=skip) == _required_reference(clearance, p, q, H.copy(), hop,
                                                                                      skip)


@settings(max_examples=80, deadline=None)
@given(st.integers(0, 2 ** 31), st.integers(1, 40), st.sampled_from(["random", "grid", "line"]))
def test_footprint_equals_the_hull_of_the_extrusion_points(seed, n, shape):
    # the footprint reads the vertices as one line string: the same hull as the MultiPoint of
    # them (GEOS reads the same coordinates in the same order), collinear and repeated ones too
    import shapely

    from hybridfab.toolpath import Feature, Island, Layer, PartToolpath, Path

    rng = np.random.default_rng(seed)
    layers = []
    for k in range(int(rng.integers(1, 4))):
        if shape == "random":
            xy = rng.uniform(-20, 20, (n + 1, 2))
        elif shape == "grid":
            xy = rng.integers(0, 3, (n + 1, 2)).astype(float)
        else:
            xy = np.outer(rng.integers(0, 5, n + 1), [1.0, 2.0])
        p = Path.extrusion(xy, 0.2 * (k + 1), feature=Feature.PERIMETER, width_mm=0.45, height_mm=0.2,
                           speed_mm_s=40.0)
        layers.append(Layer(0.2 * (k + 1), 0.2, [Island([p])]))
    part = PartToolpath("p", layers)
    pts = np.vstack([lay.xy_points() for lay in layers])
    ref = shapely.MultiPoint(pts).convex_hull
    got = part.footprint()
    assert got.geom_type == ref.geom_type and got.equals_exact(ref, 0.0)
    assert part.footprint(1).equals_exact(shapely.MultiPoint(layers[0].xy_points()).convex_hull, 0.0)


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 2 ** 31))
def test_required_heights_of_many_moves_equal_one_move_at_a_time(seed):
    # the batch (the sequencer's band costs and moves) gives every move's own number: boxes
    # and hulls, empty outlines, touching moves, per-move heights, hops and skipped parts
    import shapely

    rng = np.random.default_rng(seed)
    machine = load_machine(["desktop", "hybrid-gantry"][seed % 2])
    n = int(rng.integers(1, 12))
    span = np.array([machine.bed.x_mm, machine.bed.y_mm]) / (1 if seed % 3 else 6)
    fps = []
    for _ in range(n):
        c = rng.uniform(0, span)
        r = rng.random()
        if r < 0.5:
            w, h = rng.uniform(2, 40, 2)
            fps.append(shapely.box(c[0] - w / 2, c[1] - h / 2, c[0] + w / 2, c[1] + h / 2))
        elif r < 0.9:
            fps.append(shapely.MultiPoint(c + rng.normal(0, 8, (12, 2))).convex_hull)
        else:
            fps.append(shapely.Polygon())
    clearance = Clearance(fps, machine, float(rng.uniform(0, 3)))
    K = 30
    P = np.c_[rng.uniform(0, span, (K, 2)), rng.uniform(0, 5, K)]
    Q = np.c_[rng.uniform(0, span, (K, 2)), rng.uniform(0, 5, K)]
    Q[::7] = P[::7]                                     # moves that stay put
    H = np.where(rng.random((K, n)) < 0.7, rng.uniform(0, 150, (K, n)), 0.0)
    hop = rng.choice([0.0, 0.6, 1.0], K)
    skip = np.where(rng.random(K) < 0.3, rng.integers(0, n, K), -1)
    got = clearance.required_many(P, Q, H, hop, skip=skip)
    for k in range(K):
        one = clearance.required_mm(P[k], Q[k], H[k], float(hop[k]), skip=int(skip[k]) if skip[k] >= 0 else None)
        assert got[k] == one
    same = clearance.required_many(P, Q, H[0], 0.6)     # one set of heights and one hop for all
    assert all(same[k] == clearance.required_mm(P[k], Q[k], H[0], 0.6) for k in range(K))


def _moves_reference(seq, timings, z, clearance, settings, n, start, descend):
    """The moves of a schedule as the sequencer first computed them, one item at a time."""
    from hybridfab.additive.sequence import descend_early
    from hybridfab.additive.transitions import move_waypoints

    H = np.zeros(n)
    W = np.zeros((len(seq), 4, 3))
    retract, inter, has_move = (np.zeros(len(seq), dtype=bool) for _ in range(3))
    prev = None if start is None else (None, np.asarray(start, dtype=float))
    for i, (k, j) in enumerate(seq):
        q = timings[k][j].start
        if prev is not None:
            kp, p = prev
            same = kp == k
            req = clearance.required_mm(p, q, H, settings.z_hop_mm if not same else 0.0, skip=k if same else None)
            if same:
                req = max(req, H[k])
            W[i] = move_waypoints(p, q, max(req, p[2], q[2]))
            if descend and not same:
                W[i] = descend_early(W[i], clearance, H, settings.z_hop_mm)
            has_move[i] = True
            retract[i] = (not same) or np.hypot(*(q[:2] - p[:2])) >= settings.retract_min_travel_mm
            inter[i] = kp is not None and not same
        H[k] = max(H[k], z[k][j])
        prev = (k, timings[k][j].end)
    return W, retract, inter, has_move


def test_moves_of_a_schedule_equal_one_item_at_a_time():
    # every strategy's moves in chunks of items (the heights the running maximum), small
    # chunks too, with and without a start point: the item-by-item loop's waypoints exactly
    from hybridfab.additive.layer_timing import time_parts
    from hybridfab.additive.sequence import _moves_along

    machine = low_gantry(2.0)
    shapes = [("box", 8, 3, 30, 40), ("cyl", 6, 5, 60, 45), ("box", 5, 2, 40, 90), ("cyl", 9, 4, 90, 100)]
    plate, names, fps, heights = make_plate(shapes, machine)
    ms = move_settings(FAST, SLICE)
    timings = time_parts(plate.parts, machine, travel_speed_mm_s=ms.travel_speed_mm_s)
    z = [np.array([lay.z_mm for lay in p.layers]) for p in plate.parts]
    clearance = Clearance(fps, machine, ms.xy_margin_mm)
    for strategy, dz in (("layer", None), ("band", 1.0), ("sequential", None)):
        s = build_schedule(timings, z, clearance, machine, ms, strategy=strategy, band_height_mm=dz, cooling=True,
                           heights_mm=heights, order=[2, 0, 3, 1] if strategy == "sequential" else None)
        for start, chunk in ((None, 2048), (None, 7), (np.array([5.0, 5.0, 0.0]), 5)):
            ref = _moves_reference(s.sequence, timings, z, clearance, ms, len(shapes), start, strategy == "sequential")
            got = _moves_along(s.sequence, timings, z, clearance, ms, len(shapes), start, strategy == "sequential",
                               chunk=chunk)
            assert s.transitions > 0 and all(np.array_equal(a, b) for a, b in zip(got, ref))


@pytest.mark.parametrize("machine_name, shapes", [
    ("desktop", [("box", 8, 3, 30, 40), ("cyl", 6, 5, 60, 45), ("box", 5, 2, 40, 90), ("cyl", 9, 4, 90, 100)]),
    ("low", [("box", 8, 3, 30, 40), ("cyl", 6, 5, 45, 45), ("box", 5, 2, 40, 60), ("box", 12, 1.5, 70, 30),
             ("cyl", 4, 4.5, 80, 80)]),
    ("hybrid-gantry", [("box", 10, 3, 100, 100), ("box", 10, 3, 116, 100), ("cyl", 8, 2.5, 100, 118)]),
])
def test_layer_lower_bound_is_below_the_layer_schedule(machine_name, shapes):
    # the bound auto uses to skip layer by layer: never above the schedule's total or moves
    from hybridfab.additive.layer_timing import time_parts
    from hybridfab.additive.sequence import layer_lower_bound

    machine = low_gantry(2.0) if machine_name == "low" else load_machine(machine_name)
    plate, names, fps, heights = make_plate(shapes, machine)
    ms = move_settings(FAST, SLICE)
    timings = time_parts(plate.parts, machine, travel_speed_mm_s=ms.travel_speed_mm_s)
    z = [np.array([lay.z_mm for lay in p.layers]) for p in plate.parts]
    clearance = Clearance(fps, machine, ms.xy_margin_mm)
    s = build_schedule(timings, z, clearance, machine, ms, strategy="layer", cooling=True, heights_mm=heights)
    lb, moves = layer_lower_bound(timings, z, clearance, machine, ms)
    assert s.print_s < lb <= s.total_s + 1e-9 * s.total_s and moves <= s.transitions
    # and it is close: the moves' share of it is most of the schedule's
    assert lb - s.print_s >= 0.5 * (s.transition_s)


def test_part_heights_of_copies_equal_their_own():
    from hybridfab.additive.plan import part_heights
    from hybridfab.toolpath import Plate

    machine = load_machine("desktop")
    plate, _, _, _ = make_plate([("box", 8, 3, 30, 40), ("cyl", 6, 5, 60, 45)], machine)
    a, b = plate.parts
    copies = [a, b, a.translated(20.0, 0.0), b.translated(0.0, 15.0).translated(3.0, 1.0), a.translated(1.0, 2.0, 0.6)]
    heights = part_heights(Plate(parts=copies))
    assert heights == [p.height_mm for p in copies] and heights[4] == a.height_mm + 0.6


def test_band_costs_travel_without_their_placement_and_get_it_back():
    # a worker's band orders' memo is pickled without the clearance and timings (the receiver
    # has them): after rebind the cost matrices are the ones it was built with
    import pickle

    from hybridfab.additive.layer_timing import time_parts

    machine = low_gantry(2.0)
    plate, names, fps, heights = make_plate([("box", 8, 3, 30, 40), ("cyl", 6, 5, 60, 45), ("box", 5, 4, 40, 90)],
                                            machine)
    ms = move_settings(FAST, SLICE)
    timings = time_parts(plate.parts, machine, travel_speed_mm_s=ms.travel_speed_mm_s)
    z = [np.array([lay.z_mm for lay in p.layers]) for p in plate.parts]
    clearance = Clearance(fps, machine, ms.xy_margin_mm)
    memo: dict = {}
    build_schedule(timings, z, clearance, machine, ms, strategy="band", band_height_mm=1.0, heights_mm=heights,
                   memo=memo)
    (orders, costs), = memo.values()
    back = pickle.loads(pickle.dumps(costs))
    assert len(costs) >= 2 and all(getattr(c, "clearance", None) is None for c in back)
    for c, b in zip(costs, back):
        b.rebind(timings, clearance)
        p = timings[c.parts[-1]][0].end
        assert np.array_equal(b.matrix(p, c.parts[-1]), c.matrix(p, c.parts[-1]))
        assert np.array_equal(b.inner, c.inner)

"""``strategy = "auto"`` chooses the (layout, strategy) pair by total time: one layout per
strategy that can be feasible, each packed for its own collision regions, every schedule on
each timed with the same model; the table is in plan.json."""

from __future__ import annotations

import json

import numpy as np
import trimesh

from hybridfab.cli import main

JOB = """machine = "{machine}"
[[parts]]
mesh = "cube.stl"
orient = "keep"
copies = 4
[layout]
time_limit_s = 0.5
strategy = "{strategy}"
[slicing]
layer_height_mm = 0.3
first_layer_height_mm = 0.3
[plan]
band_divisors = [1]
tsp_solver = ""
"""


def _plan(tmp_path, strategy: str, machine: str = "hybrid-gantry", size_mm: float = 12) -> dict:
    trimesh.creation.box((size_mm, size_mm, 3)).apply_translation((0, 0, 1.5)).export(tmp_path / "cube.stl")
    (tmp_path / "job.toml").write_text(JOB.format(strategy=strategy, machine=machine))
    assert main(["plan", str(tmp_path / "job.toml"), "--out", str(tmp_path / "o"), "--quiet"]) == 0
    return json.loads((tmp_path / "o" / "plan.json").read_text())


def test_auto_tries_a_layout_per_strategy_and_keeps_the_least_total_time(tmp_path):
    d = _plan(tmp_path, "auto")
    table = d["auto_table"]
    assert {r["layout"] for r in table} == {"layer", "band", "sequential"}
    feasible = [r for r in table if "total_time_s" in r]
    best = min(feasible, key=lambda r: r["total_time_s"])
    chosen = [r for r in table if r["chosen"]]
    assert len(chosen) == 1 and chosen[0]["total_time_s"] == best["total_time_s"]
    assert d["total_time_s"] <= best["total_time_s"] + 1e-6
    # the small parts are packed tight for layer by layer: bands and one-by-one do not fit there
    tight = [r for r in table if r["layout"] == "layer"]
    assert any(r["strategy"] == "band" and "infeasible" in r for r in tight)
    # the plan is the one on the chosen layout, fewer moves than layer by layer, and verified
    layer = next(r for r in tight if r["strategy"] == "layer")
    assert chosen[0]["layout"] != "layer" and d["transitions"] <= layer["transitions"] / 10
    assert d["layout"]["strategy"]["name"] == chosen[0]["layout"]
    assert d["verdict"]["ok"]
    assert "auto over 3 layouts" in d["strategy"]["reason"]


def test_auto_takes_the_tight_layout_when_layer_by_layer_there_is_faster(tmp_path):
    # desktop: small cubes whose layers are shorter than the minimum layer time. The estimate
    # ranks one by one first, but printed one by one (or in bands) every layer waits to cool;
    # layer by layer is fastest, and fastest of all on the layout packed tight for it
    d = _plan(tmp_path, "auto", machine="desktop", size_mm=10)
    table = d["auto_table"]
    by = {(r["layout"], r["strategy"]): r for r in table}
    tight = by[("layer", "layer")]
    assert tight["chosen"] and d["layout"]["strategy"]["name"] == "layer"
    assert tight["spacing_mm"][0] < by[("sequential", "layer")]["spacing_mm"][0]
    wide = [r["total_time_s"] for r in table if r["layout"] == "sequential" and "total_time_s" in r]
    assert tight["total_time_s"] < min(wide)
    assert d["total_time_s"] <= tight["total_time_s"] + 1e-6 and d["verdict"]["ok"]


def test_explicit_strategy_keeps_one_layout(tmp_path):
    d = _plan(tmp_path, "layer")
    assert "auto_table" not in d and d["strategy"]["name"] == "layer"
    assert d["layout"]["strategy"]["name"] == "layer"


def test_the_summary_prints_the_table():
    from hybridfab.commands.plan import summary_lines

    table = [{"layout": "layer", "spacing_mm": [6.0, 6.0], "strategy": "layer", "transitions": 90,
              "total_time_s": 600.0, "chosen": False},
             {"layout": "band", "spacing_mm": [36.0, 36.0], "strategy": "band 39 mm", "transitions": 4,
              "total_time_s": 540.0, "chosen": True},
             {"layout": "sequential", "spacing_mm": None, "strategy": "sequential", "infeasible": "no room"}]
    d = {"strategy": {"label": "band 39 mm", "reason": "r"}, "print_time_s": 1, "cooling_s": 0,
         "transitions": 4, "transition_time_s": 1, "total_time_s": 540.0, "auto_table": table}
    lines = summary_lines(d, "o")
    rows = [ln for ln in lines if ln.startswith((" * ", "   "))]
    assert len(rows) == 3 and rows[1].startswith(" * band") and "36/36" in rows[1] and "9.00 min" in rows[1]
    assert "impossible: no room" in rows[2]


def test_layouts_scored_in_two_processes_give_the_serial_answer(tmp_path, monkeypatch):
    # the schedules are built in forked workers: the table, the chosen layout, every schedule
    # and the G-code written from the winner are the serial loop's
    import os

    import shapely

    import hybridfab.additive.plan as plan_mod
    from hybridfab.additive.layout import plan_layouts
    from hybridfab.additive.plan import (
        _best_layout,
        _grow_footprints,
        move_settings,
        plan_plate,
        slice_layout,
    )
    from hybridfab.config.job import load_job

    trimesh.creation.box((12, 12, 3)).apply_translation((0, 0, 1.5)).export(tmp_path / "cube.stl")
    (tmp_path / "job.toml").write_text(JOB.format(strategy="auto", machine="hybrid-gantry"))
    job = load_job(tmp_path / "job.toml")
    machine = job.load_machine()
    ms = move_settings(job.plan, job.slicing)
    layouts, unpacked = plan_layouts(job)
    assert len(layouts) >= 2
    plate = slice_layout(layouts[0], job.slicing, machine, workers=1)
    build = plan_mod._build_task

    def traced(k):       # which process built task k
        (tmp_path / f"scored-{k}-{os.getpid()}").touch()
        return build(k)

    monkeypatch.setattr(plan_mod, "_build_task", traced)
    answers = []
    for workers in (1, 2):
        lay, moved, scored, table = _best_layout(layouts, unpacked, plate, machine, job, ms, workers=workers)
        fps, _ = _grow_footprints([shapely.Polygon(p.footprint) for p in lay.parts], moved)
        out = plan_plate(moved, machine, fps, [tp.name for tp in moved.parts], [tp.height_mm for tp in moved.parts],
                         job.plan, ms, band_height_mm=lay.strategy.band_height_mm, scored=scored)
        summaries = {k: v.summary() if hasattr(v, "summary") else v for k, v in scored[2].items()}
        # the band orders' memo came back from the workers with its placement put back: the
        # same orders and the same cost matrices from the same point as the serial run's
        memo = {k: (orders, [c.clearance is scored[3] for c in costs],
                    [c.matrix(c.starts[0], c.parts[0]).round(12).tolist() for c in costs])
                for k, (orders, costs) in scored[5].items()}
        answers.append((lay.strategy.name, table, json.dumps(summaries, default=str), out.gcode,
                        out.verdict.ok, scored[4], json.dumps(memo, default=str)))
    assert answers[0] == answers[1]
    pids = {p.name.split("-")[2] for p in tmp_path.glob("scored-*")}
    assert str(os.getpid()) in pids and len(pids) >= 2     # the serial run here, the other in workers


def test_the_layouts_share_one_pack_budget(tmp_path, monkeypatch):
    # [layout] time_limit_s is the budget of all the packings together: the first gets an even
    # share, a packing that ends early leaves its time to the next ones, none gets more than
    # the budget and all together stay within it (the solvers stop at their share)
    import time

    import hybridfab.additive.layout as layout_mod
    from hybridfab.config.job import load_job

    trimesh.creation.box((12, 12, 3)).apply_translation((0, 0, 1.5)).export(tmp_path / "cube.stl")
    (tmp_path / "job.toml").write_text(JOB.format(strategy="auto", machine="hybrid-gantry")
                                       .replace("time_limit_s = 0.5", "time_limit_s = 2"))
    job = load_job(tmp_path / "job.toml")
    pack = layout_mod._pack_for
    shares, walls = [], []

    def traced(*a, time_limit_s=None, **k):
        shares.append(time_limit_s)
        t0 = time.perf_counter()
        out = pack(*a, time_limit_s=time_limit_s, **k)
        walls.append(time.perf_counter() - t0)
        return out

    monkeypatch.setattr(layout_mod, "_pack_for", traced)
    layouts, _ = layout_mod.plan_layouts(job)
    n = len(shares)
    assert n >= 2 and len(layouts) >= 2
    assert abs(shares[0] - 2.0 / n) < 0.05
    for k in range(1, n):   # what is left, over the packings still to run
        left = 2.0 - sum(walls[:k])
        assert abs(shares[k] - max(left / (n - k), 2.0 / n / 4)) < 0.05
    assert all(s <= 2.0 + 1e-9 for s in shares)
    assert sum(walls) <= 2.0 + 1.0


def test_layouts_sharing_a_packing_share_their_schedules_and_keep_the_per_layout_answer(tmp_path, monkeypatch):
    # layouts of one packing (same placements) build each (strategy, band height) once; the
    # table, the chosen layout and every schedule are those of timing and sequencing each layout
    # alone (the per-layout loop: _candidates on its own footprints and moved timings)
    import shapely

    import hybridfab.additive.plan as plan_mod
    from hybridfab.additive.layer_timing import shifted
    from hybridfab.additive.layout import plan_layouts
    from hybridfab.additive.plan import (
        NotBuilt,
        _best_layout,
        _candidates,
        _grow_footprints,
        _layer_timings,
        _layout_order,
        _offsets,
        _placement_key,
        layout_spacing_mm,
        move_settings,
        slice_layout,
    )
    from hybridfab.config.job import load_job

    trimesh.creation.box((12, 12, 3)).apply_translation((0, 0, 1.5)).export(tmp_path / "cube.stl")
    trimesh.creation.box((8, 8, 9)).apply_translation((0, 0, 4.5)).export(tmp_path / "tall.stl")
    (tmp_path / "job.toml").write_text(JOB.format(strategy="auto", machine="hybrid-gantry")
                                       .replace("band_divisors = [1]", "band_divisors = [1, 2, 3]")
                                       .replace("copies = 4", "copies = 5\n[[parts]]\nmesh = \"tall.stl\"\n"
                                                              "orient = \"keep\"\ncopies = 4"))
    job = load_job(tmp_path / "job.toml")
    machine = job.load_machine()
    ms = move_settings(job.plan, job.slicing)
    layouts, unpacked = plan_layouts(job)
    keys = [_placement_key(lay) for lay in layouts]
    assert len(set(keys)) < len(keys)            # two layouts share one packing
    plate = slice_layout(layouts[0], job.slicing, machine, workers=1)
    calls = []
    real = plan_mod.build_schedule
    monkeypatch.setattr(plan_mod, "build_schedule", lambda *a, **k: calls.append(1) or real(*a, **k))
    lay, lay_plate, scored, table = _best_layout(layouts, unpacked, plate, machine, job, ms, workers=1)
    shared_calls = len(calls)
    # the winner on the first layout's packing keeps the sliced plate (no zero move); another
    # packing's gets it moved by its offsets
    assert (lay_plate is plate) == (_placement_key(lay) == keys[0])
    if lay_plate is not plate:
        d = _offsets(layouts[0], lay)
        assert np.allclose(lay_plate.parts[0].layers[0].islands[0].paths[0].xyz[:, :2],
                           plate.parts[0].layers[0].islands[0].paths[0].xyz[:, :2] + d[0][:2])

    timings0, z = _layer_timings(plate, machine, ms)
    names = [tp.name for tp in plate.parts]
    heights = [tp.height_mm for tp in plate.parts]
    ref_rows, ref_cands = [], {}
    for k, lk in enumerate(layouts):
        moved = _offsets(layouts[0], lk)
        fps, _ = _grow_footprints([shapely.Polygon(p.footprint) for p in lk.parts], plate, moved)
        timings = timings0 if k == 0 else [shifted(t, d) for t, d in zip(timings0, moved)]
        cands = _candidates(timings, z, machine, fps, names, heights, job.plan, ms,
                            band_height_mm=lk.strategy.band_height_mm, z_clearance_mm=job.layout.z_clearance_mm,
                            prefer_order=_layout_order(lk))[0]
        ref_cands[lk.strategy.name] = cands
        spacing = layout_spacing_mm(lk, job.layout.spacing_mm)
        for label, v in cands.items():
            ref_rows.append({"layout": lk.strategy.name, "spacing_mm": spacing, "strategy": label,
                             **({"infeasible": v} if isinstance(v, str) else
                                {"transitions": v.transitions, "total_time_s": v.total_s})})
    got_rows = [{k: v for k, v in r.items() if k != "chosen"} for r in table[:len(ref_rows)]]
    best_s = min(r["total_time_s"] for r in ref_rows if "total_time_s" in r)
    for g, r in zip(got_rows, ref_rows):
        if "not_built" in g:
            # skipped by its lower bound: the bound is below the real schedule, above the best
            assert g["strategy"] == r["strategy"] == "layer" and r["total_time_s"] >= g["lower_bound_s"] > best_s
            assert r["transitions"] >= g["transitions_lower_bound"]
        else:
            assert g == r
    assert shared_calls < len(calls) - shared_calls      # fewer builds than the per-layout loop
    best = min((r for r in ref_rows if "total_time_s" in r), key=lambda r: r["total_time_s"])
    assert lay.strategy.name == best["layout"]
    ref = ref_cands[lay.strategy.name]
    got = scored[2]
    assert list(got) == list(ref)
    for label, v in ref.items():
        if isinstance(got[label], NotBuilt):
            assert got[label].lower_bound_s <= v.total_s
        elif isinstance(v, str):
            assert got[label] == v
        else:
            assert got[label].summary() == v.summary() and got[label].sequence == v.sequence
            assert np.array_equal(got[label].move_s, v.move_s)


def test_layer_by_layer_is_not_built_when_its_lower_bound_exceeds_the_best(tmp_path):
    # hybrid-gantry, small cubes: bands / one by one beat layer by layer by far; its schedule is
    # not built, the table says so with the bound, the plan and its summary say why
    from hybridfab.commands.plan import auto_table_lines

    d = _plan(tmp_path, "auto")
    rows = [r for r in d["auto_table"] if r["strategy"] == "layer"]
    best = min(r["total_time_s"] for r in d["auto_table"] if "total_time_s" in r)
    skipped = [r for r in rows if "not_built" in r]
    assert skipped and all(r["lower_bound_s"] > best for r in skipped)
    assert all(r["not_built"].startswith("not built: lower bound ") for r in skipped)
    assert all(r["transitions_lower_bound"] > 0 for r in skipped)
    comp = d["comparison"]["layer"]
    assert comp["not_built"] and comp["lower_bound_s"] > d["total_time_s"]
    assert "layer: not built: lower bound" in d["strategy"]["reason"]
    assert any("not built: lower bound" in ln for ln in auto_table_lines(d["auto_table"]))
    # --compare builds every schedule: the same table with the real numbers, above the bounds
    assert main(["plan", str(tmp_path / "job.toml"), "--out", str(tmp_path / "c"), "--quiet", "--compare"]) == 0
    full = json.loads((tmp_path / "c" / "plan.json").read_text())["auto_table"]
    assert not any("not_built" in r for r in full)
    built = {(r["layout"], r["strategy"]): r for r in full}
    for r in skipped:
        assert built[(r["layout"], "layer")]["total_time_s"] >= r["lower_bound_s"]
        assert built[(r["layout"], "layer")]["transitions"] >= r["transitions_lower_bound"]

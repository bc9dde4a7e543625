"""Strategy, collision regions, plan_layout and the ``hybridfab layout`` command."""

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import trimesh
from hypothesis import given, settings
from hypothesis import strategies as st

from hybridfab.additive.collision import collision_rect, head_growth_mm, reaching_boxes
from hybridfab.additive.layout import plan_layout
from hybridfab.additive.sequence import strategy_options
from hybridfab.additive.strategy import band_infeasible, choose_strategy, evaluate_strategies
from hybridfab.cli import main
from hybridfab.config.job import load_job
from hybridfab.errors import UserError
from hybridfab.machine import HeadBox, load_machine

DATA = Path(__file__).parent / "data" / "layout"
DESKTOP = load_machine("desktop")
GANTRY = load_machine("hybrid-gantry")


def test_band_height_and_growth_from_head_geometry():
    # desktop: extruder box (+-20 mm, from the tip) and gantry at 20 mm -> 19 mm bands with
    # a 1 mm clearance, regions grown by half the extruder's reach (10 mm)
    s = evaluate_strategies([100, 100], [[34, 34], [34, 34]], DESKTOP, spacing_mm=6)
    band = s["band"]
    assert band.band_height_mm == 19 and band.growth_mm == (10, 10) and band.boxes == ("extruder",)
    assert band.band_heights_mm[:2] == (19, 38) and band.band_heights_mm[-1] == 100
    assert s["layer"].growth_mm == (0, 0)
    # two towers taller than the gantry clearance: one by one in a column along Y, the gap the
    # gantry's Y reach (20 mm + 1 mm margin) or the grown regions' (2 x 10 + 6 mm), whichever is more
    seq = s["sequential"]
    assert seq.order == (0, 1) and seq.column_gap_mm == 26 and "column along Y" in seq.reason
    # the gantry machine: bands under the carriage (39 mm, heater grows) or under the gantry
    # (119 mm, heater and carriage grow); tall parts prefer fewer bands if they fit
    g = evaluate_strategies([300, 300], [[50, 50], [50, 50]], GANTRY, spacing_mm=6)["band"]
    assert g.band_height_mm in (39, 119)
    assert g.growth_mm == ((7.5, 7.5) if g.band_height_mm == 39 else (30, 22.5))


def test_auto_prefers_sequential_for_short_parts_and_says_why():
    (c, *rest) = choose_strategy("auto", [10, 12, 15], [[20, 20]] * 3, DESKTOP, spacing_mm=6)
    assert c.name == "sequential" and c.order == (0, 1, 2)
    assert "least estimated" in c.reason and "layer" in c.reason and "band" in c.reason
    assert c.estimate_s <= min(r.estimate_s for r in rest)
    # the tallest may exceed the gantry clearance: it is printed last
    c2 = choose_strategy("sequential", [10, 150], [[20, 20]] * 2, DESKTOP, spacing_mm=6)[0]
    assert c2.order == (0, 1) and c2.growth_mm == (10, 10)


def test_infeasible_requests_name_the_part_and_the_limit():
    # six 100 mm towers need 6 x 34 + 5 x 21 mm of Y in a column: more than the 210 mm bed
    with pytest.raises(UserError, match=r"strategy 'sequential' is impossible.*tower #1 is 100.0 mm tall.*"
                                        r"gantry clearance 20 mm.*column along Y.*309.0 mm of the 210 mm"):
        choose_strategy("sequential", [100] * 6, [[34, 34]] * 6, DESKTOP, spacing_mm=6,
                        names=[f"tower #{k}" for k in range(1, 7)])
    with pytest.raises(UserError, match="giant is 300.0 mm tall, above the 210 mm build height"):
        choose_strategy("layer", [300], [[10, 10]], DESKTOP, spacing_mm=6, names=["giant"])


@st.composite
def head_boxes(draw):
    x0, x1 = sorted(draw(st.lists(st.floats(-80, 80), min_size=2, max_size=2)))
    y0, y1 = sorted(draw(st.lists(st.floats(-80, 80), min_size=2, max_size=2)))
    return HeadBox("b", z_min_mm=draw(st.floats(0, 100)), x_min_mm=x0, x_max_mm=x1,
                   y_min_mm=y0, y_max_mm=y1)


@settings(max_examples=80, deadline=None)
@given(st.lists(head_boxes(), min_size=1, max_size=4), st.floats(0, 10),
       st.tuples(st.floats(0, 100), st.floats(0, 100)), st.tuples(st.floats(0, 100), st.floats(0, 100)))
def test_collision_regions_keep_every_box_clear(boxes, spacing, pa, pb):
    """Disjoint regions => the nozzle anywhere over one part keeps every reaching box off the
    other, whichever is printed first (symmetric regions)."""
    g = head_growth_mm(boxes)
    size = np.array([10.0, 10.0])
    a0, a1 = collision_rect(np.array(pa), np.array(pa) + size, g, spacing)
    b0, b1 = collision_rect(np.array(pb), np.array(pb) + size, g, spacing)
    if np.any(a1 <= b0) or np.any(b1 <= a0):          # regions disjoint
        for box in boxes:
            for p, q in ((pa, pb), (pb, pa)):          # nozzle over p, the other part at q
                lo = np.array(p) + [box.x_min_mm, box.y_min_mm]
                hi = np.array(p) + size + [box.x_max_mm, box.y_max_mm]
                q0, q1 = np.array(q), np.array(q) + size
                sep = np.maximum(q0 - hi, lo - q1)
                assert np.max(sep) >= spacing - 1e-6
    assert reaching_boxes(boxes, 1000.0) == boxes


def _job(tmp_path, body, meshes=("tower101.stl",)):
    for m in meshes:
        shutil.copy(DATA / m, tmp_path / m)
    p = tmp_path / "job.toml"
    p.write_text(body)
    return p


TWO_TOWERS = """machine = "desktop"
[[parts]]
mesh = "tower101.stl"
copies = 2
orient = "keep"
[layout]
solver = ["cpsat", "decomp"]
time_limit_s = 3
spacing_mm = 6
"""


def test_layout_command_writes_every_output(tmp_path):
    job = _job(tmp_path, TWO_TOWERS)
    out = tmp_path / "out"
    assert main(["layout", str(job), "--out", str(out), "--quiet"]) == 0
    d = json.loads((out / "layout.json").read_text())
    assert d["bed"]["x_mm"] == 250 and d["bed"]["y_mm"] == 210
    # taller than the gantry clearance, yet one by one: a column along Y, 26 mm apart
    assert d["strategy"]["name"] == "sequential" and d["strategy"]["column_gap_mm"] == 26
    assert "column along Y" in d["strategy"]["reason"]
    # positions and print order come from the sequential pack stage (CP-SAT first)
    assert {r["stage"] for r in d["results"]} == {"sequential"} and d["results"][0]["solver"] == "cpsat"
    src = trimesh.load(tmp_path / "tower101.stl")
    rects = []
    for p in d["parts"]:
        assert set(p) >= {"name", "mesh", "copy", "transform", "footprint", "min_rect", "collision_rect"}
        M = np.array(p["transform"])
        v = trimesh.transform_points(src.vertices, M)
        r = p["min_rect"]
        # the transform takes the file to the bed: on the bed, inside its own rectangle
        assert v[:, 2].min() == pytest.approx(0, abs=1e-9)
        assert v[:, 0].min() == pytest.approx(r["xmin"], abs=1e-6)
        assert v[:, 1].max() == pytest.approx(r["ymax"], abs=1e-6)
        assert 3 - 1e-6 <= r["xmin"] and r["xmax"] <= 247 + 1e-6
        c = p["collision_rect"]
        assert c["xmin"] == pytest.approx(r["xmin"] - 13) and c["ymax"] == pytest.approx(r["ymax"] + 13)
        rects.append(c)
    a, b = rects
    assert a["xmax"] <= b["xmin"] + 1e-6 or b["xmax"] <= a["xmin"] + 1e-6 or \
        a["ymax"] <= b["ymin"] + 1e-6 or b["ymax"] <= a["ymin"] + 1e-6
    plate = trimesh.load(out / "plate.3mf")
    assert len(plate.geometry) == 2
    stl = trimesh.load(out / "plate.stl")
    assert stl.volume == pytest.approx(2 * src.volume, rel=1e-6)
    for f in ("layout.png", "convergence.png"):
        assert (out / f).stat().st_size > 1000


def test_plan_layout_orients_and_uses_chain(tmp_path):
    flipped = trimesh.load(DATA / "penholder.stl")
    flipped.apply_transform(trimesh.transformations.rotation_matrix(np.pi, [1, 0, 0]))
    flipped.export(tmp_path / "cup_down.stl")
    job = _job(tmp_path, """machine = "desktop"
[[parts]]
mesh = "cup_down.stl"
[[parts]]
mesh = "pawn.stl"
copies = 2
orient = [0, 0, 30]
[layout]
strategy = "band"      # the packer's chain (one by one would stand them in a column)
solver = ["cpsat", "ga"]
metric = "euclidean"
time_limit_s = 1.5
[orient]
time_limit_s = 3
""", meshes=("pawn.stl",))
    lay = plan_layout(load_job(job))
    stages = [(r.stage, r.solver) for r in lay.results]
    # cpsat cannot encode a euclidean tour: skipped, the chain goes on to ga
    assert ("orient", "sampled") in stages and ("pack", "ga") in stages and ("pack", "cpsat") not in stages
    # the upside-down pen holder is turned open side up (up = file's -Z)
    cup = lay.parts[0]
    assert cup.transform[2, 2] == pytest.approx(-1, abs=1e-6)
    assert len(lay.parts) == 3 and lay.pack_result.status.has_solution
    assert sorted(lay.tour) == [0, 1, 2]


def test_part_larger_than_the_bed(tmp_path):
    trimesh.creation.box((300, 300, 300)).export(tmp_path / "huge.stl")
    job = _job(tmp_path, 'machine = "desktop"\n[[parts]]\nmesh = "huge.stl"\n', meshes=())
    with pytest.raises(UserError, match=r"part 'huge' .* does not fit the 250 x 210 x 210 mm bed of "
                                        r"machine 'desktop'.*in any orientation"):
        plan_layout(load_job(job))
    trimesh.creation.box((240, 20, 20)).export(tmp_path / "long.stl")
    job = _job(tmp_path, 'machine = "desktop"\n[[parts]]\nmesh = "long.stl"\norient = [0, 90, 0]\n', meshes=())
    with pytest.raises(UserError, match="another orientation fits"):
        plan_layout(load_job(job))


def test_too_many_parts_and_bad_meshes(tmp_path):
    job = _job(tmp_path, TWO_TOWERS.replace("copies = 2", "copies = 40"))
    with pytest.raises(UserError, match="40 parts do not fit"):
        plan_layout(load_job(job))
    (tmp_path / "bad.stl").write_bytes(b"solid x\nfacet nonsense\n" * 3)
    job = _job(tmp_path, 'machine = "desktop"\n[[parts]]\nmesh = "bad.stl"\n', meshes=())
    with pytest.raises(UserError, match="bad.stl"):
        plan_layout(load_job(job))
    trimesh.creation.box((0.02, 0.02, 0.02)).export(tmp_path / "tiny.stl")
    job = _job(tmp_path, 'machine = "desktop"\n[[parts]]\nmesh = "tiny.stl"\n', meshes=())
    with pytest.raises(UserError, match="metres or inches"):
        plan_layout(load_job(job))


def test_cli_error_is_one_line(tmp_path, capsys):
    job = _job(tmp_path, TWO_TOWERS.replace('solver = ["cpsat", "decomp"]', 'solver = "cpsatt"'))
    assert main(["layout", str(job), "--out", str(tmp_path / "o"), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "no solver 'cpsatt' for stage 'pack'" in err


def _bad_mesh(tmp_path, name, content: bytes | None = None, mesh=None):
    p = tmp_path / name
    if mesh is not None:
        mesh.export(p)
    else:
        p.write_bytes(content)
    return _job(tmp_path, f'machine = "desktop"\n[[parts]]\nmesh = "{name}"\norient = "keep"\n', meshes=())


@pytest.mark.parametrize("name,content,msg", [
    ("empty.stl", b"", "the file is empty"),
    ("trunc.stl", b"\x00" * 80 + (500).to_bytes(4, "little") + b"\x00" * 100, "trunc.stl"),
    ("nan.obj", b"v nan 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n", "nan.obj"),
    ("flat.obj", b"v 0 0 0\nv 10 0 0\nv 0 10 0\nv 10 10 0\nf 1 2 3\nf 2 4 3\n", "flat.obj: the mesh is flat"),
    ("part.step", b"ISO-10303-21;", "unsupported mesh format"),
])
def test_bad_meshes_each_with_its_message(tmp_path, name, content, msg):
    job = _bad_mesh(tmp_path, name, content)
    with pytest.raises(UserError, match=msg):
        plan_layout(load_job(job))


def test_mesh_warnings_reach_the_layout(tmp_path):
    box = trimesh.creation.box((20, 20, 20))
    box.invert()
    job = _bad_mesh(tmp_path, "inside_out.stl", mesh=box)
    lay = plan_layout(load_job(job))
    assert any("inverted normals fixed" in w for w in lay.warnings)
    open_box = trimesh.creation.box((20, 20, 20))
    open_box.update_faces(np.arange(len(open_box.faces)) != 0)
    job = _bad_mesh(tmp_path, "open.stl", mesh=open_box)
    lay = plan_layout(load_job(job))
    assert any("holes were filled" in w for w in lay.warnings)
    assert lay.to_dict()["warnings"] == lay.warnings


def test_layout_warnings_go_to_stderr_even_when_quiet(tmp_path, capsys):
    box = trimesh.creation.box((20, 20, 20))
    box.invert()
    job = _bad_mesh(tmp_path, "inside_out.stl", mesh=box)
    assert main(["layout", str(job), "--out", str(tmp_path / "o"), "--quiet"]) == 0
    cap = capsys.readouterr()
    assert "warning: " in cap.err and "inverted normals fixed" in cap.err and cap.out == ""


def test_one_band_rule_before_and_after_placement():
    # desktop, 19 mm bands: the extruder box (+-20 mm) reaches the neighbours. Before placement
    # (strategy choice) and after it (print plan) the same function decides, in the same words.
    assert band_infeasible(DESKTOP, 19, sizes_mm=[[34, 34]] * 2, spacing_mm=6) == ""
    crowded = band_infeasible(DESKTOP, 19, sizes_mm=[[100, 100]] * 4, spacing_mm=6)
    assert crowded.startswith("with 19 mm bands head box extruder") and "do not fit on the bed" in crowded
    near = [[0, 0, 30, 30], [40, 0, 70, 30]]         # 10 mm apart, inside the 21 mm reach
    far = [[0, 0, 30, 30], [60, 0, 90, 30]]
    why = band_infeasible(DESKTOP, 19, bboxes=near, names=["a", "b"])
    assert why.startswith("with 19 mm bands head box extruder") and "a and b are only 10.0 mm apart" in why
    assert band_infeasible(DESKTOP, 19, bboxes=far, names=["a", "b"]) == ""
    # the print plan's options carry that very sentence
    opts = strategy_options(near, [30, 30], DESKTOP, names=["a", "b"], divisors=(1,))
    assert opts["band"] == why and strategy_options(far, [30, 30], DESKTOP, names=["a", "b"],
                                                    divisors=(1,))["band"] == [19.0]
    # nothing left under the gantry: the same sentence from both
    low = band_infeasible(DESKTOP, 19, 25.0, sizes_mm=[[10, 10]])
    assert "leaves no room for a band" in low
    assert evaluate_strategies([10], [[10, 10]], DESKTOP, spacing_mm=6, z_clearance_mm=25.0)["band"] == low

"""The hybrid job: carvings in the print job, `hybridfab plan` printing then carving in place.

Config errors; the outputs (carve/*.ngc + path.csv, run.json, hybrid.gcode, plan.json's hybrid
times) and that they agree; serial numbers per copy; the carving order (tsp stage, from where
printing ended); the moves between carvings (above everything printed, tool upright before
travelling); a carving that would hit a tall neighbour refused with line, body and part.
"""

from __future__ import annotations

import itertools
import json
import math
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
import trimesh
from hypothesis import given, settings
from hypothesis import strategies as st

from hybridfab.cli import main
from hybridfab.config.job import load_job
from hybridfab.errors import UserError
from hybridfab.machine import load_machine

FAST = """
[layout]
strategy = "layer"
time_limit_s = 1
spacing_mm = 40
margin_mm = 150
[slicing]
layer_height_mm = 0.3
first_layer_height_mm = 0.3
perimeters = 1
top_layers = 2
bottom_layers = 2
[plan]
verify = false
estimate = false
tsp_solver = "circuit"
"""


def tag_mesh(radius: float = 10.0, height: float = 3.0) -> trimesh.Trimesh:
    """A round tag with a small chamfer round its flat top; the top is one triangle fan (the
    chamfer's faces must not tilt the tool on it: the head check would find the shank in the part)."""
    profile = np.array([[0, 0], [radius, 0], [radius, height - 0.5], [radius - 0.5, height], [0, height]], float)
    return trimesh.creation.revolve(profile, sections=48)


def write_job(d: Path, body: str, machine: str = "hybrid-gantry") -> Path:
    tag_mesh().export(d / "tag.stl")
    p = d / "job.toml"
    p.write_text(f'machine = "{machine}"\n' + body)
    return p


def run_cli(argv) -> int:
    try:
        return main([str(a) for a in argv])
    except SystemExit as exc:
        return exc.code


# -- the job file ----------------------------------------------------------------------------------


@pytest.mark.parametrize("carve, message", [
    ('text = "7"\nwidht_mm = 3', "unknown key 'widht_mm' in job.toml.parts[0].carve[0]; did you mean 'width_mm'?"),
    ('text = "7"\nmesh = "tag.stl"', "parts[0].carve[0].mesh: a carving in the print job cuts the placed part"),
    ('text = "7"\npose = [[1, 0, 0, 0]]', "parts[0].carve[0].pose: a carving in the print job cuts the placed part"),
    ('text = "SN {cpy}"', "unknown placeholder {cpy}; did you mean {copy}?"),
    ('image = "nope.svg"', "parts[0].carve[0].image 'nope.svg' not found"),
    ('text = "7"\nat = "side"', 'at must be "top" or [x, y, z]'),
    ('text = "7"\ndepth_mm = -1', "depth_mm must be zero or positive"),
    ('text = "7"\nimage = "x.svg"', "give either image or text, not both"),
    ('width_mm = 5', "nothing to carve"),
])
def test_carve_table_errors(tmp_path, carve, message):
    p = write_job(tmp_path, f'[[parts]]\nmesh = "tag.stl"\n[[parts.carve]]\n{carve}\n')
    (tmp_path / "x.svg").write_text("<svg/>")
    with pytest.raises(UserError) as exc:
        load_job(p)
    assert message in str(exc.value)
    assert "\n" not in str(exc.value)


def test_carve_table_keys_mean_the_carve_jobs(tmp_path):
    p = write_job(tmp_path, '[[parts]]\nmesh = "tag.stl"\ncopies = 2\n[[parts.carve]]\ntext = "SN {copy:03d}"\n'
                            'height_mm = 4\nat = [0, 0, 3]\nfont = "outline"\n[[parts.carve]]\ntext = "x"\n')
    job = load_job(p)
    a, b = job.parts[0].carve
    cj = a.carve_job(mesh="m.stl")
    assert (cj.text, cj.height_mm, cj.at, cj.font, cj.depth_mm) == ("SN {copy:03d}", 4.0, (0.0, 0.0, 3.0), "outline", 0.3)
    assert b.at == "top" and b.carve_job(mesh="m.stl").at is None       # "top": the default placement


def test_carvings_need_a_subtractive_head(tmp_path, capsys):
    p = write_job(tmp_path, '[[parts]]\nmesh = "tag.stl"\n[[parts.carve]]\ntext = "7"\n', machine="desktop")
    code = run_cli(["plan", p, "--out", tmp_path / "out", "--quiet"])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1 and "Traceback" not in err
    assert "no subtractive head" in err and "hybrid-gantry" in err
    assert not (tmp_path / "out" / "plate.gcode").exists()       # refused before any work


def test_hybrid_table_of_the_profile():
    h = load_machine("hybrid-gantry").hybrid
    assert h.controller == "one" and h.switch_s > 0 and h.subtractive_protocol is None
    code = h.switch_code("to_subtractive", 12000)
    assert "X0 Y1800 Z300" in code and "M3 S12000" in code and "{" not in code
    assert "M5" in h.switch_code("to_additive", 12000)
    assert load_machine("desktop").hybrid is None


def test_hybrid_table_bad_placeholder(tmp_path):
    src = Path(load_machine("hybrid-gantry").source).read_text()
    p = tmp_path / "m.toml"
    p.write_text(src.replace("X{park_x}", "X{park_q}"))
    with pytest.raises(UserError, match=r"to_subtractive: bad placeholder 'park_q'"):
        load_machine(p)


# -- moves between carvings ------------------------------------------------------------------------


def _lowest_body_z(machine, q):
    from hybridfab.gcode.head_collision import body_corners, head_bodies, head_frames

    corners = np.vstack([body_corners(b) for b in head_bodies(machine.subtractive.bodies)])
    tip, R = head_frames(q, machine.subtractive.tool_offset_mm)
    return (tip[:, None, :] + np.einsum("nij,kj->nki", R, corners))[:, :, 2].min(axis=1)


@settings(max_examples=40, deadline=None)
@given(tz0=st.floats(-3, 3), ty0=st.floats(-1.4, 1.4), tz1=st.floats(-3, 3), ty1=st.floats(-1.4, 1.4),
       dx=st.floats(-300, 300), dy=st.floats(-300, 300), top=st.floats(5, 120))
def test_travel_rises_above_everything_and_uprights_the_tool(tz0, ty0, tz1, ty1, dx, dy, top):
    """Every pose of the move keeps the head's lowest body point at least the clearance above the
    tallest part (once risen from the first carving's clear point); the tool is upright whenever
    the tip travels sideways; each rotary step is small and holds the tip."""
    from hybridfab.gcode.head_collision import _sample_moves
    from hybridfab.hybrid import CLEARANCE_MM, TURN_STEP_DEG, _at, travel_joints
    from hybridfab.kinematics import fk

    m = load_machine("hybrid-gantry")
    off = m.subtractive.tool_offset_mm
    q0 = _at(np.array([700.0, 800.0, top + 3]), tz0, ty0, off)
    q1 = _at(np.array([700.0 + dx, 800.0 + dy, top + 3]), tz1, ty1, off)
    q = np.vstack([q0, travel_joints(q0, q1, m, top)])
    tips, _ = fk(q, off)
    # from the top of the rise (row 1) on, every sample clears the top (the descent into q1 is
    # the next carving's own approach)
    assert _lowest_body_z(m, q[1:2]).min() >= top + CLEARANCE_MM - 1e-6
    if len(q) > 2:
        samples, _ = _sample_moves(q[1:-1], q[2:], 200.0, 0.5)
        assert _lowest_body_z(m, samples).min() >= top + CLEARANCE_MM - 0.2
    sideways = np.linalg.norm(np.diff(tips[:, :2], axis=0), axis=1) > 1.0
    assert np.all(np.abs(q[1:, 4][sideways]) < 1e-9) and np.all(np.abs(q[:-1, 4][sideways]) < 1e-9)
    turns = ~sideways
    step = np.degrees(np.abs(np.diff(q[:, 3:], axis=0))).max(axis=1)
    assert np.all(step[turns & (np.linalg.norm(np.diff(tips, axis=0), axis=1) < 1e-6)] <= TURN_STEP_DEG + 1e-9)
    assert np.allclose(q[-1], _at(np.r_[tips[-1][:2], tips[-1][2]], tz1, ty1, off))
    assert math.isclose(tips[-1][0], 700.0 + dx, abs_tol=1e-6) and math.isclose(tips[-1][1], 800.0 + dy, abs_tol=1e-6)


def test_a_move_between_carvings_through_a_tall_part_is_refused():
    """The head check covers the moves between carvings: with the rise height computed for a low
    plate, a tall part standing between the two carvings is hit, and the refusal names the line
    of the move, the body and the part."""
    from hybridfab.gcode.five_axis import GcodeSettings, write_gcode
    from hybridfab.gcode.head_collision import placed_mesh
    from hybridfab.hybrid import Carving, _at, head_check, travel_joints
    from hybridfab.kinematics import fk

    m = load_machine("hybrid-gantry")
    off = m.subtractive.tool_offset_mm
    q0 = _at(np.array([500.0, 800.0, 10.0]), 0.0, 0.0, off)
    q1 = _at(np.array([700.0, 800.0, 10.0]), 0.0, 0.0, off)
    q = np.vstack([q0, travel_joints(q0, q1, m, top_mm=5.0), q1])
    tips, _ = fk(q, off)
    text = write_gcode(q, tips, ["clear"] * len(q), GcodeSettings(), ["test, depth 0.3 mm"])
    wall = trimesh.creation.box((10, 200, 60)).apply_translation((600, 800, 30))
    c = Carving("tag-2-1", "tag", 2, 1, 0, job=type("J", (), {"depth_mm": 0.3})(), travel_rows=len(q))
    with pytest.raises(UserError) as exc:
        head_check(c, text, m, [placed_mesh("wall#1", np.asarray(wall.vertices), np.asarray(wall.faces))])
    msg = str(exc.value)
    assert msg.startswith("carving tag-2-1: unsafe program not written: line ")
    assert "(the move from the previous carving)" in msg and "'wall#1'" in msg
    assert any(b in msg for b in ("tool", "holder", "spindle"))
    # the same move over a plate whose height it knows clears the wall
    q = np.vstack([q0, travel_joints(q0, q1, m, top_mm=60.0), q1])
    tips, _ = fk(q, off)
    text = write_gcode(q, tips, ["clear"] * len(q), GcodeSettings(), ["test, depth 0.3 mm"])
    assert head_check(c, text, m, [placed_mesh("wall#1", np.asarray(wall.vertices), np.asarray(wall.faces))])["contacts"] == 0


# -- order -----------------------------------------------------------------------------------------


class _Out:
    def __init__(self, a, b):
        self.toolpath = type("T", (), {"tip": np.array([a, b], float)})()


def test_carving_order_starts_nearest_where_printing_ended():
    from hybridfab.driver import Driver
    from hybridfab.hybrid import Carving, order_carvings

    xs = [600.0, 100.0, 350.0, 850.0]        # carvings along a line, listed out of order
    cs = [Carving(f"p-{k}-1", "p", k, 1, k, None, out=_Out((x, 0, 5), (x + 10, 0, 5))) for k, x in enumerate(xs)]
    driver = Driver()
    order, info = order_carvings(cs, (900.0, 0.0), driver)
    assert [xs[k] for k in order] == [850.0, 600.0, 350.0, 100.0]
    assert info["solver"] == "circuit" and info["travel_mm"] < info["listed_order_travel_mm"]
    assert driver.log.calls[-1].stage == "tsp"                    # through the driver's tsp stage
    order, _ = order_carvings(cs, (0.0, 0.0), Driver())
    assert [xs[k] for k in order] == [100.0, 350.0, 600.0, 850.0]
    # the job's tsp stage switched off (tsp_solver = ""): the carve order's chain (two_opt) orders them
    from hybridfab.driver import StagePlan

    order, info = order_carvings(cs, (900.0, 0.0), Driver({"tsp": StagePlan("tsp", (), 2.0)}))
    assert [xs[k] for k in order] == [850.0, 600.0, 350.0, 100.0] and info["solver"] == "two_opt"


# -- the whole job ---------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def planned(tmp_path_factory):
    d = tmp_path_factory.mktemp("hybrid")
    p = write_job(d, '[[parts]]\nmesh = "tag.stl"\ncopies = 3\norient = "keep"\n[[parts.carve]]\n'
                     'text = "{copy}"\nheight_mm = 3\nat = [0, 0, 3]\n' + FAST)
    out = d / "out"
    code = run_cli(["plan", p, "--out", out, "--quiet"])
    assert code == 0
    return out


def test_outputs_exist_and_agree(planned):
    run = json.loads((planned / "run.json").read_text())
    plan = json.loads((planned / "plan.json").read_text())
    h = plan["hybrid"]
    progs = run["programs"]
    assert [p["name"] for p in progs] == ["plate"] + [c["name"] for c in h["carvings"]]
    assert sorted(p["name"] for p in progs[1:]) == ["tag-1-1", "tag-2-1", "tag-3-1"]
    assert [p["head"] for p in progs] == ["additive"] + ["subtractive"] * 3
    assert progs[0]["protocol"] == "buffered" and {p["protocol"] for p in progs[1:]} == {"buffered"}
    assert all(p["manual_step"] is None for p in progs)           # one controller: no manual step
    for p in progs:
        assert (planned / p["file"]).is_file() and p["expected_s"] > 0
    for c in h["carvings"]:
        assert (planned / c["path_csv"]).is_file()
        assert c["head_check"]["contacts"] == 0 and c["head_check"]["parts"] == 3
    assert run["switches"] == h["switches"] == 1
    assert run["total_s"] == pytest.approx(sum(p["expected_s"] for p in progs) + run["switch_s"])
    assert h["total_s"] == pytest.approx(h["print_s"] + h["switch_s"] + h["carve_s"])
    assert h["total_s"] == pytest.approx(run["total_s"])
    assert h["print_s"] == pytest.approx(plan["total_time_s"])
    assert h["carve_s"] == pytest.approx(sum(c["time_s"] for c in h["carvings"]))


def test_flat_fan_top_is_carved_upright(planned):
    """The tag's flat top is one triangle fan next to a chamfer: the tool stays vertical on it
    (the chamfer's faces must not tilt the interpolated axis)."""
    h = json.loads((planned / "plan.json").read_text())["hybrid"]
    for c in h["carvings"]:
        rows = np.genfromtxt(planned / c["path_csv"], delimiter=",", names=True)
        axis = np.c_[rows["nx"], rows["ny"], rows["nz"]]
        assert np.abs(axis - [0, 0, 1]).max() < 1e-6


def test_the_run_list_is_what_stream_reads(planned, capsys):
    """The plan's run.json goes straight to ``hybridfab stream``: its dry run checks every
    program (readable, fits the controller's buffer, words the protocol takes) and lists them."""
    capsys.readouterr()
    assert run_cli(["stream", planned / "run.json", "--dry-run"]) == 0
    out = capsys.readouterr().out
    for name in ("plate", "tag-1-1", "tag-2-1", "tag-3-1"):
        assert name in out


def test_program_times_are_the_estimators(planned):
    from hybridfab.gcode.estimate import estimate_file

    m = load_machine("hybrid-gantry")
    h = json.loads((planned / "plan.json").read_text())["hybrid"]
    for c in h["carvings"][1:]:           # the first starts with the switch code (timed as switch_s)
        est = estimate_file(planned / c["file"], m, use_file_limits=False)
        assert est.total_s == pytest.approx(c["time_s"], rel=1e-9)


def test_serial_numbers_differ_per_copy(planned):
    h = json.loads((planned / "plan.json").read_text())["hybrid"]
    texts = {c["copy"]: c["text"] for c in h["carvings"]}
    assert texts == {1: "1", 2: "2", 3: "3"}
    for c in h["carvings"]:
        assert f"text '{c['copy']}' on tag copy {c['copy']}" in (planned / c["file"]).read_text()
    paths = [np.loadtxt(planned / c["path_csv"], delimiter=",", skiprows=1) for c in h["carvings"]]
    assert len({p.shape for p in paths}) > 1 or not all(np.allclose(paths[0], p) for p in paths[1:])


def test_hybrid_gcode_joins_both_heads(planned):
    m = load_machine("hybrid-gantry")
    text = (planned / "hybrid.gcode").read_text()
    plate = (planned / "plate.gcode").read_text().rstrip("\n")
    end = m.gcode.end.strip("\n")
    assert "M84" in end and plate.endswith(end)
    plate = plate[: -len(end)].rstrip("\n")          # no motors off between printing and carving
    switch = m.hybrid.switch_code("to_subtractive", m.subtractive.spindle_rpm)
    assert text.startswith(plate + "\n" + switch + "\n") and "M84" not in text
    h = json.loads((planned / "plan.json").read_text())["hybrid"]
    at = [text.index(f"(--- {c['name']} ---)") for c in h["carvings"]]
    assert at == sorted(at) and at[0] > len(plate)
    for c in h["carvings"]:
        body = (planned / c["file"]).read_text()
        moves = [ln for ln in body.splitlines() if ln.startswith(("G0 ", "G1 "))]
        assert "\n".join(moves) in text                           # every move, in order
    assert text.count("\nM2") == 1 and text.rstrip().endswith("M2")
    # the first subtractive program starts with the switch code, the others do not
    first = (planned / h["carvings"][0]["file"]).read_text()
    assert first.startswith(switch) and not (planned / h["carvings"][1]["file"]).read_text().startswith(switch)


def test_moves_between_carvings_start_where_the_last_ended(planned):
    from hybridfab.gcode.head_collision import program_joints
    from hybridfab.gcode.parser import parse_file
    from hybridfab.kinematics import fk

    m = load_machine("hybrid-gantry")
    h = json.loads((planned / "plan.json").read_text())["hybrid"]
    plan = json.loads((planned / "plan.json").read_text())
    top = max(p["height_mm"] for p in plan["parts"])
    prev = None
    for c in h["carvings"]:
        q, _ = program_joints(parse_file(planned / c["file"]), m)
        tips, _ = fk(q, m.subtractive.tool_offset_mm)
        if prev is not None:
            assert np.allclose(q[0], prev, atol=1e-4)            # starts where the last one ended
        travel = tips[1:c["travel_rows"]]
        assert travel[:, 2].max() >= top + 10.0 - 1e-6         # above everything printed
        prev = q[-1]
    # the first program starts above where printing ended, the tool upright
    q, _ = program_joints(parse_file(planned / h["carvings"][0]["file"]), m)
    assert abs(q[0, 4]) < 1e-9


def test_order_is_the_shortest_from_the_print_end(planned):
    """With three carvings every order can be tried: the plan's has the least travel from
    where printing ended (tips in plan.json: the first program's start, each carving's first
    cut and last pose)."""
    h = json.loads((planned / "plan.json").read_text())["hybrid"]
    cs = h["carvings"]
    start = np.array(cs[0]["start_tip_mm"][:2])
    first = {c["name"]: np.array(c["first_cut_tip_mm"][:2]) for c in cs}
    last = {c["name"]: np.array(c["end_tip_mm"][:2]) for c in cs}

    def travel(names):
        pos, t = start, 0.0
        for n in names:
            t += float(np.linalg.norm(first[n] - pos))
            pos = last[n]
        return t

    chosen = travel([c["name"] for c in cs])
    assert chosen <= min(travel(p) for p in itertools.permutations(first)) + 1.0
    assert h["order"]["solver"] == "circuit"


@pytest.mark.skipif(shutil.which("rs274") is None, reason="LinuxCNC's rs274 interpreter is not installed")
def test_programs_read_by_rs274(planned):
    h = json.loads((planned / "plan.json").read_text())["hybrid"]
    for c in h["carvings"]:
        r = subprocess.run(["rs274", "-g", str(planned / c["file"])], capture_output=True, text=True, timeout=60,
                           stdin=subprocess.DEVNULL)
        assert r.returncode == 0 and "error" not in (r.stdout + r.stderr).lower(), r.stdout[-400:] + r.stderr[-400:]


def test_a_carving_next_to_a_tall_neighbour_is_refused(tmp_path, capsys):
    """A tower standing 35 mm from a tag's centre (21 mm between them): the spindle body over
    the tag's top (80 mm wide, from 60 mm above the tip) reaches it. Kept where the files put
    them, the layout refuses the placement (the tag's region holds the head's room); laid out
    without head room, the plan stops at that carving with the line, the body and the part,
    and writes no carving program."""
    from hybridfab.hybrid import run_hybrid

    tag_mesh().apply_translation((700, 900, 0)).export(tmp_path / "tag.stl")
    trimesh.creation.box((8, 8, 75)).apply_translation((735, 900, 37.5)).export(tmp_path / "tower.stl")
    p = tmp_path / "job.toml"
    p.write_text('machine = "hybrid-gantry"\n[[parts]]\nmesh = "tag.stl"\norient = "keep"\n[[parts.carve]]\n'
                 'text = "1"\nheight_mm = 3\nat = [700, 900, 3]\n[[parts]]\nmesh = "tower.stl"\norient = "keep"\n'
                 + FAST.replace('strategy = "layer"', 'strategy = "layer"\nkeep_placement = true')
                 .replace("spacing_mm = 40", "spacing_mm = 0"))
    code = run_cli(["plan", p, "--out", tmp_path / "kept", "--quiet"])
    err = capsys.readouterr().err.strip()
    assert code == 2 and "Traceback" not in err, err
    assert "tag #1 and tower #1 overlap" in err and "room the subtractive head needs" in err
    with pytest.raises(UserError) as exc:
        run_hybrid(load_job(p), tmp_path / "out", quiet=True, head_room=False)
    line = str(exc.value)
    assert line.startswith("carving tag-1-1: unsafe program not written: line ")
    assert "'tower#1'" in line and any(b in line for b in ("holder", "spindle"))
    # checked once, by the plan, on the program as it would be written (the .ngc's own lines,
    # with the switch code and the move from where printing ended): the message says which part
    assert line.count("unsafe") == 1
    assert "(the carving)" in line or "(the move from the previous carving)" in line
    assert not (tmp_path / "out" / "carve").exists() and not (tmp_path / "out" / "run.json").exists()


def test_the_first_program_starts_above_where_printing_ended(planned):
    from hybridfab.gcode.moves import Kind
    from hybridfab.gcode.parser import parse_file

    m = load_machine("hybrid-gantry")
    moves = parse_file(planned / "plate.gcode").moves
    last = moves.end[np.flatnonzero(moves.kind == Kind.PRINT)[-1]] + np.asarray(m.subtractive.frame_offset_mm)
    h = json.loads((planned / "plan.json").read_text())["hybrid"]
    start = np.array(h["carvings"][0]["start_tip_mm"])
    assert np.allclose(start[:2], last[:2], atol=1e-3) and start[2] > last[2]


def _fake(name, copy, time_s):
    from hybridfab.hybrid import Carving

    c = Carving(name, "tag", copy, 1, copy - 1, None, time_s=time_s)
    c.file = f"carve/{name}.ngc"
    return c


def test_run_list_with_separate_controllers():
    """Each head on its own controller: the first subtractive program carries the manual step,
    the others none; the total counts one switch."""
    import dataclasses

    from hybridfab.hybrid import run_list

    m = load_machine("hybrid-gantry")
    hyb = dataclasses.replace(m.hybrid, controller="separate", switch_s=40.0)
    run = run_list({"total_time_s": 1000.0}, [_fake("tag-1-1", 1, 20.0), _fake("tag-2-1", 2, 30.0)], m, hyb)
    steps = [p["manual_step"] for p in run["programs"]]
    assert steps == [None, hyb.manual_to_subtractive, None]
    assert run["switches"] == 1 and run["total_s"] == pytest.approx(1000 + 20 + 30 + 40)
    assert run["controller"] == "separate" and run["programs"][1]["protocol"] == (hyb.subtractive_protocol or m.dnc.protocol)


def _dome_and_tower(d: Path) -> Path:
    """A dome (sphere cap R 15, 15 mm tall) carved on top, and an 8 x 8 x 45 mm tower."""
    cap = trimesh.creation.icosphere(subdivisions=3, radius=15.0).slice_plane([0, 0, 0], [0, 0, 1], cap=True)
    cap.export(d / "dome.stl")
    trimesh.creation.box((8, 8, 45)).apply_translation((0, 0, 22.5)).export(d / "tower.stl")
    return write_job(d, '[[parts]]\nmesh = "dome.stl"\norient = "keep"\n[[parts.carve]]\ntext = "1"\n'
                        'height_mm = 4\ndepth_mm = 0.3\n[[parts]]\nmesh = "tower.stl"\norient = "keep"\n'
                        + FAST.replace("spacing_mm = 40", "spacing_mm = 0"))


def test_head_room_of_a_carving_is_its_artwork_under_at(tmp_path):
    """Each [[parts.carve]] table becomes one head-room entry of its part: at the carving's at
    ("top" when none), radius the artwork's half diagonal plus the tool's radius and the margin,
    the carving's depth; a text's size is the widest over the copies."""
    from hybridfab.hybrid import HEAD_ROOM_MARGIN_MM, carving_head_room

    p = write_job(tmp_path, '[[parts]]\nmesh = "tag.stl"\ncopies = 12\n[[parts.carve]]\ntext = "{copy}"\n'
                            'height_mm = 3\nat = [0, 0, 3]\ndepth_mm = 0.2\n[[parts.carve]]\ntext = "A"\nheight_mm = 2\n'
                            '[[parts]]\nmesh = "tag.stl"\n')
    job = load_job(p)
    m = load_machine("hybrid-gantry")
    room = carving_head_room(job, m)
    assert sorted(room) == [0] and len(room[0]) == 2
    first, second = room[0]
    assert first.at == (0.0, 0.0, 3.0) and first.depth_mm == 0.2 and second.at == "top"
    from hybridfab.subtractive.text import text_paths

    w, h = text_paths("12", 3.0).size_mm                    # the widest copy's string
    tool_r = m.subtractive.bodies.tool_diameter_mm / 2
    assert first.radius_mm == pytest.approx(0.5 * math.hypot(w, h) + tool_r + HEAD_ROOM_MARGIN_MM)
    assert second.radius_mm < first.radius_mm


def test_a_carving_next_to_a_tall_tower_gets_room_for_the_head(tmp_path, capsys):
    """A carved dome and a 45 mm tower packed with no spacing: laid out as a print-only plate the
    tower stands next to the dome and the plan refuses the carving (line, body, part); with the
    head room (the default) the tower is laid out of the head's reach, and the carving passes
    the plan's head check and the independent FK check."""
    from hybridfab.hybrid import run_hybrid

    p = _dome_and_tower(tmp_path)
    job = load_job(p)
    with pytest.raises(UserError) as exc:
        run_hybrid(job, tmp_path / "none", quiet=True, head_room=False)
    msg = str(exc.value)
    assert msg.startswith("carving dome-1-1: unsafe program not written: line ")
    assert "'tower#1'" in msg and any(b in msg for b in ("holder", "spindle"))

    assert run_cli(["plan", p, "--out", tmp_path / "room", "--quiet"]) == 0, capsys.readouterr().err
    plan = json.loads((tmp_path / "room" / "plan.json").read_text())
    (c,) = plan["hybrid"]["carvings"]
    assert c["head_check"]["contacts"] == 0 and c["head_check"]["parts"] == 2
    from tests.test_fk_check import fc  # bench/fk_check.py, loaded once
    m = load_machine("hybrid-gantry")
    meshes = fc.placed_parts(tmp_path / "room" / "plan.json", m.subtractive.frame_offset_mm)
    verdict = fc.check((tmp_path / "room" / c["file"]).read_text(), m, meshes, depth_mm=c["depth_mm"])
    assert verdict.contacts == [], verdict.contacts[:3]
    # the layout.json of the layout command keeps the same room
    assert run_cli(["layout", p, "--out", tmp_path / "lay", "--quiet"]) == 0
    lay = json.loads((tmp_path / "lay" / "layout.json").read_text())
    assert lay["parts"][0].get("head_room") is not None


def test_the_example_job_loads():
    job = load_job(Path(__file__).resolve().parents[1] / "examples" / "hybrid" / "job.toml")
    dome, tag = job.parts
    assert Path(dome.carve[0].image).is_file() and tag.copies == 4 and tag.carve[0].text == "SN {copy:03d}"
    assert load_machine(job.machine).hybrid.controller == "one"


def test_a_profile_without_hybrid_table_switches_by_hand(tmp_path, capsys):
    """A spindle but no [hybrid] table: each head on its own controller, with a warning; the
    run list carries the manual step, no hybrid.gcode, no switch code in the programs."""
    src = Path(load_machine("hybrid-gantry").source).read_text()
    start, end = src.index("[hybrid]"), src.index("[dnc]")
    (tmp_path / "gantry.toml").write_text(src[:start] + src[end:])
    p = write_job(tmp_path, '[[parts]]\nmesh = "tag.stl"\norient = "keep"\n[[parts.carve]]\ntext = "4"\n'
                            'height_mm = 3\nat = [0, 0, 3]\n' + FAST, machine="gantry.toml")
    out = tmp_path / "out"
    assert run_cli(["plan", p, "--out", out, "--quiet"]) == 0
    err = capsys.readouterr().err
    assert "has no [hybrid] table" in err
    run = json.loads((out / "run.json").read_text())
    assert run["controller"] == "separate" and not (out / "hybrid.gcode").exists()
    assert [p["manual_step"] is not None for p in run["programs"]] == [False, True]
    text = (out / run["programs"][1]["file"]).read_text()
    assert text.startswith("(hybridfab plan: carving tag-1-1") and "M6" not in text


def test_summary_prints_the_timeline(planned):
    from hybridfab.hybrid import timeline_lines

    h = json.loads((planned / "plan.json").read_text())["hybrid"]
    lines = timeline_lines(h)
    assert lines[0].startswith(f"hybrid job: print {h['print_s'] / 60:.2f} min, 1 head switch")
    starts = [float(ln.split()[0]) for ln in lines[1:4]]
    assert starts[0] == pytest.approx((h["print_s"] + h["switch_s"]) / 60, abs=0.006) and starts == sorted(starts)
    assert [ln.split()[2] for ln in lines[1:4]] == [c["name"] for c in h["carvings"]]
    assert "3 programs against 3 placed parts" in lines[4]
    assert lines[5].startswith("groove depth along the tool axis") and lines[6].startswith("carving order: circuit")


def test_plan_carves_the_printed_surface(planned):
    """The plan maps every carving onto the part as it was sliced (its beads), and reports the
    depth along the tool axis against those beads for both mappings: the as-printed one is the
    requested depth on (nearly) every point; the carve summary says which surface was cut."""
    h = json.loads((planned / "plan.json").read_text())["hybrid"]
    for c in h["carvings"]:
        d = c["depth"]
        assert d["requested_mm"] == pytest.approx(0.3)
        assert d["as_printed"]["count"] > 0 and d["stl"]["count"] == d["as_printed"]["count"]
        assert d["as_printed"]["within"] >= 0.9
        assert abs(d["as_printed"]["mean_mm"] - 0.3) < abs(d["stl"]["mean_mm"] - 0.3) + 1e-9


def test_layout_says_it_does_not_carve(tmp_path, capsys):
    p = write_job(tmp_path, '[[parts]]\nmesh = "tag.stl"\ncopies = 2\n[[parts.carve]]\ntext = "{copy}"\n' + FAST)
    assert run_cli(["layout", p, "--out", tmp_path / "out", "--quiet"]) == 0
    err = capsys.readouterr().err
    assert "the job's 2 carving(s) ([[parts.carve]]) are not cut by 'hybridfab layout'" in err


def test_plan_checks_the_head_once_per_program(tmp_path, monkeypatch):
    """The carve pipeline does not check the head inside the plan (the plan checks the program
    it writes, once); ``hybridfab carve`` keeps its own check."""
    import hybridfab.gcode.head_collision as hc

    calls = []
    real = hc.check_program

    def counting(parsed, *a, **k):
        calls.append(len(parsed.moves))
        return real(parsed, *a, **k)

    monkeypatch.setattr(hc, "check_program", counting)
    p = write_job(tmp_path, '[[parts]]\nmesh = "tag.stl"\ncopies = 2\norient = "keep"\n[[parts.carve]]\n'
                            'text = "{copy}"\nheight_mm = 3\nat = [0, 0, 3]\n' + FAST)
    assert run_cli(["plan", p, "--out", tmp_path / "out", "--quiet"]) == 0
    plan = json.loads((tmp_path / "out" / "plan.json").read_text())
    assert len(calls) == 2 == len(plan["hybrid"]["carvings"])
    for c in plan["hybrid"]["carvings"]:
        assert c["head_check"]["contacts"] == 0
    from hybridfab.gcode.parser import parse_file

    rows = sorted(len(parse_file(tmp_path / "out" / c["file"]).moves) for c in plan["hybrid"]["carvings"])
    assert sorted(calls) == rows                       # the programs as written, travel moves included

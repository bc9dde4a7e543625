"""The subtractive head's bodies (tool, holder, spindle) against the placed parts: a side carving
with a tall neighbour is caught with the body named, a plunge too deep is caught, a real carve
passes, the bodies' forward kinematics agree with the kinematics module, and no penetration found
by an independent brute-force check is ever missed."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import trimesh
from hypothesis import given, settings
from hypothesis import strategies as st

from hybridfab.cli import main
from hybridfab.gcode.five_axis import GcodeSettings, write_gcode
from hybridfab.gcode.head_collision import (
    body_points_world,
    check_joints,
    covering_radius,
    head_bodies,
    placed_mesh,
    surface_samples,
)
from hybridfab.kinematics import fk, ik
from hybridfab.machine import load_machine

MACHINE = load_machine("hybrid-gantry")
SUB = MACHINE.subtractive
BODIES = head_bodies(SUB.bodies)
OFFSET = SUB.tool_offset_mm


def _box(lo, hi) -> trimesh.Trimesh:
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    return trimesh.creation.box(extents=hi - lo, transform=trimesh.transformations.translation_matrix((lo + hi) / 2))


#: the carved part: a 20 mm cube; the carving is on its +X face, tool horizontal along +X
CUBE = _box((390, 390, 0), (410, 410, 20))


def _side_carving(depth: float):
    """(joints, tips, kinds) of a groove along Y on the cube's +X face at ``depth``."""
    tips = [(415, 395, 10), (410 - depth, 395, 10)] + [(410 - depth, y, 10) for y in np.arange(396, 405.5, 1.0)]
    tips += [(415, 405, 10), (415, 405, 60)]
    kinds = ["clear", "plunge"] + ["carve"] * 10 + ["retract", "clear"]
    tips = np.array(tips, float)
    joints = ik(tips, np.tile([1.0, 0, 0], (len(tips), 1)), OFFSET)
    return joints, tips, kinds


def _check(parts, depth_program=0.3, depth_allowed=0.3, joints=None, clearance=False):
    q = _side_carving(depth_program)[0] if joints is None else joints
    meshes = [placed_mesh(name, m.vertices, m.faces) for name, m in parts]
    return check_joints(q, np.arange(1, len(q) + 1), OFFSET, BODIES, meshes, depth_mm=depth_allowed,
                        clearance=clearance)


def test_side_carving_alone_is_clear():
    res = _check([("cube", CUBE)])
    assert res.contacts == [] and res.samples > len(_side_carving(0.3)[0])


@pytest.mark.parametrize("tower, body", [(((440, 412, 0), (460, 432, 100)), "holder"),
                                         (((480, 430, 0), (500, 450, 100)), "spindle")])
def test_a_tall_neighbour_next_to_a_side_carving_is_caught_with_the_body_named(tower, body):
    res = _check([("cube", CUBE), ("tower", _box(*tower))])
    assert res.contacts, "the neighbour was not caught"
    assert {c.part for c in res.contacts} == {"tower"}
    assert body in {c.body for c in res.contacts}
    # the holder pass is clear of the spindle's tower and vice versa
    assert {c.body for c in res.contacts} <= {body, "spindle"}


def test_a_neighbour_just_out_of_reach_is_not_reported_and_the_clearances_are_measured():
    # the spindle reaches y <= 405 + 40 = 445 mm; this tower starts 15 mm beyond
    res = _check([("cube", CUBE), ("tower", _box((480, 460, 0), (500, 480, 100)))], clearance=True)
    assert res.contacts == []
    spindle, holder = res.clearance["spindle"], res.clearance["holder"]
    assert spindle["part"] == "tower" and 15.0 - res.margin_mm <= spindle["distance_mm"] <= 15.0 + 1e-6
    # the holder starts 20 mm up the tool, whose tip is 0.3 mm into the cube's face
    assert holder["part"] == "cube" and holder["distance_mm"] == pytest.approx(19.7, abs=0.01)


def test_a_plunge_deeper_than_allowed_is_caught_as_the_tool_shank():
    res = _check([("cube", CUBE)], depth_program=1.5, depth_allowed=0.3)
    assert res.contacts and all(c.body == "tool" and c.shank and c.part == "cube" for c in res.contacts)
    assert "tool shank" in res.contacts[0].message()
    # the same groove is fine when that depth is what was asked
    assert _check([("cube", CUBE)], depth_program=1.5, depth_allowed=1.5).contacts == []


def test_the_cutting_end_may_not_touch_a_neighbour():
    # a thin plate 1 mm from the groove, inside the tool's radius: not the carved part (the cube
    # is nearer to the tip), so even the cutting end may not touch it
    plate = _box((409.0, 399.5, 0), (409.5, 400.2, 30))
    res = _check([("cube", CUBE), ("plate", plate)])
    assert any(c.body == "tool" and c.part == "plate" for c in res.contacts)


def test_surface_samples_cover_the_surface_within_the_stated_radius():
    from scipy.spatial import cKDTree

    mesh = trimesh.creation.cylinder(radius=15, height=60, sections=24)    # long slivers
    pts = surface_samples(mesh.vertices, mesh.faces, 0.5)
    probe, _ = trimesh.sample.sample_surface(mesh, 20000, seed=1)
    d, _ = cKDTree(pts).query(probe)
    assert d.max() <= covering_radius(0.5)
    assert len(pts) < 3 * mesh.area / 0.25                     # about one sample per spacing^2


@settings(max_examples=30, deadline=None)
@given(st.floats(-math.pi, math.pi), st.floats(-math.pi / 2, math.pi / 2),
       st.tuples(st.floats(0, 1000), st.floats(0, 1000), st.floats(-100, 100)))
def test_body_kinematics_agree_with_the_kinematics_module(tz, ty, xyz):
    q = np.array([[*xyz, tz, ty]])
    tip, axis = fk(q, OFFSET)
    tool, holder, spindle = BODIES
    ends = body_points_world(q, OFFSET, tool, [(0, 0, 0), (0, 0, SUB.bodies.tool_length_mm)])[0]
    assert np.allclose(ends[0], tip[0], atol=1e-9)
    assert np.allclose(ends[1], tip[0] + SUB.bodies.tool_length_mm * axis[0], atol=1e-9)
    # the holder starts where the tool ends, the spindle where the holder ends, along the axis
    assert np.allclose(body_points_world(q, OFFSET, holder, [(0, 0, holder.z0)])[0, 0], ends[1], atol=1e-9)
    corners = body_points_world(q, OFFSET, spindle)[0]
    centre = tip[0] + axis[0] * (spindle.z0 + spindle.z1) / 2
    assert np.allclose(corners.mean(axis=0), centre, atol=1e-9)
    along = (corners - tip[0]) @ axis[0]
    assert np.allclose(sorted(set(np.round(along, 6))), [spindle.z0, spindle.z1], atol=1e-6)
    side = np.linalg.norm((corners - tip[0]) - along[:, None] * axis[0], axis=1)
    assert np.allclose(side, math.hypot(spindle.half_x, spindle.half_y), atol=1e-9)


def _body_points(body, step=2.0) -> np.ndarray:
    """Head-frame points filling a body's surface (for the brute-force check)."""
    zs = np.arange(body.z0, body.z1 + 1e-9, step)
    if body.kind == "cylinder":
        t = np.linspace(0, 2 * np.pi, max(int(2 * np.pi * body.radius / step), 8), endpoint=False)
        rs = np.linspace(0, body.radius, max(int(body.radius / step), 1) + 1)
        return np.array([(r * math.cos(a), r * math.sin(a), z) for z in zs for r in rs for a in t])
    xs = np.arange(-body.half_x, body.half_x + 1e-9, step)
    ys = np.arange(-body.half_y, body.half_y + 1e-9, step)
    g = np.array([(x, y, z) for x in xs for y in ys for z in zs])
    on_side = ((np.abs(g[:, 0]) >= body.half_x - 1e-9) | (np.abs(g[:, 1]) >= body.half_y - 1e-9)
               | (g[:, 2] <= body.z0 + 1e-9) | (g[:, 2] >= body.z1 - 1e-9))
    return g[on_side]


@settings(max_examples=10, deadline=None)
@given(st.floats(418, 560), st.floats(350, 470), st.floats(4, 30), st.floats(4, 30), st.floats(3, 90),
       st.floats(0, 30))
def test_a_cut_never_reaches_a_body_of_the_head_into_a_part(x0, y0, dx, dy, h, tilt_back):
    """Random neighbours around a side carving whose retract turns the head back up: any body
    point found inside a neighbour by brute force (dense poses, body surfaces at 2 mm) is a
    contact the check reports."""
    tower = _box((x0, y0, 0), (x0 + dx, y0 + dy, h))
    joints = _side_carving(0.3)[0]
    up = joints[-1].copy()
    up[4] -= math.radians(tilt_back)
    joints = np.r_[joints, up[None]]
    res = _check([("cube", CUBE), ("tower", tower)], joints=joints)
    reported = {c.part for c in res.contacts}
    assert "cube" not in reported
    f = np.linspace(0, 1, 21)[:, None]
    dense = np.concatenate([a + f * (b - a) for a, b in zip(joints[:-1], joints[1:])])
    lo, hi = np.array([x0, y0, 0]), np.array([x0 + dx, y0 + dy, h])
    for body in BODIES:
        w = body_points_world(dense, OFFSET, body, _body_points(body, 3.0)).reshape(-1, 3)
        inside = np.all((w > lo + 1e-6) & (w < hi - 1e-6), axis=1)
        if inside.any():
            assert "tower" in reported, f"{body.name} enters the tower unreported"


def _write_plate(tmp_path, tower_lo, tower_hi):
    """A layout.json with the cube and a tower (meshes centred on their origin, placed by
    their transforms)."""
    parts = []
    for name, (lo, hi) in {"cube": ((390, 390, 0), (410, 410, 20)), "tower": (tower_lo, tower_hi)}.items():
        lo, hi = np.asarray(lo, float), np.asarray(hi, float)
        trimesh.creation.box(extents=hi - lo).export(tmp_path / f"{name}.stl")
        t = np.eye(4)
        t[:3, 3] = (lo + hi) / 2
        parts.append({"name": name, "copy": 1, "mesh": f"{name}.stl", "transform": t.tolist()})
    (tmp_path / "layout.json").write_text(json.dumps({"parts": parts}))


def _write_program(tmp_path, depth=0.3) -> str:
    joints, tips, kinds = _side_carving(depth)
    text = write_gcode(joints, tips, kinds, GcodeSettings(), [f"test groove, depth {0.3:g} mm"])
    (tmp_path / "side.ngc").write_text(text)
    return text


def test_verify_with_parts_names_line_body_and_part(tmp_path, capsys):
    _write_plate(tmp_path, (440, 412, 0), (460, 432, 100))
    text = _write_program(tmp_path)
    args = ["verify", str(tmp_path / "side.ngc"), "--machine", "hybrid-gantry",
            "--parts", str(tmp_path / "layout.json"), "--json"]
    assert main(args) == 1
    v = json.loads(capsys.readouterr().out)
    hits = [x for x in v["violations"] if x["kind"] == "head_collision"]
    assert hits and all("holder hits part 'tower#1'" in x["message"] or "spindle" in x["message"] for x in hits)
    lines = text.splitlines()
    assert all(lines[x["line"] - 1].startswith(("G0 ", "G1 ")) for x in hits)
    assert any("head bodies (tool, holder, spindle) checked against 2 placed part(s)" in n for n in v["notes"])
    assert any("groove depth 0.3 mm from the program's header" in n for n in v["notes"])


def test_verify_with_parts_passes_a_clear_program_and_says_so(tmp_path, capsys):
    _write_plate(tmp_path, (480, 460, 0), (500, 480, 100))
    _write_program(tmp_path)
    assert main(["verify", str(tmp_path / "side.ngc"), "--machine", "hybrid-gantry",
                 "--parts", str(tmp_path / "layout.json")]) == 0
    out = capsys.readouterr().out
    assert out.startswith("OK:") and "checked against 2 placed part(s)" in out and "NOT checked" not in out
    # a plunge too deep for the depth given on the command line
    _write_program(tmp_path, depth=1.5)
    assert main(["verify", str(tmp_path / "side.ngc"), "--machine", "hybrid-gantry",
                 "--parts", str(tmp_path / "layout.json")]) == 1
    assert "tool shank (above the cutting end) hits part 'cube#1'" in capsys.readouterr().out


def test_carve_of_the_example_dome_passes_the_head_check():
    from pathlib import Path

    from hybridfab.config.carve import load_job
    from hybridfab.subtractive.carve import run_job

    job = load_job(Path(__file__).parent.parent / "examples/carve/carve.toml",
                   {"width_mm": 20, "spacing_mm": 1.0, "time_limit_s": 2})
    hc = run_job(job).summary["head_check"]
    assert hc["contacts"] == 0 and hc["parts"] == ["dome"] and hc["samples"] > 100
    assert "carved part only" in hc["checked_against"]


def test_carve_refuses_to_write_an_unsafe_program(tmp_path):
    from hybridfab.config.carve import CarveJob, PartRef
    from hybridfab.errors import UserError
    from hybridfab.subtractive.carve import run_job

    # the example dome with a tall tower standing right beside its top
    dome = trimesh.load(__file__.rsplit("/tests/", 1)[0] + "/examples/carve/dome.stl")
    dome.export(tmp_path / "dome.stl")
    lo, hi = dome.bounds
    c = (lo + hi) / 2
    tower_lo = (hi[0] + 2, c[1] - 10, 0)
    tower_hi = (hi[0] + 22, c[1] + 10, 150)
    trimesh.creation.box(extents=np.subtract(tower_hi, tower_lo)).export(tmp_path / "tower.stl")
    t = np.eye(4)
    t[:3, 3] = (np.asarray(tower_lo) + tower_hi) / 2
    parts = [{"name": "dome", "copy": 1, "mesh": "dome.stl", "transform": np.eye(4).tolist()},
             {"name": "tower", "copy": 1, "mesh": "tower.stl", "transform": t.tolist()}]
    (tmp_path / "layout.json").write_text(json.dumps({"parts": parts}))
    logo = __file__.rsplit("/tests/", 1)[0] + "/examples/carve/logo.svg"
    job = CarveJob(image=logo, width_mm=20, spacing_mm=1.0, time_limit_s=2,
                   part=PartRef(str(tmp_path / "layout.json"), "dome"))
    with pytest.raises(UserError, match=r"unsafe program not written: line \d+: (holder|spindle) hits part 'tower#1'"):
        run_job(job)


def test_a_real_side_carving_with_a_tall_neighbour_is_refused_and_passes_without_it(tmp_path):
    """The example cylinder (lying along X, radius 30) carved on its flank (tool tilted ~68 deg
    towards -Y), with a 150 mm tower 20 mm beside it on that side."""
    from hybridfab.config.carve import CarveJob, PartRef
    from hybridfab.errors import UserError
    from hybridfab.subtractive.carve import run_job

    root = Path(__file__).parent.parent / "examples" / "carve"
    trimesh.creation.box(extents=(20, 20, 150)).export(tmp_path / "tower.stl")
    t = np.eye(4)
    t[:3, 3] = (400, 530, 75)
    cyl = {"name": "cylinder", "copy": 1, "mesh": str(root / "cylinder.stl"), "transform": np.eye(4).tolist()}
    (tmp_path / "alone.json").write_text(json.dumps({"parts": [cyl]}))
    (tmp_path / "plate.json").write_text(json.dumps(
        {"parts": [cyl, {"name": "tower", "copy": 1, "mesh": "tower.stl", "transform": t.tolist()}]}))

    def job(layout):
        return CarveJob(image=str(root / "logo.svg"), width_mm=10, at=(400, 574.02, 45), spacing_mm=1.0,
                        time_limit_s=2, part=PartRef(str(tmp_path / layout), "cylinder"))

    out = run_job(job("alone.json"))
    assert out.summary["head_check"]["contacts"] == 0
    assert out.summary["ik"]["max"]["B"] > 60                       # a side carving indeed
    with pytest.raises(UserError, match=r"line \d+: (holder|spindle) hits part 'tower#1'"):
        run_job(job("plate.json"))

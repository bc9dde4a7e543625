"""The independent collision check (bench/fk_check.py: its own program reader, joint-space
steps, exact body solids, its own surface points) against the head check of
hybridfab.gcode.head_collision: whatever the head check accepts, the independent check finds no
contact beyond the tool's cutting end; a constructed collision is found by both; the room the
layout reserves for the head keeps a tall neighbour clear of a side carving."""

from __future__ import annotations

import importlib.util
import math
import sys
from pathlib import Path

import numpy as np
import pytest
import trimesh
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hybridfab.gcode.five_axis import GcodeSettings, write_gcode
from hybridfab.gcode.head_collision import check_program, placed_mesh
from hybridfab.gcode.parser import parse_gcode
from hybridfab.kinematics import ik
from hybridfab.machine import load_machine

ROOT = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("fk_check_under_test", ROOT / "bench" / "fk_check.py")
fc = importlib.util.module_from_spec(_spec)
sys.modules[_spec.name] = fc              # dataclasses look their module up
_spec.loader.exec_module(fc)

MACHINE = load_machine("hybrid-gantry")
OFFSET = MACHINE.subtractive.tool_offset_mm
DEPTH = 0.3


def _box(lo, hi) -> trimesh.Trimesh:
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    return trimesh.creation.box(extents=hi - lo, transform=trimesh.transformations.translation_matrix((lo + hi) / 2))


CUBE = _box((390, 390, 0), (410, 410, 20))


def _groove(side: bool, tilt_deg: float, y0: float, length: float) -> str:
    """A groove on the cube: on its +X face with the tool horizontal (``side``), or on its top
    with the tool tilted ``tilt_deg`` towards +X; lifted along the axis, then straight up."""
    if side:
        axis = np.array([1.0, 0.0, 0.0])
        surf = [(410.0, y, 10.0) for y in np.linspace(y0, y0 + length, 8)]
    else:
        t = math.radians(tilt_deg)
        axis = np.array([math.sin(t), 0.0, math.cos(t)])
        surf = [(400.0, y, 20.0) for y in np.linspace(y0, y0 + length, 8)]
    surf = np.array(surf)
    cut = surf - DEPTH * axis
    up0, up1 = surf[0] + 5 * axis, surf[-1] + 5 * axis
    tips = np.r_[[up0 + (0, 0, 30)], [up0], cut, [up1], [up1 + (0, 0, 30)]]
    kinds = ["clear", "approach", "plunge"] + ["carve"] * (len(cut) - 1) + ["retract", "clear"]
    joints = ik(tips, np.tile(axis, (len(tips), 1)), OFFSET)
    return write_gcode(joints, tips, kinds, GcodeSettings(), [f"test groove, depth {DEPTH:g} mm"])


def _both(text: str, meshes):
    hc = check_program(parse_gcode(text), MACHINE, [placed_mesh(n, m.vertices, m.faces) for n, m in meshes],
                       depth_mm=DEPTH)
    fk = fc.check(text, MACHINE, meshes, depth_mm=DEPTH)
    return hc, fk


def test_the_program_reader_gives_the_writers_joints():
    text = _groove(True, 0.0, 395.0, 8.0)
    q, lines = fc.read_program(text)
    parsed = parse_gcode(text)
    from hybridfab.gcode.head_collision import program_joints

    ref, ref_lines = program_joints(parsed, MACHINE)
    assert np.allclose(q, ref, atol=1e-6) and list(lines) == list(ref_lines)


def test_the_bodies_signed_distance_is_exact():
    tool, holder, spindle = fc.solids(MACHINE)
    pts = np.array([(0, 0, 10), (5, 0, 10), (0, 0, -2), (3, 4, 100), (60, 0, 100), (0, 0, 200)], float)
    assert fc.signed_distance(pts[:3], tool) == pytest.approx([-tool.radius, 5 - tool.radius, 2.0])
    assert fc.signed_distance(pts[3:4], holder) == pytest.approx([100 - holder.z1])
    assert fc.signed_distance(pts[4:], spindle) == pytest.approx([60 - spindle.hx, 200 - spindle.z1])
    # pieces: the body is their union, so the body's distance is their smallest
    rng = np.random.default_rng(1)
    probe = rng.uniform((-80, -80, -10), (80, 80, 200), (500, 3))
    for s in (holder, spindle):
        d = np.min([fc.signed_distance(probe, pc) for pc in fc.pieces(s)], axis=0)
        out = fc.signed_distance(probe, s) > 0
        assert np.allclose(d[out], fc.signed_distance(probe, s)[out])


def test_the_surface_points_cover_the_surface():
    from scipy.spatial import cKDTree

    mesh = trimesh.creation.cylinder(radius=15, height=60, sections=24)    # long slivers
    pts, nrm = fc.surface_points(mesh.vertices, mesh.faces, 1.0)
    probe, _ = trimesh.sample.sample_surface(mesh, 20000, seed=2)
    assert cKDTree(pts).query(probe)[0].max() <= 1.0
    assert len(pts) < 4 * mesh.area
    assert np.allclose(np.linalg.norm(nrm, axis=1), 1.0)


def test_a_constructed_collision_is_found_by_both():
    tower = _box((440, 412, 0), (460, 432, 100))           # beside a side carving: the holder's way
    hc, fk = _both(_groove(True, 0.0, 395.0, 10.0), [("cube", CUBE), ("tower", tower)])
    assert hc.contacts and fk.contacts
    assert {c["part"] for c in fk.contacts} == {"tower"} and {c.part for c in hc.contacts} == {"tower"}
    assert "holder" in {c["body"] for c in fk.contacts} & {c.body for c in hc.contacts}
    # a plunge deeper than the cutting end: the tool shank in the carved part, for both
    text = _groove(True, 0.0, 395.0, 10.0)
    deep = fc.check(text, MACHINE, [("cube", _box((390, 390, 0), (411.5, 410, 20)))], depth_mm=DEPTH)
    assert deep.contacts and {c["body"] for c in deep.contacts} == {"tool"}


def test_a_clear_program_has_clearances_both_checkers_agree_on():
    tower = _box((480, 460, 0), (500, 480, 100))           # 15 mm beyond the spindle's reach
    hc, fk = _both(_groove(True, 0.0, 395.0, 10.0), [("cube", CUBE), ("tower", tower)])
    assert hc.contacts == [] and fk.contacts == []
    assert fk.clearance["spindle"]["part"] == "tower"
    assert 15.0 - 0.1 <= fk.clearance["spindle"]["distance_mm"] <= 15.0 + 2.0


@settings(max_examples=20, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.booleans(), st.floats(0, 40), st.floats(392, 400), st.floats(2, 8),
       st.floats(412, 520), st.floats(330, 470), st.floats(4, 40), st.floats(4, 40), st.floats(5, 120))
def test_what_the_head_check_accepts_the_independent_check_finds_clear(side, tilt, y0, length, x0, ty0, dx, dy, h):
    """Random neighbours (a box of random size and height beside the cube) and random grooves
    (side or top, tilted): a program the head check accepts has no contact in the independent
    check, and every contact the independent check finds the head check reports too."""
    tower = _box((x0, ty0, 0), (x0 + dx, ty0 + dy, h))
    hc, fk = _both(_groove(side, tilt, y0, length), [("cube", CUBE), ("tower", tower)])
    if not hc.contacts:
        assert fk.contacts == [], fk.contacts[:3]
    assert {(c["line"], c["part"]) for c in fk.contacts} <= {(c.line, c.part) for c in hc.contacts}
    if side or tilt == 0:
        # the tool along the face's normal: only its cutting end is in the cube
        assert "cube" not in {c["part"] for c in fk.contacts}


def test_head_room_in_the_layout_keeps_a_tall_neighbour_off_a_side_carving(tmp_path):
    """A cube carved on its side next to a 100 mm tower: with the side carving's poses given to
    the layout, the cube's collision region covers the head's reach along the tool axis, the
    tower is packed outside it, and both checkers find the carving clear."""
    from hybridfab.additive.layout import CarvePoses, plan_layout
    from hybridfab.config.job import load_job

    _box((-10, -10, 0), (10, 10, 20)).export(tmp_path / "cube.stl")
    _box((-10, -10, 0), (10, 10, 100)).export(tmp_path / "tower.stl")
    (tmp_path / "job.toml").write_text(
        'machine = "hybrid-gantry"\n[[parts]]\nmesh = "cube.stl"\norient = "keep"\n'
        '[[parts]]\nmesh = "tower.stl"\norient = "keep"\n'
        '[layout]\nmargin_mm = 200\ntime_limit_s = 5\nstrategy = "sequential"\n')
    job = load_job(tmp_path / "job.toml")
    surf = np.array([(10.0, y, 10.0) for y in np.linspace(-5, 5, 11)])     # the cube's +X face
    axes = np.tile([1.0, 0, 0], (len(surf), 1))
    lay = plan_layout(job, head_room={0: CarvePoses(surf, axes, DEPTH)})
    cube, tower = lay.parts
    room = np.asarray(cube.head_room)
    face_x = cube.min_rect[2]
    b = MACHINE.subtractive.bodies
    reach = b.tool_length_mm + b.holder_length_mm + b.spindle_z_mm
    assert room[2] >= face_x + reach and room[3] - room[1] >= b.spindle_y_mm
    t = np.asarray(tower.min_rect)
    assert t[2] <= room[0] or t[0] >= room[2] or t[3] <= room[1] or t[1] >= room[3]
    tips = surf @ cube.transform[:3, :3].T + cube.transform[:3, 3]
    ax = axes @ cube.transform[:3, :3].T
    cut = tips - DEPTH * ax
    up0, up1 = tips[0] + 5 * ax[0], tips[-1] + 5 * ax[-1]
    path = np.r_[[up0 + (0, 0, 30)], [up0], cut, [up1], [up1 + (0, 0, 30)]]
    kinds = ["clear", "approach", "plunge"] + ["carve"] * (len(cut) - 1) + ["retract", "clear"]
    text = write_gcode(ik(path, np.r_[ax[:2], ax, ax[-2:]], OFFSET), path, kinds, GcodeSettings(),
                       [f"side groove, depth {DEPTH:g} mm"])
    hc, fk = _both(text, lay.placed_meshes())
    assert hc.contacts == [] and fk.contacts == []


def test_the_keep_out_is_what_reaches_a_neighbour_of_that_height():
    from hybridfab.gcode.head_room import head_keepout

    b = MACHINE.subtractive.bodies
    top = b.tool_length_mm + b.holder_length_mm            # the spindle's underside above the tip
    tip, up = [[0.0, 0.0, 25.0]], [[0.0, 0.0, 1.0]]
    # neighbours lower than the spindle's underside may stand under it: only the holder counts
    low = head_keepout(tip, up, MACHINE, 25 + top - 1, margin_mm=0)
    assert low.bounds[2] == pytest.approx(b.holder_diameter_mm / 2, rel=0.02)
    high = head_keepout(tip, up, MACHINE, 25 + top + 10, margin_mm=0)
    assert high.bounds[2] >= math.hypot(b.spindle_x_mm, b.spindle_y_mm) / 2
    assert head_keepout(tip, up, MACHINE, 20, margin_mm=0).is_empty      # nothing of the head below its tip
    # a horizontal tool: the bodies' full length along the axis, the box's exact width
    side = head_keepout([[0.0, 0.0, 30.0]], [[1.0, 0.0, 0.0]], MACHINE, 100, margin_mm=0)
    reach = top + b.spindle_z_mm + MACHINE.subtractive.safe_height_mm
    assert side.bounds == pytest.approx((0.0, -b.spindle_y_mm / 2, reach, b.spindle_y_mm / 2), abs=1e-6)
    # conservative: every body corner below the height lies inside (random tilted poses)
    from hybridfab.gcode.head_collision import body_points_world, head_bodies

    rng = np.random.default_rng(3)
    a = rng.normal(size=(40, 3))
    a[:, 2] = np.abs(a[:, 2]) + 0.3
    a /= np.linalg.norm(a, axis=1, keepdims=True)
    tips = rng.uniform((0, 0, 0), (30, 30, 40), (40, 3))
    region = head_keepout(tips, a, MACHINE, 70, margin_mm=0.01)
    q = ik(tips, a, OFFSET)
    import shapely

    for body in head_bodies(b):
        w = body_points_world(q, OFFSET, body).reshape(-1, 3)
        low = w[w[:, 2] < 70]
        assert shapely.contains_xy(region, low[:, 0], low[:, 1]).all(), body.name

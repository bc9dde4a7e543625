"""The surface that was printed: the as-printed mesh from a sliced toolpath, the reference depth
against the beads, the carve mapped onto the printed layers, and path.csv's axis columns."""

import csv
import json
import math

import numpy as np
import pytest
import shapely
import trimesh
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hybridfab.config.carve import CarveJob
from hybridfab.errors import UserError
from hybridfab.kinematics import fk
from hybridfab.subtractive.as_printed import (
    Beads,
    as_printed_mesh,
    bead_depth,
    depth_stats,
    layer_regions,
    snap_to_surface,
)
from hybridfab.subtractive.carve import PATH_CSV_COLUMNS, run_job, write_outputs
from hybridfab.toolpath import Island, Layer, PartToolpath, Path
from hybridfab.toolpath.features import Feature

FAST = settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def _loop(cx, cy, r, n):
    a = np.linspace(0, 2 * np.pi, n + 1)
    return np.c_[cx + r * np.cos(a), cy + r * np.sin(a)]


def _disc_part(radii, n_sides, w, h, shift=0.0):
    """Layers of concentric loops (the outer one the external perimeter) filling discs of the
    given radii, bottom to top, each ``shift`` further along +X (outlines that cross): a
    synthetic toolpath with no voids between its beads."""
    sp = 0.8 * w
    layers = []
    for i, R in enumerate(radii):
        z = h * (i + 1)
        centre = (shift * i, 0.3 * shift * (i % 2))
        paths = []
        k, r = 0, R
        while r > 0.1 * w:      # the last loop within 0.9 w of the centre: the stub covers the rest
            feat = Feature.EXTERNAL_PERIMETER if k == 0 else Feature.PERIMETER
            paths.append(Path.extrusion(_loop(*centre, r, n_sides), z, feature=feat, width_mm=w, height_mm=h,
                                        speed_mm_s=20))
            k, r = k + 1, R - (k + 1) * sp
        paths.append(Path.extrusion(np.array([centre, np.add(centre, (0.01, 0))]), z, feature=Feature.SOLID_INFILL,
                                    width_mm=w, height_mm=h, speed_mm_s=20))
        layers.append(Layer(z, h, [Island(paths)], index=i))
    return PartToolpath("disc", layers)


def _bead_xy_distance(part, z, xy, features=None, pick="below"):
    """XY distance from ``xy`` to the nearest bead centre line of the layer whose slab holds z
    (``pick`` the layer below or above a slab boundary)."""
    best = math.inf
    for lay in part.layers:
        lo, hi = lay.z_mm - lay.height_mm, lay.z_mm
        inside = lo - 1e-6 <= z <= hi + 1e-6
        if not inside or (pick == "below" and abs(z - lo) < 1e-6 < abs(z - hi)) or \
                (pick == "above" and abs(z - hi) < 1e-6 < abs(z - lo)):
            continue
        for p in lay.paths():
            if p.is_travel or (features and p.feature not in features):
                continue
            best = min(best, shapely.LineString(p.xyz[:, :2]).distance(shapely.Point(xy)))
    return best


@FAST
@given(n_layers=st.integers(2, 6), r0=st.floats(3.0, 8.0), shrink=st.floats(0.0, 0.6), sides=st.integers(5, 40),
       w=st.floats(0.3, 0.6), h=st.floats(0.1, 0.3), shift=st.sampled_from([0.0, 0.0, 0.37, 1.3]),
       seed=st.integers(0, 1000))
def test_the_mesh_is_closed_and_lies_on_the_beads_boundary(n_layers, r0, shrink, sides, w, h, shift, seed):
    from hybridfab.subtractive.as_printed import _united_mesh

    radii = [r0 - shrink * i for i in range(n_layers)]
    part = _disc_part(radii, sides, w, h, shift)
    mesh = as_printed_mesh(part)
    assert mesh.is_watertight and mesh.is_winding_consistent
    regions = layer_regions(part)
    np.testing.assert_allclose(mesh.volume, sum(r.region.area * r.height for r in regions), rtol=2e-3)
    # built directly, it is the prisms' boolean union (manifold3d), surface for surface
    stacks = [[r.z_top - r.height, r.z_top, r.region.simplify(0.002)] for r in layer_regions(part, quad_segs=4)]
    united = _united_mesh(stacks)
    assert mesh.metadata["as_printed"]["built"] == "stacked"
    # the same surface up to rounding: manifold3d rebuilds the vertices in its own arithmetic
    # (hypothesis found an area 1.2e-7 off, 8.7e-6 mm2 of 71.19 mm2)
    np.testing.assert_allclose([mesh.volume, mesh.area], [united.volume, united.area], rtol=1e-6)
    pts, faces = trimesh.sample.sample_surface(mesh, 150, seed=seed)
    nz = mesh.face_normals[faces, 2]
    # arcs drawn with 4 segments a quarter: GEOS rounds a corner's segment count, so one chord
    # spans up to 1.5 of those 22.5 deg steps (an 11-gon's 32.7 deg corner: one chord, sag
    # 0.0101 mm at w = 0.5); outlines simplified by 0.002 mm
    tol = w / 2 * (1 - math.cos(1.5 * math.pi / 16)) + 0.002
    walls = np.abs(nz) < 1e-6
    for p in pts[walls]:
        # a wall stands where the external perimeter's bead ends: w/2 out from its centre line
        d = _bead_xy_distance(part, p[2], p[:2], {Feature.EXTERNAL_PERIMETER}, pick="any")
        assert abs(d - w / 2) <= tol
    slab_faces = np.abs(nz) > 1 - 1e-9
    tops = {round(z, 9) for lay in part.layers for z in (lay.z_mm, lay.z_mm - lay.height_mm)}
    for p, up in zip(pts[slab_faces], nz[slab_faces] > 0):
        assert round(p[2], 9) in tops
        # on a slab's top (or bottom) face, within a bead of the layer under (or over) it
        assert _bead_xy_distance(part, p[2], p[:2], pick="below" if up else "above") <= w / 2 + tol


def _flat_top(w=0.45, h=0.2, layers=3, size=10.0):
    """Layers of touching parallel lines (spacing 0.8 w) over a square: a flat, void-free top."""
    sp = 0.8 * w
    out = []
    for i in range(layers):
        z = h * (i + 1)
        ys = np.arange(-size / 2, size / 2 + 1e-9, sp)
        paths = [Path.extrusion(np.array([[-size / 2, y], [size / 2, y]]), z, feature=Feature.SOLID_INFILL,
                                width_mm=w, height_mm=h, speed_mm_s=20) for y in ys]
        out.append(Layer(z, h, [Island(paths)], index=i))
    return PartToolpath("slab", out), h * layers


@FAST
@given(depth=st.floats(-0.4, 0.5), tilt=st.floats(0.0, 40.0), az=st.floats(0.0, 360.0),
       x=st.floats(-2.0, 2.0), y=st.floats(-2.0, 2.0))
def test_bead_depth_of_a_tip_at_a_known_depth_under_a_flat_top(depth, tilt, az, x, y):
    part, top = _flat_top()
    t, a = math.radians(tilt), math.radians(az)
    axis = np.array([math.sin(t) * math.cos(a), math.sin(t) * math.sin(a), math.cos(t)])
    tip = np.array([x, y, top - depth])
    d = bead_depth(tip[None], axis[None], part)[0]
    if depth > 0:
        assert d == pytest.approx(depth / math.cos(t), abs=1e-9)
    else:      # in air: minus the distance down the axis to the top
        assert d == pytest.approx(depth / math.cos(t), abs=1e-9)


def _brute_depth(tip, axis, segs, w, h, step=5e-4, reach=3.0):
    """March up the axis testing 'in some bead' by brute force (the reference's own definition)."""
    t = np.arange(0.0, reach, step)
    p = tip + t[:, None] * axis
    inside = np.zeros(len(t), bool)
    for a, b, z in segs:
        e = b - a
        s = np.clip((p[:, :2] - a) @ e / (e @ e), 0, 1)
        near = np.hypot(*(p[:, :2] - a - s[:, None] * e).T) <= w / 2
        inside |= near & (p[:, 2] >= z - h - 1e-12) & (p[:, 2] <= z + 1e-12)
    if not inside[0]:
        return None
    out = np.flatnonzero(~inside)
    return t[out[0] - 1] if out.size else reach


@FAST
@given(seed=st.integers(0, 10_000))
def test_bead_depth_matches_a_brute_force_march_through_random_beads(seed):
    rng = np.random.default_rng(seed)
    w, h = 0.45, 0.2
    segs, layers = [], []
    for i in range(4):
        z = h * (i + 1)
        paths = []
        for _ in range(6):
            a = rng.uniform(-1.5, 1.5, 2)
            b = a + rng.uniform(-2, 2, 2)
            segs.append((a, b, z))
            paths.append(Path.extrusion(np.array([a, b]), z, feature=Feature.SOLID_INFILL, width_mm=w, height_mm=h,
                                        speed_mm_s=20))
        layers.append(Layer(z, h, [Island(paths)], index=i))
    part = PartToolpath("random", layers)
    beads = Beads.of(part)
    checked = 0
    for _ in range(8):
        a, b, z = segs[rng.integers(len(segs))]
        tip = np.r_[a + rng.uniform(0, 1) * (b - a) + rng.uniform(-0.2, 0.2, 2), z - rng.uniform(0, h)]
        axis = rng.normal(size=3)
        axis[2] = abs(axis[2]) + 0.2
        axis /= np.linalg.norm(axis)
        ref = _brute_depth(tip, axis, segs, w, h)
        got = bead_depth(tip[None], axis[None], beads)[0]
        if ref is None:
            assert got <= 0
        else:
            assert got == pytest.approx(ref, abs=1e-3)
            checked += 1
    assert checked


# -- a small sliced dome ----------------------------------------------------------------------------
@pytest.fixture(scope="module")
def dome(tmp_path_factory):
    """A 24 mm dome cap on the gantry's bed, sliced by the built-in slicer at 0.2 mm layers."""
    from hybridfab.additive.slicing import slice_mesh
    from hybridfab.config.slicing import SliceSettings
    from hybridfab.machine import load_machine

    d = tmp_path_factory.mktemp("as_printed")
    m = trimesh.creation.icosphere(subdivisions=4, radius=12.0).slice_plane([0, 0, 5.0], [0, 0, 1.0], cap=True)
    m.apply_translation([400.0, 400.0, -5.0])
    m.export(d / "dome.stl")
    part = slice_mesh(m, SliceSettings(), load_machine("hybrid-gantry"), name="dome", cooling=False)
    return d, part, as_printed_mesh(part)


@pytest.fixture(scope="module")
def carved(dome):
    import cv2

    d, part, surface = dome
    img = np.full((100, 100), 255, np.uint8)
    cv2.circle(img, (50, 50), 35, 0, 8)
    cv2.line(img, (15, 50), (85, 50), 0, 8)        # across the top: the tool passes the pole
    cv2.imwrite(str(d / "ring.png"), img)
    job = CarveJob(mesh=str(d / "dome.stl"), image=str(d / "ring.png"), width_mm=9.0, order_solver="two_opt",
                   time_limit_s=2.0)
    return job, run_job(job, surface=surface, printed=part)


def test_the_dome_is_stepped_by_its_layers(dome):
    _, part, mesh = dome
    assert mesh.is_watertight
    stl = trimesh.load(dome[0] / "dome.stl")
    # the layers' steps: mid-layer sections, so the printed top is h/2 above the mesh's highest point
    assert mesh.bounds[1, 2] == pytest.approx(part.height_mm)
    # the walls stand on the outline of the mid-layer section: the external perimeter is half a
    # width inside it, its bead reaches back out to it
    h0 = part.layers[0].height_mm
    section = stl.section([0, 0, 1.0], [0, 0, h0 / 2])
    first = mesh.section([0, 0, 1.0], [0, 0, h0 / 2])
    width = section.bounds[1, :2] - section.bounds[0, :2]
    np.testing.assert_allclose(first.bounds[1, :2] - first.bounds[0, :2], width, atol=0.02)


@FAST
@given(k=st.integers(0, 10_000))
def test_snapped_points_lie_on_the_printed_surface_and_leave_it_up_the_axis(dome, k):
    _, part, mesh = dome
    stl = trimesh.load(dome[0] / "dome.stl")
    rng = np.random.default_rng(k)
    pts, faces = trimesh.sample.sample_surface(stl, 30, seed=k)
    # (at the foot of the part the normal's line runs under the bed: no printed surface on it)
    up = (stl.face_normals[faces, 2] > 0.3) & (pts[:, 2] > 0.5)
    pts, nrm = pts[up], stl.face_normals[faces[up]]
    snapped, t = snap_to_surface(pts, nrm, mesh)
    ok = np.isfinite(t)
    assert ok.all()
    assert np.abs(t).max() <= 0.2 + 0.25     # within a layer step and the bead's half width
    _, dist, _ = trimesh.proximity.closest_point(mesh, snapped)
    assert dist.max() < 1e-6
    eps = 1e-3 * rng.uniform(0.5, 1.0)
    assert mesh.contains(snapped - eps * nrm).all()
    assert not mesh.contains(snapped + eps * nrm).any()


def test_the_carve_lies_on_the_printed_surface_at_depth(dome, carved):
    _, part, mesh = dome
    job, out = carved
    tp = out.toolpath
    c = tp.carve
    assert out.summary["surface"]["mapped_onto"] == "as-printed"
    _, dist, _ = trimesh.proximity.closest_point(mesh, tp.part[c])
    assert dist.max() < 1e-6
    # measured against the printed layers themselves (the mesh), every groove is depth_mm deep
    _, t = snap_to_surface(tp.tip[c], tp.axis_machine[c], mesh, reach_mm=1.0)
    np.testing.assert_allclose(t, job.depth_mm, atol=1e-6)
    # along the axis the program commands (tilted by up to the IK's axis error near the pole)
    _, t = snap_to_surface(tp.tip[c], tp.commanded[c], mesh, reach_mm=1.0)
    err = math.radians(out.summary["ik"]["max_axis_error_deg"])
    np.testing.assert_allclose(t, job.depth_mm, atol=job.depth_mm * (1 / math.cos(err) - math.cos(err)) + 1e-6)
    # the tool axis is the mesh's smooth normal, not the steps' (which flip between 0 and 90 deg)
    step = np.flatnonzero(np.array(tp.kinds[1:]) == "carve")           # consecutive cuts of one path
    turn = np.degrees(np.arccos(np.clip(np.sum(tp.axis[step + 1] * tp.axis[step], 1), -1, 1)))
    assert step.size > 100 and turn.max() < 5.0


def test_depth_report_as_printed_against_stl(carved, dome):
    _, part, _ = dome
    job, out = carved
    d = out.summary["depth"]
    ap, stl = d["as_printed"], d["stl"]
    assert d["program"] == "as_printed" and ap["count"] == stl["count"] == int(out.toolpath.carve.sum())
    # measured on this dome (built-in slicer, 0.2 mm layers): ~93 % as printed, ~45 % on the STL
    assert ap["within"] >= 0.9
    assert stl["within"] <= 0.6
    assert ap["within"] - stl["within"] >= 0.3
    assert abs(ap["p95_mm"] - 0.3) < 0.01
    # what misses is where the beads leave voids (between the inner perimeter and the solid
    # infill): the depth measured against the filled layers is exact (test above), so every
    # miss is a tip or a ray in a gap between beads
    c = out.toolpath.carve
    off = np.zeros(3)
    depth = bead_depth(out.toolpath.tip[c] - off, out.toolpath.commanded[c], part)
    miss = np.abs(depth - job.depth_mm) > 0.05
    assert np.mean(miss) == pytest.approx(1 - ap["within"])
    for tip, axis, got in zip(out.toolpath.tip[c][miss][:15], out.toolpath.commanded[c][miss][:15], depth[miss][:15]):
        probe = tip + max(got, 0.0) * axis + 1e-4 * axis     # just past where the beads stop
        assert _bead_xy_distance(part, probe[2], probe[:2], pick="any") > (0.4 / 2) - 1e-6


def test_depth_stats():
    s = depth_stats([0.3, 0.34, 0.36, -0.1, -np.inf], 0.3)
    assert s["count"] == 5 and s["within"] == pytest.approx(2 / 5)
    assert s["in_air"] == 2 and s["no_material"] == 1
    assert s["mean_mm"] == pytest.approx(np.mean([0.3, 0.34, 0.36, -0.1]))


def test_path_csv_axis_columns_are_the_programs_axis(carved, tmp_path):
    job, out = carved
    write_outputs(out, tmp_path, report=False)
    rows = list(csv.DictReader((tmp_path / "path.csv").open()))
    assert tuple(rows[0]) == PATH_CSV_COLUMNS
    axis = np.array([[float(r[k]) for k in ("nx", "ny", "nz")] for r in rows])
    normal = np.array([[float(r[k]) for k in ("normal_x", "normal_y", "normal_z")] for r in rows])
    _, fk_axis = fk(out.joints, (0.0, 100.0, 120.0))
    np.testing.assert_allclose(axis, fk_axis, atol=1e-6)       # identity pose: part frame = bed frame
    # near the pole the program's axis is not the normal (theta_z held or ramped there)
    gap = np.degrees(np.arccos(np.clip(np.sum(axis * normal, 1), -1, 1)))
    assert out.summary["ik"]["pole_ramps"] >= 1 and gap.max() > 0.01
    assert gap.max() <= out.summary["ik"]["max_axis_error_deg"] + 1e-6
    summary = json.loads((tmp_path / "carve.json").read_text())
    assert summary["depth"]["as_printed"]["count"] == int(out.toolpath.carve.sum())


def test_as_printed_needs_the_printed_part(dome):
    d, part, _ = dome
    job = CarveJob(mesh=str(d / "dome.stl"), text="A", surface="as-printed")
    with pytest.raises(UserError, match="needs the printed part"):
        run_job(job)
    with pytest.raises(UserError, match="extrudes nothing"):
        as_printed_mesh(PartToolpath("empty", []))


# -- hybridfab carve --layout plan.json: the placed part sliced again -------------------------------
def _plan_json(d, *, slicing=None, source=None, name="plan.json"):
    """A plan.json holding the dome at its place (identity transform), as ``hybridfab plan``
    writes it: ``layout.parts[]``, ``source`` (the job file) and ``slicing``."""
    data = {"machine": "hybrid-gantry", "source": source or "",
            "layout": {"parts": [{"name": "dome", "copy": 1, "mesh": str(d / "dome.stl"),
                                  "transform": np.eye(4).tolist()}]}}
    if slicing is not None:
        data["slicing"] = slicing
    (d / name).write_text(json.dumps(data))
    return d / name


def _carve_cli(d, layout, out, *extra):
    import subprocess
    import sys

    return subprocess.run([sys.executable, "-m", "hybridfab", "carve", "--layout", str(layout), "--part", "dome",
                           "--text", "I", "--height-mm", "4", "--order-solver", "two_opt", "--time-limit", "2",
                           "--out", str(out), "--no-report", *extra], capture_output=True, text=True)


def test_cli_carves_a_plan_part_on_its_printed_layers(dome, tmp_path):
    import dataclasses

    from hybridfab.config.slicing import SliceSettings

    d, part, _ = dome
    plan = _plan_json(d, slicing={"settings": dataclasses.asdict(SliceSettings()), "parts": {}})
    r = _carve_cli(d, plan, tmp_path / "a")
    assert r.returncode == 0, r.stderr
    assert "as-printed mapping (the program): mean" in r.stdout and "STL mapping: mean" in r.stdout
    s = json.loads((tmp_path / "a" / "carve.json").read_text())
    assert s["surface"]["mapped_onto"] == "as-printed" and "slicing record" in s["surface"]["sliced_with"]
    assert s["depth"]["as_printed"]["within"] > s["depth"]["stl"]["within"]
    assert "from the printed layers" in (tmp_path / "a" / "carve.gcode").read_text().splitlines()[1]
    # --surface mesh: the program on the mesh, no slicing, no depth report
    r = _carve_cli(d, plan, tmp_path / "b", "--surface", "mesh")
    assert r.returncode == 0, r.stderr
    s = json.loads((tmp_path / "b" / "carve.json").read_text())
    assert s["surface"]["mapped_onto"] == "mesh" and s["depth"] is None
    assert "depth: not measured" in r.stdout


def test_cli_takes_the_slicing_from_the_plans_job_file(dome, tmp_path):
    d, _, _ = dome
    (d / "job.toml").write_text('machine = "hybrid-gantry"\n[[parts]]\nmesh = "dome.stl"\nname = "dome"\n'
                                '[slicing]\nlayer_height_mm = 0.3\nfirst_layer_height_mm = 0.3\n')
    plan = _plan_json(d, source=str(d / "job.toml"), name="old-plan.json")
    r = _carve_cli(d, plan, tmp_path / "c")
    assert r.returncode == 0, r.stderr
    s = json.loads((tmp_path / "c" / "carve.json").read_text())
    assert s["surface"]["sliced_with"] == "the [slicing] of job.toml"
    # 0.3 mm layers: the text on the flat top is cut into the top of the highest 0.3 mm layer
    from hybridfab.additive.slicing.sections import layer_heights

    top = layer_heights(7.0, 0.3, 0.3)[-1]
    assert abs(top - 7.0) > 0.05
    assert max(r_["z"] for r_ in _rows(tmp_path / "c")) == pytest.approx(top, abs=1e-9)


def _rows(folder):
    return [{k: float(v) for k, v in r.items()} for r in csv.DictReader((folder / "path.csv").open())
            if r["carve"] == "1"]


def test_cli_without_slicing_settings_warns_or_refuses(dome, tmp_path):
    d, _, _ = dome
    layout = _plan_json(d, name="layout.json")      # like layout.json: no source, no slicing record
    r = _carve_cli(d, layout, tmp_path / "d")
    assert r.returncode == 0, r.stderr
    assert "warning: layout.json does not say how its parts are sliced" in r.stderr
    assert json.loads((tmp_path / "d" / "carve.json").read_text())["surface"]["mapped_onto"] == "mesh"
    r = _carve_cli(d, layout, tmp_path / "e", "--surface", "as-printed")
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert "surface = as-printed: layout.json does not say how its parts are sliced" in r.stderr


def test_cli_as_printed_needs_a_part_of_a_plan(dome, tmp_path):
    import subprocess
    import sys

    d, _, _ = dome
    r = subprocess.run([sys.executable, "-m", "hybridfab", "carve", "--mesh", str(d / "dome.stl"), "--text", "I",
                        "--surface", "as-printed", "--out", str(tmp_path / "f"), "--no-report"],
                       capture_output=True, text=True)
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert "surface = as-printed needs the print job" in r.stderr


def test_surface_mesh_keeps_the_program_on_the_mesh_and_still_measures_both(dome, carved):
    import dataclasses

    _, part, surface = dome
    job, as_printed = carved
    out = run_job(dataclasses.replace(job, surface="mesh"), surface=surface, printed=part)
    assert out.summary["surface"]["mapped_onto"] == "mesh" and "as_printed_offset_mm" in out.summary["surface"]
    d = out.summary["depth"]
    assert d["program"] == "stl"
    # the same two mappings, measured the same way, whichever the program is (the path order
    # may differ if the ordering ran out of time; the statistics do not depend on it)
    for key in ("as_printed", "stl"):
        a, b = d[key], as_printed.summary["depth"][key]
        assert a["count"] == b["count"]
        assert a["within"] == pytest.approx(b["within"], abs=0.01)
        assert a["mean_mm"] == pytest.approx(b["mean_mm"], abs=2e-3)
    stl = trimesh.load(dome[0] / "dome.stl")
    _, dist, _ = trimesh.proximity.closest_point(stl, out.toolpath.part[out.toolpath.carve])
    assert dist.max() < 1e-6

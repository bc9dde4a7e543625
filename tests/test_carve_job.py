"""The carve job end to end: CLI, TOML loader, G-code dialect, path.csv, carve.json, report."""

import csv
import json
import re
from pathlib import Path

import cv2
import numpy as np
import pytest
import trimesh

from hybridfab.cli import main
from hybridfab.config.carve import CarveJob, load_job
from hybridfab.errors import UserError
from hybridfab.kinematics import fk
from hybridfab.subtractive.carve import run_job

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "carve"


@pytest.fixture(scope="module")
def inputs(tmp_path_factory):
    d = tmp_path_factory.mktemp("carve")
    dome = trimesh.creation.icosphere(subdivisions=4, radius=40.0).slice_plane([0, 0, 15.0], [0, 0, 1.0], cap=True)
    dome.apply_translation([300.0, 300.0, -15.0])
    dome.export(d / "dome.stl")
    img = np.full((200, 300), 255, np.uint8)
    cv2.putText(img, "H8", (20, 160), cv2.FONT_HERSHEY_SIMPLEX, 5, 0, 14)
    cv2.imwrite(str(d / "logo.png"), img)
    (d / "job.toml").write_text('mesh = "dome.stl"\nimage = "logo.png"\nwidth_mm = 25\nat = [300, 300, 25]\n'
                                'depth_mm = 0.2\n')
    return d


def _words(gcode: str):
    for line in gcode.splitlines():
        code = re.sub(r"\(.*?\)", "", line).strip()
        if code:
            yield code, re.findall(r"([A-Z])(-?[0-9.]+)", code)


@pytest.fixture(scope="module")
def carved(inputs, tmp_path_factory):
    out = tmp_path_factory.mktemp("out")
    assert main(["carve", str(inputs / "job.toml"), "--out", str(out)]) == 0
    return out


def test_outputs_exist(carved):
    for name in ("carve.gcode", "path.csv", "carve.json", "report.html", "paths.png", "flattened.png",
                 "part.png"):
        assert (carved / name).is_file() and (carved / name).stat().st_size > 0, name
    html = (carved / "report.html").read_text()
    # plotly.js inlined (works offline): no script loaded from the network, the library is in the file
    assert "plotly" in html.lower() and not re.search(r"<script[^>]*src=", html) and len(html) > 1_000_000


def test_gcode_dialect(carved):
    text = (carved / "carve.gcode").read_text()
    codes = list(_words(text))
    letters = {w for _, ws in codes for w, _ in ws}
    assert not letters & {"A", "U", "V", "W", "N", "E"}
    assert {"X", "Y", "Z", "B", "C"} <= letters
    flat = [c for c, _ in codes]
    assert flat[:3] == ["G21", "G90", "G17"] and "G93" in flat[:5]
    assert not any(re.match(r"M(400|84|104|109|140|190)\b", c) for c in flat)
    feed = [(c, ws) for c, ws in codes if c.startswith("G1 ")]
    assert feed and all(any(w == "F" and float(v) > 0 for w, v in ws) for _, ws in feed)
    assert flat[-1] == "M2"


def test_inverse_time_f_matches_tip_speed(carved):
    """F in G93 = 1 / minutes: F * tip length = the carving feed, for the carving moves."""
    rows = list(csv.reader((carved / "path.csv").open()))
    summary = json.loads((carved / "carve.json").read_text())
    codes = [ws for c, ws in _words((carved / "carve.gcode").read_text()) if c.startswith(("G0 ", "G1 "))]
    q = np.array([[float(dict(ws)[k]) for k in "XYZCB"] for ws in codes])
    q[:, 3:] = np.radians(q[:, 3:])
    tip, axis = fk(q, (0.0, 100.0, 120.0))
    f = np.array([float(dict(ws).get("F", "nan")) for ws in codes])
    kinds = [c for c in (carved / "carve.gcode").read_text().splitlines() if c.startswith(("G0 ", "G1 "))]
    assert len(kinds) == len(rows) - 1 == summary["point_count"]
    step = np.r_[np.nan, np.linalg.norm(np.diff(tip, axis=0), axis=1)]
    carve = np.array([r[-1] == "1" for r in rows[1:]])
    is_carve = carve & np.r_[False, carve[:-1]] & (step > 0.05)  # short moves: print rounding dominates
    speed = f[is_carve] * step[is_carve]
    assert np.allclose(speed, 600.0, rtol=5e-3)  # the profile's feed_carve_mm_min
    # path.csv's axis columns are the tool axis the program commands (identity pose, no frame
    # offset; the G-code's angles are rounded to 4 decimals), its normal columns the surface's
    n = np.array([[float(x) for x in r[5:8]] for r in rows[1:]])
    assert np.max(np.degrees(np.arccos(np.clip(np.sum(axis * n, 1), -1, 1)))) < 1e-3
    normal = np.array([[float(x) for x in r[8:11]] for r in rows[1:]])
    assert np.max(np.degrees(np.arccos(np.clip(np.sum(axis * normal, 1), -1, 1)))) < summary["ik"]["max_axis_error_deg"] + 0.01


def test_path_csv(carved):
    rows = list(csv.reader((carved / "path.csv").open()))
    assert rows[0] == ["u", "v", "x", "y", "z", "nx", "ny", "nz", "normal_x", "normal_y", "normal_z", "carve"]
    data = np.array([[float(x) for x in r] for r in rows[1:]])
    assert set(np.unique(data[:, 11])) == {0.0, 1.0}
    assert np.allclose(np.linalg.norm(data[:, 5:8], axis=1), 1.0, atol=1e-9)
    assert np.allclose(np.linalg.norm(data[:, 8:11], axis=1), 1.0, atol=1e-9)
    digits = [len(re.sub(r"[-.]|e.*", "", x).lstrip("0")) for r in rows[1:50] for x in r[2:5]]
    assert max(digits) >= 9


def test_summary(carved):
    s = json.loads((carved / "carve.json").read_text())
    for key in ("point_count", "carve_length_mm", "penup_length_mm", "lifts", "projection_metrics", "ik",
                "flattening"):
        assert key in s
    assert set(s["projection_metrics"]) == {"flatten", "orthogonal"}
    assert s["flattening"]["result"]["status"] in ("feasible", "optimal")
    assert s["penup_length_mm"] <= s["penup_nearest_neighbour_mm"] + 1e-9
    assert s["lifts"] == s["logo"]["polylines"] - 1


def test_flags_form_and_options(inputs, tmp_path):
    rc = main(["carve", "--out", str(tmp_path), "--mesh", str(inputs / "dome.stl"), "--image",
               str(inputs / "logo.png"), "--width-mm", "20", "--at", "300,300,25", "--angle", "30",
               "--projection", "orthogonal", "--flatten-solver", "lscm", "--feed-mode",
               "units_per_minute", "--no-report"])
    assert rc == 0
    s = json.loads((tmp_path / "carve.json").read_text())
    assert s["projection"] == "orthogonal" and s["flattening"]["result"]["solver"] == "lscm"
    text = (tmp_path / "carve.gcode").read_text()
    assert "G94" in text and "G93" not in text and not (tmp_path / "report.html").exists()


def test_toml_is_strict(inputs, tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('mesh = "x.stl"\nimage = "y.png"\nwidht_mm = 3\n')
    with pytest.raises(UserError, match="did you mean 'width_mm'"):
        load_job(bad)
    bad.write_text('mesh = "x.stl"\nimage = "y.png"\nprojection = "cylindrical"\n')
    with pytest.raises(UserError, match="projection"):
        load_job(bad)
    with pytest.raises(UserError, match="width_mm"):
        CarveJob(mesh="a", image="b", width_mm=0.0)


@pytest.mark.parametrize("case", ["unreadable", "blank", "zero_width", "no_subtractive", "outside_limits",
                                  "too_big"])
def test_bad_jobs_exit_2_with_one_line(inputs, tmp_path, capsys, case):
    args = ["carve", "--out", str(tmp_path), "--mesh", str(inputs / "dome.stl"), "--image",
            str(inputs / "logo.png"), "--at", "300,300,25", "--no-report"]
    if case == "unreadable":
        (tmp_path / "x.png").write_bytes(b"\x89PNG garbage")
        args[args.index(str(inputs / "logo.png"))] = str(tmp_path / "x.png")
    elif case == "blank":
        cv2.imwrite(str(tmp_path / "b.png"), np.full((40, 40), 255, np.uint8))
        args[args.index(str(inputs / "logo.png"))] = str(tmp_path / "b.png")
    elif case == "zero_width":
        job = tmp_path / "z.toml"
        job.write_text(f'mesh = "{inputs / "dome.stl"}"\nimage = "{inputs / "logo.png"}"\nwidth_mm = 0\n')
        args = ["carve", str(job), "--out", str(tmp_path)]
    elif case == "no_subtractive":
        args += ["--machine", "desktop"]
    elif case == "outside_limits":
        m = trimesh.load(inputs / "dome.stl")
        m.apply_translation([-300.0, -300.0, 0.0])  # around the origin: Y below the axis travel
        m.export(tmp_path / "origin.stl")
        args[args.index(str(inputs / "dome.stl"))] = str(tmp_path / "origin.stl")
        args[args.index("300,300,25")] = "0,0,25"
    elif case == "too_big":
        args += ["--width-mm", "200"]
    assert main(args) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("hybridfab: error:") and "\n" not in err, err


def test_example_job_loads():
    job = load_job(EXAMPLE / "carve.toml")
    assert Path(job.mesh).is_file() and Path(job.image).is_file()


def test_pose_moves_the_carving(inputs):
    base = load_job(inputs / "job.toml", {"width_mm": 10.0})
    pose = ((1.0, 0, 0, 50.0), (0, 1.0, 0, 20.0), (0, 0, 1.0, 0), (0, 0, 0, 1.0))
    a = run_job(base)
    b = run_job(load_job(inputs / "job.toml", {"width_mm": 10.0, "pose": pose}))
    assert np.allclose(b.toolpath.tip - a.toolpath.tip, [50.0, 20.0, 0.0], atol=1e-9)
    assert np.allclose(b.toolpath.part, a.toolpath.part)


def test_our_own_carve_gcode_verifies_and_estimates_right(carved, capsys):
    """verify reads carve.gcode as a 5-axis program (no false soft limits on the carriage's
    negative Z), and estimate times its G93 moves as 1 / F minutes each."""
    from hybridfab.gcode.estimate import estimate_file
    from hybridfab.gcode.parser import parse_file
    from hybridfab.machine import load_machine

    g = carved / "carve.gcode"
    capsys.readouterr()
    assert main(["verify", str(g), "--machine", "hybrid-gantry"]) == 0
    out = capsys.readouterr().out
    assert "OK:" in out and "soft_limit" not in out
    p = parse_file(g)
    commanded = float(np.nansum(p.move_time_s))
    est = estimate_file(g, load_machine("hybrid-gantry"))
    sel = np.isfinite(p.move_time_s)
    assert commanded <= est.row_time_s[sel].sum() <= 1.15 * commanded

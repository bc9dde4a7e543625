"""`hybridfab plan` / `resequence` / `demo`: outputs, plan.json keys, errors (exit 2)."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import trimesh

from hybridfab.gcode.moves import Kind
from hybridfab.gcode.parser import parse_file

DATA = Path(__file__).parent / "data" / "gcode"
KEYS = {"strategy", "band_heights_mm", "print_time_s", "transition_time_s", "transitions", "total_time_s",
        "parts", "results", "verdict", "comparison", "cooling_s", "estimate"}


def cli(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "hybridfab", *map(str, args)], capture_output=True,
                          text=True, cwd=cwd, timeout=600)


@pytest.fixture(scope="module")
def job(tmp_path_factory):
    d = tmp_path_factory.mktemp("job")
    trimesh.creation.box((8, 8, 1.2)).apply_translation((0, 0, 0.6)).export(d / "box.stl")
    trimesh.creation.cylinder(radius=4, height=1.0, sections=24).apply_translation((0, 0, 0.5)).export(d / "cyl.stl")
    (d / "job.toml").write_text("""machine = "desktop"
[[parts]]
mesh = "box.stl"
orient = "keep"
copies = 2
[[parts]]
mesh = "cyl.stl"
orient = "keep"
[layout]
solver = ["cpsat", "ga"]
time_limit_s = 2
[slicing]
perimeters = 1
top_layers = 1
bottom_layers = 1
[plan]
band_divisors = [1]
""")
    return d / "job.toml"


def test_plan_writes_gcode_json_and_report(job, tmp_path):
    r = cli("plan", job, "--out", tmp_path / "o", "--compare", "--quiet")
    assert r.returncode == 0, r.stderr
    data = json.loads((tmp_path / "o" / "plan.json").read_text())
    assert KEYS <= set(data)
    assert data["verdict"]["ok"]
    assert {"layer", "sequential"} <= set(data["comparison"])
    stages = {x["stage"] for x in data["results"]}
    assert {"pack", "transition"} <= stages
    assert len(data["parts"]) == 3 and all(len(p["footprint"]) >= 3 for p in data["parts"])
    # the settings the parts were sliced with, so that carving can rebuild the printed layers
    assert data["slicing"]["settings"]["perimeters"] == 1 and data["slicing"]["parts"] == {}
    html = (tmp_path / "o" / "report.html").read_text()
    assert "data:image/png;base64," in html and "Verifier" in html and "<table>" in html
    # the verify command agrees, reading the footprints from plan.json
    r = cli("verify", tmp_path / "o" / "plate.gcode", "--machine", "desktop", "--parts", tmp_path / "o" / "plan.json")
    assert r.returncode == 0, r.stdout + r.stderr


def test_resequence_keeps_the_extrusion_of_prusaslicer(tmp_path):
    src = DATA / "prusa_two_objects.gcode"
    r = cli("resequence", src, "--machine", "desktop", "--strategy", "layer", "--out", tmp_path / "r", "--quiet")
    assert r.returncode == 0, r.stdout + r.stderr
    a, b = parse_file(src), parse_file(tmp_path / "r" / "plate.gcode")

    def per_part(p):
        m = p.moves
        pr = m.kind == Kind.PRINT
        return {p.objects[k].base_name: float(m.de[pr & (m.part == k)].sum()) for k in np.unique(m.part[pr])}

    from hybridfab.additive.gcode_import import import_gcode

    # unlabelled extrusion (PrusaSlicer's skirt) belongs to the part printed next, as on import
    pa = {p.name: p.extruded_mm for p in import_gcode(src).parts}
    pb = per_part(b)
    assert pa.keys() == pb.keys()
    for k in pa:
        assert pb[k] == pytest.approx(pa[k], rel=1e-5)
    total = float(a.moves.de[a.moves.kind == Kind.PRINT].sum())
    assert sum(pb.values()) == pytest.approx(total, rel=1e-5)
    assert per_part(a).keys() == pb.keys()


@pytest.mark.parametrize("args, needle", [
    (("plan", "missing.toml", "--out", "o"), "not found"),
    (("resequence", "missing.gcode", "--out", "o"), "not found"),
    (("resequence", str(DATA / "prusa_two_objects.gcode"), "--strategy", "band", "--out", "o"), "impossible"),
    (("resequence", str(DATA / "prusa_two_objects.gcode"), "--machine", "nosuch", "--out", "o"), "unknown machine"),
])
def test_cli_errors_exit_2(args, needle, tmp_path):
    r = cli(*args, cwd=tmp_path)
    assert r.returncode == 2, r.stdout + r.stderr
    assert needle in r.stderr and "Traceback" not in r.stderr


def test_bad_plan_section_is_rejected(job, tmp_path):
    bad = tmp_path / "bad.toml"
    for f in job.parent.glob("*.stl"):
        shutil.copy(f, tmp_path / f.name)
    bad.write_text(job.read_text().replace("band_divisors = [1]", "band_divisor = [1]"))
    r = cli("plan", bad, "--out", tmp_path / "o")
    assert r.returncode == 2 and "band_divisors" in r.stderr


def test_demo_plans_the_hybrid_example_too(tmp_path, monkeypatch, capsys):
    """``hybridfab demo`` plans the hybrid example (print, then carve in place) with the hybrid
    job (no strategy comparison), into DIR/hybrid; the print examples with --compare."""
    import hybridfab.additive.plan as plan_mod
    import hybridfab.commands.plan as plan_cmd
    import hybridfab.hybrid as hybrid_mod
    from hybridfab.commands.demo import JOB_FILES

    calls = []

    def fake(kind):
        def run(job, out, *, compare, quiet, report):
            calls.append((kind, Path(job.parts[0].mesh).name, Path(out).name, compare))
            return {"comparison": {}, "verdict": None}
        return run

    monkeypatch.setattr(plan_mod, "run_plan", fake("plan"))
    monkeypatch.setattr(hybrid_mod, "run_hybrid", fake("hybrid"))
    monkeypatch.setattr(plan_cmd, "summary_lines", lambda data, out: [])
    from hybridfab.cli import main

    assert main(["demo", "--out", str(tmp_path), "--quiet"]) == 0
    assert [(k, o, c) for k, _, o, c in calls] == [("plan", "two_towers", True), ("plan", "five_parts", True),
                                                   ("hybrid", "hybrid", False)]
    assert calls[-1][1] == "dome.stl" and JOB_FILES["hybrid"][0].parent.name == "hybrid"
    assert str(tmp_path / "hybrid" / "report.html") in capsys.readouterr().out

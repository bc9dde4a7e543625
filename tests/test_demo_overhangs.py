"""The demo's parts, each sliced alone as its job asks (``examples/plan/five_parts.toml``: the
parts with support; ``examples/hybrid/job.toml``: a dome and a tag, whose slope bands lie over
their infill), and run through the verifier's overhang check: what rests on nothing, per
feature. (The whole demo is too slow for a test: one part at a time.)"""

from pathlib import Path

import pytest
import trimesh

from hybridfab.additive.slicing import slice_mesh
from hybridfab.additive.slicing.part import place_centred
from hybridfab.config.job import load_job
from hybridfab.gcode.overhang import check_overhangs
from hybridfab.gcode.parser import parse_gcode
from hybridfab.gcode.writer import write_plate
from hybridfab.toolpath import Plate

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
JOBS = {"five_parts": EXAMPLES / "plan" / "five_parts.toml", "hybrid": EXAMPLES / "hybrid" / "job.toml"}

#: the extrusion over air each part may keep, in all and per feature (measured; before bridges
#: were judged for every feature and the slicer anchored its line ends, held its support lines
#: on the layer below and brought support close to the walls where the XY gap left none, the
#: check found 59 / 89 / 212 mm on the pawn, B2 and moai)
RESIDUE = {
    # the support lines round the narrowing neck end on the layer below
    ("five_parts", "pawn"): (0.0, {}),
    # the 0.68 mm step of the web at z = 3 (70 deg from vertical) has support 0.1 mm from the web
    ("five_parts", "B2"): (0.0, {}),
    # the small holes in the head's base closing in over wider ones below have support round them
    ("five_parts", "moai"): (0.0, {}),
    # nothing: the solid bands on their slopes end on the lines below
    ("hybrid", "dome"): (0.0, {}),
    ("hybrid", "tag"): (0.0, {}),
}


@pytest.fixture(scope="module")
def jobs():
    return {k: load_job(v) for k, v in JOBS.items()}


@pytest.mark.parametrize("job_name, name", sorted(RESIDUE))
def test_a_demo_part_rests_on_what_is_below(jobs, job_name, name):
    job = jobs[job_name]
    spec = next(p for p in job.parts if Path(p.mesh).stem == name)
    machine = job.load_machine()
    mesh = trimesh.load(spec.mesh)
    mesh.apply_scale(spec.scale)
    part = slice_mesh(place_centred(mesh, machine), job.slicing, machine, name=name)
    parsed = parse_gcode(write_plate(Plate([part]), machine))
    if job_name == "five_parts":
        assert parsed.support_filament_mm() > 20          # it has support, and rests on it
    r = check_overhangs(parsed, filament_mm=machine.extrusion.filament_diameter_mm,
                        nozzle_mm=machine.extrusion.nozzle_diameter_mm)
    total, per = RESIDUE[job_name, name]
    assert r.unsupported_mm <= total, r.by_feature
    for feat, mm in r.by_feature.items():
        assert mm <= per.get(feat, 0.0), (feat, r.by_feature)
    assert r.excused_bridge_mm > 50                         # the bridges it does span

"""The demo plate's parts with support, each sliced alone as ``examples/plan/five_parts.toml``
asks (its scale and layer height) and run through the verifier's overhang check: what rests on
nothing, per feature. (The whole demo is too slow for a test: one part at a time.)"""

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

JOB = Path(__file__).resolve().parents[1] / "examples" / "plan" / "five_parts.toml"

#: the demo's parts with support: the longest stretch over air each may keep, per feature, and
#: what it is (each measured, then a little room; the check before bridges were judged for every
#: feature, and before the slicer anchored line ends and held its support, found 59 / 89 / 212 mm)
RESIDUE = {
    # the tips of support columns trimmed round the pawn's narrowing neck, and one bridge line's
    # end turning over air
    "pawn": (3.0, {"Support material": 2.0, "Bridge infill": 1.0, "Solid infill": 0.5}),
    # a 0.68 mm step of the web at z = 3 (70 deg from vertical) along 12 mm, too narrow for a
    # support column beside the web under the XY gap: the external perimeter over it
    "B2": (25.0, {"Overhang perimeter": 24.5, "Solid infill": 0.5}),
    # small holes in the head's base closing in over the layer below: no room for support in them
    "moai": (15.0, {"Overhang perimeter": 9.0, "Bridge infill": 2.0, "Solid infill": 2.0,
                    "Support material": 2.5}),
}


@pytest.fixture(scope="module")
def job():
    return load_job(JOB)


@pytest.mark.parametrize("name", sorted(RESIDUE))
def test_a_demo_part_rests_on_its_support(job, name):
    spec = next(p for p in job.parts if Path(p.mesh).stem == name)
    machine = job.load_machine()
    mesh = trimesh.load(spec.mesh)
    mesh.apply_scale(spec.scale)
    part = slice_mesh(place_centred(mesh, machine), job.slicing, machine, name=name)
    parsed = parse_gcode(write_plate(Plate([part]), machine))
    assert parsed.support_filament_mm() > 20              # it has support, and rests on it
    r = check_overhangs(parsed, filament_mm=machine.extrusion.filament_diameter_mm,
                        nozzle_mm=machine.extrusion.nozzle_diameter_mm)
    total, per = RESIDUE[name]
    assert r.unsupported_mm <= total, r.by_feature
    for feat, mm in r.by_feature.items():
        assert mm <= per.get(feat, 0.0), (feat, r.by_feature)
    assert r.excused_bridge_mm > 50                         # the bridges it does span

"""Import of real PrusaSlicer G-code into the toolpath model, and exact write-back."""

from pathlib import Path

import numpy as np
import pytest

from hybridfab.additive.gcode_import import import_gcode
from hybridfab.gcode.moves import Kind
from hybridfab.gcode.parser import parse_file, parse_gcode
from hybridfab.gcode.writer import write_plate
from hybridfab.machine import load_machine

DATA = Path(__file__).parent / "data" / "gcode"
FILES = ["prusa_two_objects.gcode", "prusa_two_objects_sequential.gcode",
         "prusa_two_objects_unlabelled.gcode", "prusa_pawn_estimate.gcode"]


def _motion(parsed):
    m = parsed.moves
    s = m.kind != Kind.OTHER
    return m.kind[s], m.end[s], m.de[s]


def _totals(plate):
    return {(p.name, lab): v for p in plate.parts for lab, v in p.extruded_by_label().items()}


@pytest.mark.parametrize("name", FILES)
def test_real_prusaslicer_files_parse_without_warnings(name):
    p = parse_file(DATA / name)
    assert p.warnings == [] and p.producer == "prusaslicer"
    assert p.estimated_time_s and p.estimated_time_s > 60
    used = float(p.config.get("filament used [mm]", "nan")) if "filament used [mm]" in p.config else None
    # PrusaSlicer's own total (in the comment before the footer) equals our sum of E
    line = next(s for s in p.lines if s.startswith("; filament used [mm]"))
    assert p.total_extruded_mm == pytest.approx(float(line.split("=")[1]), abs=0.01)
    assert used is None or used > 0


@pytest.mark.parametrize("name", FILES[:3])
def test_two_object_plate_splits_into_two_parts_of_15_layers(name):
    plate = import_gcode(DATA / name)
    assert len(plate.parts) == 2
    for part in plate.parts:
        zs = [lay.z_mm for lay in part.layers]
        assert len(zs) == 15 and zs == sorted(zs)
        assert zs[0] == pytest.approx(0.2) and zs[-1] == pytest.approx(3.0)
    # the box (10 x 10 mm) and the cylinder (8 mm) do not overlap, and each has its own size
    fa, fb = (p.footprint() for p in plate.parts)
    assert not fa.intersects(fb)
    sizes = sorted(round(max(f.bounds[2] - f.bounds[0], f.bounds[3] - f.bounds[1])) for f in (fa, fb))
    assert sizes[1] >= 9.5 and sizes[0] <= 8.6 + 1


def test_layer_by_layer_order_and_sequential_order_are_kept():
    lbl = import_gcode(DATA / "prusa_two_objects.gcode")
    assert lbl.sequence[:4] == [(0, 0), (1, 0), (0, 1), (1, 1)]
    seq = import_gcode(DATA / "prusa_two_objects_sequential.gcode")
    assert [k for k, _ in seq.sequence] == [0] * 15 + [1] * 15


@pytest.mark.parametrize("name", FILES)
def test_round_trip_same_moves_and_totals(name):
    machine = load_machine("desktop")
    orig = parse_file(DATA / name)
    plate = import_gcode(orig)
    back = parse_gcode(write_plate(plate, machine))
    assert back.warnings == []
    ka, pa, ea = _motion(orig)
    kb, pb, eb = _motion(back)
    assert len(ka) == len(kb)
    assert (ka == kb).all()
    assert np.abs(pa - pb).max() < 1e-6
    assert np.abs(ea - eb).max() < 2e-5
    again = import_gcode(back)
    t0, t1 = _totals(plate), _totals(again)
    assert t0.keys() == t1.keys()
    for k in t0:
        assert t1[k] == pytest.approx(t0[k], rel=1e-3)


def test_reordering_blocks_keeps_per_part_extrusion():
    machine = load_machine("desktop")
    plate = import_gcode(DATA / "prusa_two_objects.gcode")
    one_by_one = parse_gcode(write_plate(plate, machine, sequence=plate.one_by_one()))
    totals = {}
    for (name, _), v in one_by_one.extruded_by(feature=False).items():
        totals[name.split(" id:")[0]] = v
    for part in plate.parts:
        assert totals[part.name] == pytest.approx(part.extruded_mm, rel=1e-6)

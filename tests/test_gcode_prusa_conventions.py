"""Our G-code follows PrusaSlicer's G-code viewer conventions: only role names PrusaSlicer knows
after ``;TYPE:`` (it writes bottom layers as "Solid infill"), and ``;LAYER_CHANGE`` / ``;Z:``
written before the move to the new layer's Z. Checked on our files and, when prusa-slicer is
installed, on a reference file it writes (which our parser and importer must still read)."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
import trimesh

from hybridfab.cli import main
from hybridfab.gcode.parser import parse_file
from hybridfab.toolpath.features import _TO_PRUSA, Feature, feature_from_label

#: PrusaSlicer 2.5's extrusion role names (ExtrusionEntity::role_to_string)
PRUSA_ROLES = {"Perimeter", "External perimeter", "Overhang perimeter", "Internal infill", "Solid infill",
               "Top solid infill", "Ironing", "Bridge infill", "Gap fill", "Skirt/Brim", "Support material",
               "Support material interface", "Wipe tower", "Custom", "Mixed"}


def layer_marks_precede_z_moves(parsed) -> list[int]:
    """Markers after which the layer's Z was already reached: the last motion before marker k
    must still be at layer k-1's Z (the move to the new Z follows the marker)."""
    m = parsed.moves
    mot = np.flatnonzero(m.is_motion & (m.line > 0))
    bad = []
    for k in range(1, len(parsed.layers)):
        before = mot[m.line[mot] < parsed.layers[k].line]
        prev_z = parsed.layers[k - 1].z_mm
        if len(before) and abs(parsed.layers[k].z_mm - prev_z) > 1e-6 and \
                abs(m.end[before[-1], 2] - prev_z) > 1e-3:
            bad.append(parsed.layers[k].line)
    return bad


def test_every_extrusion_role_we_write_is_a_prusaslicer_role():
    written = {lab for f, lab in _TO_PRUSA.items() if f not in (Feature.TRAVEL, Feature.OTHER)}
    assert written <= PRUSA_ROLES, written - PRUSA_ROLES
    assert feature_from_label("Bottom solid infill") is Feature.BOTTOM     # still read


def _box(path: Path, size) -> Path:
    b = trimesh.creation.box(size)
    b.apply_translation([0, 0, size[2] / 2])
    b.export(path)
    return path


def test_sliced_file_uses_prusaslicer_roles_and_marks(tmp_path):
    out = tmp_path / "box.gcode"
    assert main(["slice", str(_box(tmp_path / "box.stl", [12, 12, 2])), "--out", str(out), "--quiet"]) == 0
    p = parse_file(out)
    assert set(p.feature_labels) <= PRUSA_ROLES and "Solid infill" in p.feature_labels
    assert layer_marks_precede_z_moves(p) == []


def test_planned_plate_writes_the_layer_change_before_the_z_move(tmp_path):
    for name in ("a", "b"):
        _box(tmp_path / f"{name}.stl", [10, 10, 1.4])
    (tmp_path / "job.toml").write_text(
        'machine = "desktop"\n[[parts]]\nmesh = "a.stl"\norient = "keep"\n[[parts]]\nmesh = "b.stl"\n'
        'orient = "keep"\n[layout]\nstrategy = "layer"\n[plan]\ntsp_solver = ""\n')
    assert main(["plan", str(tmp_path / "job.toml"), "--out", str(tmp_path / "o"), "--quiet"]) == 0
    p = parse_file(tmp_path / "o" / "plate.gcode")
    assert len(p.layers) >= 7 and set(p.feature_labels) <= PRUSA_ROLES
    assert layer_marks_precede_z_moves(p) == []


@pytest.mark.skipif(shutil.which("prusa-slicer") is None, reason="prusa-slicer is not installed")
def test_a_prusaslicer_reference_file_has_the_same_conventions_and_still_imports(tmp_path):
    from hybridfab.additive.gcode_import import import_gcode

    stl = _box(tmp_path / "ref.stl", [15, 15, 1.6])
    ref = tmp_path / "ref.gcode"
    r = subprocess.run(["prusa-slicer", "--export-gcode", str(stl), "--output", str(ref), "--layer-height", "0.2"],
                       capture_output=True, text=True, timeout=120)
    if r.returncode != 0 or not ref.is_file():
        pytest.skip(f"prusa-slicer could not slice here: {r.stderr.strip()[-200:]}")
    p = parse_file(ref)
    assert p.producer == "prusaslicer" and len(p.layers) >= 7
    assert set(p.feature_labels) <= PRUSA_ROLES
    assert layer_marks_precede_z_moves(p) == []
    plate = import_gcode(ref)
    assert len(plate.parts) == 1 and plate.parts[0].extruded_mm > 0

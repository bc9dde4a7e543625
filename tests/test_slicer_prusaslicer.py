"""The optional PrusaSlicer backend (skips when the binary is absent)."""

import pytest
import trimesh

from hybridfab.additive import prusaslicer
from hybridfab.config.slicing import SliceSettings
from hybridfab.machine import load_machine


@pytest.mark.backend
def test_prusaslicer_keeps_our_placement_and_imports_by_part(tmp_path):
    if not prusaslicer.available():
        pytest.skip("prusa-slicer is not installed")
    paths = []
    for k, x in enumerate((60, 160)):
        m = trimesh.creation.box((10, 10, 1))
        m.apply_translation((x, 100, 0.5))
        paths.append(tmp_path / f"b{k}.stl")
        m.export(paths[-1])
    plate = prusaslicer.slice_with_prusaslicer(paths, SliceSettings(), load_machine("desktop"))
    assert len(plate.parts) == 2
    centres = sorted(round(p.footprint().centroid.x) for p in plate.parts)
    assert centres == [60, 160]
    assert all(len(p.layers) == 5 for p in plate.parts)

"""bench_slicer's measures: support filament read by feature label, the targets' PASS/FAIL."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

from hybridfab.gcode.parser import parse_gcode

BENCH = Path(__file__).resolve().parents[1] / "bench" / "bench_slicer.py"


@pytest.fixture(scope="module")
def bench():
    spec = importlib.util.spec_from_file_location("bench_slicer_under_test", BENCH)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_support_filament_is_read_by_feature_label(bench):
    text = "\n".join(["G90", "M83", "G1 Z0.2", ";TYPE:External perimeter", "G1 X10 Y0 E1.0",
                      ";TYPE:Support material", "G1 X10 Y10 E0.5", ";TYPE:Support material interface",
                      "G1 X0 Y10 E0.25", ";TYPE:Solid infill", "G1 X0 Y0 E2.0"])
    assert parse_gcode(text).support_filament_mm() == pytest.approx(0.75)
    assert parse_gcode("G90\nM83\nG1 Z0.2\nG1 X10 E1\n").support_filament_mm() == 0.0


def _row(**kw):
    row = dict(ours_unsupported_mm=100.0, ps_unsupported_mm=100.0, ours_support_mm=100.0, ps_support_mm=100.0,
               ours_filament_mm=1000.0, ps_filament_mm=1000.0, ours_time_s=1.0, ps_time_s=1.0)
    row.update(kw)
    return row


@pytest.mark.parametrize("change, failing", [
    ({}, None),
    ({"ours_unsupported_mm": 109.0}, None),
    ({"ours_unsupported_mm": 111.0}, "unsupported_ok"),
    ({"ours_support_mm": 151.0}, "support_ok"),
    ({"ours_filament_mm": 1101.0}, "filament_ok"),
    ({"ours_filament_mm": 899.0}, "filament_ok"),
    ({"ours_time_s": 3.1}, "time_ok"),
])
def test_targets_pass_and_fail(bench, change, failing):
    row = _row(**change)
    bench._judge(row)
    flags = {k: row[k] for k in ("unsupported_ok", "support_ok", "filament_ok", "time_ok")}
    assert row["verdict"] == ("PASS" if failing is None else "FAIL")
    assert [k for k, v in flags.items() if not v] == ([] if failing is None else [failing])


def test_the_default_comparison_gives_ours_prusaslicers_support_defaults(bench):
    from hybridfab.additive import prusaslicer
    from hybridfab.config.slicing import SliceSettings

    base = SliceSettings(extrusion_width_mm=0.4, layer_height_mm=0.2)
    ps = bench.ps_default_support(base)
    # XY 50 % of the external perimeter (our extrusion width), 3 interface layers, 2.5 mm between lines
    assert (ps.support_xy_gap_mm, ps.support_z_gap_mm, ps.support_interface_layers) == (0.2, 0.2, 3)
    assert ps.support_spacing_mm - ps.spacing_mm == pytest.approx(2.5, abs=1e-4)
    # the same names PrusaSlicer is given in --ps-same-support: the translation round-trips
    opts = prusaslicer.support_options(ps)
    assert opts[opts.index("--support-material-spacing") + 1] == "2.5"
    assert opts[opts.index("--support-material-xy-spacing") + 1] == "0.2"
    assert opts[opts.index("--support-material-interface-layers") + 1] == "3"
    # our [slicing] defaults stay as they are
    d = SliceSettings()
    assert (d.support_xy_gap_mm, d.support_spacing_mm, d.support_interface_layers) == (0.6, 2.0, 2)

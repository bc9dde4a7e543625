"""``[slicing] engine``: parsing, errors, the missing executable, and plan end to end with
PrusaSlicer (skips with a reason when prusa-slicer is not installed)."""

from __future__ import annotations

import json

import pytest
import trimesh

from hybridfab.additive import prusaslicer
from hybridfab.cli import main
from hybridfab.config.job import load_job
from hybridfab.config.slicing import SliceSettings, apply_overrides
from hybridfab.errors import UserError
from hybridfab.machine import load_machine

JOB = """machine = "desktop"
[[parts]]
mesh = "tee.stl"
orient = "keep"
[layout]
time_limit_s = 1
margin_mm = 8
[slicing]
{slicing}
[plan]
band_divisors = [1]
tsp_solver = ""
"""


def _job(tmp_path, slicing='engine = "prusaslicer"'):
    post = trimesh.creation.box((3, 3, 1.6)).apply_translation((0, 0, 0.8))
    slab = trimesh.creation.box((9, 3, 0.6)).apply_translation((0, 0, 1.9))   # 3 mm ledges each side
    trimesh.util.concatenate([post, slab]).export(tmp_path / "tee.stl")
    (tmp_path / "job.toml").write_text(JOB.format(slicing=slicing))
    return tmp_path / "job.toml"


def test_engine_defaults_to_builtin_and_parses():
    assert SliceSettings().engine == "builtin"
    s = SliceSettings.from_dict({"engine": "prusaslicer"})
    assert s.engine == "prusaslicer" and s.prusaslicer_config is None
    assert apply_overrides(SliceSettings(), ["engine=prusaslicer"]).engine == "prusaslicer"


@pytest.mark.parametrize("value, needle", [("prusa-slicer", "did you mean 'prusaslicer'?"),
                                           ("builtn", "did you mean 'builtin'?"),
                                           ("cura", "must be one of 'builtin', 'prusaslicer'")])
def test_unknown_engine_is_one_line_with_a_suggestion(value, needle):
    with pytest.raises(UserError) as exc:
        SliceSettings.from_dict({"engine": value})
    msg = str(exc.value)
    assert needle in msg and "[slicing].engine" in msg and "\n" not in msg


def test_profile_needs_the_prusaslicer_engine(tmp_path):
    (tmp_path / "my.ini").write_text("layer_height = 0.2\n")
    with pytest.raises(UserError, match='only read by engine = "prusaslicer"'):
        load_job(_job(tmp_path, 'prusaslicer_config = "my.ini"'))
    job = load_job(_job(tmp_path, 'engine = "prusaslicer"\nprusaslicer_config = "my.ini"'))
    assert job.slicing.prusaslicer_config == str(tmp_path / "my.ini")     # relative to the job file
    with pytest.raises(UserError, match="'nope.ini' not found"):
        load_job(_job(tmp_path, 'engine = "prusaslicer"\nprusaslicer_config = "nope.ini"'))


def test_profile_is_loaded_and_only_machine_options_are_added(tmp_path):
    m = load_machine("desktop")
    ours = prusaslicer.command_line(SliceSettings(), m, supports=True)
    assert "--perimeters" in ours and "--support-material" in ours
    with_profile = prusaslicer.command_line(SliceSettings(engine="prusaslicer", prusaslicer_config="/x/my.ini"), m,
                                            supports=True)
    assert with_profile[:2] == ["--load", "/x/my.ini"]
    assert "--perimeters" not in with_profile and "--bed-shape" in with_profile


def test_our_support_settings_reach_prusaslicer():
    def opt(opts, name):
        return opts[opts.index(name) + 1]

    m = load_machine("desktop")
    s = SliceSettings(support_threshold_deg=30, support_xy_gap_mm=0.8, support_z_gap_mm=0.1,
                      support_interface_layers=4, support_spacing_mm=3.0, support_speed_mm_s=45)
    opts = prusaslicer.command_line(s, m, supports=True)
    assert opt(opts, "--support-material-threshold") == "60"         # from the horizontal
    assert opt(opts, "--support-material-xy-spacing") == "0.8"
    assert opt(opts, "--support-material-contact-distance") == "0.1"
    assert opt(opts, "--support-material-interface-layers") == "4"
    assert float(opt(opts, "--support-material-spacing")) == pytest.approx(3.0 - s.spacing_mm, abs=1e-3)
    assert opt(opts, "--support-material-speed") == "45"
    assert "--support-material-buildplate-only" not in opts
    plate_only = prusaslicer.command_line(SliceSettings(support="buildplate"), m, supports=True)
    assert "--support-material-buildplate-only" in plate_only
    assert not any(o.startswith("--support") for o in prusaslicer.command_line(SliceSettings(support="none"), m,
                                                                                 supports=True))


def test_missing_executable_says_how_to_install(tmp_path, monkeypatch, capsys):
    job = _job(tmp_path)
    monkeypatch.setenv("PATH", str(tmp_path))             # no prusa-slicer here
    assert not prusaslicer.available()
    assert main(["plan", str(job), "--out", str(tmp_path / "o"), "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "apt install prusa-slicer" in err[0] and 'engine = "builtin"' in err[0]
    assert "Traceback" not in err[0]


@pytest.mark.backend
def test_plan_with_prusaslicer_end_to_end(tmp_path):
    if not prusaslicer.available():
        pytest.skip("prusa-slicer is not installed (apt install prusa-slicer)")
    job = _job(tmp_path)
    assert main(["plan", str(job), "--out", str(tmp_path / "o"), "--quiet"]) == 0
    gcode = (tmp_path / "o" / "plate.gcode").read_text()
    assert ";TYPE:Support material" in gcode                       # PrusaSlicer's supports came through
    data = json.loads((tmp_path / "o" / "plan.json").read_text())
    v = data["verdict"]
    assert v["ok"], v["violations"][:3]
    assert data["parts"][0]["extruded_mm"] > 0 and data["parts"][0]["height_mm"] == pytest.approx(2.2, abs=0.01)
    # the ledges rest on the supports: little of the plate is unsupported
    assert v["overhangs"]["fraction"] < 0.1, v["overhangs"]
    assert "overhangs:" in (tmp_path / "o" / "report.html").read_text()


def test_slice_command_does_not_ignore_the_engine(tmp_path, capsys):
    _job(tmp_path)
    rc = main(["slice", str(tmp_path / "tee.stl"), "--out", str(tmp_path / "t.gcode"), "--set", "engine=prusaslicer"])
    assert rc == 2
    err = capsys.readouterr().err
    assert "built-in slicer" in err and "hybridfab plan" in err
    assert not (tmp_path / "t.gcode").exists()

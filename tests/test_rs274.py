"""The carve programs are accepted by LinuxCNC's own interpreter (``rs274 -g``, the standalone
RS274/NGC interpreter that prints the canonical machining calls): image and text carvings, G93
and G94 feeds, tilted and near-horizontal tool axes with B/C words. rs274 reports an error on
stderr (the message, then the offending line) and exits nonzero; a good program ends with
PROGRAM_END. The same programs stay readable by our own verify and estimate."""

from __future__ import annotations

import math
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from hybridfab.cli import main
from hybridfab.gcode.five_axis import GcodeSettings, write_gcode
from hybridfab.kinematics import ik
from hybridfab.machine import load_machine

RS274 = shutil.which("rs274") or ("/usr/bin/rs274" if Path("/usr/bin/rs274").exists() else None)
needs_rs274 = pytest.mark.skipif(RS274 is None, reason="LinuxCNC's rs274 interpreter is not installed")
EXAMPLE = Path(__file__).resolve().parent.parent / "examples" / "carve" / "carve.toml"


def rs274(path: Path) -> tuple[int, str, str]:
    r = subprocess.run([RS274, "-g", str(path)], capture_output=True, text=True, timeout=60, stdin=subprocess.DEVNULL)
    return r.returncode, r.stdout, r.stderr


def accepted(path: Path) -> None:
    code, out, err = rs274(path)
    # rs274 prints "executing" on stderr for every run; anything else there is an error message
    errors = [ln for ln in err.splitlines() if ln.strip() and ln.strip() != "executing"]
    assert code == 0 and not errors, f"rs274 rejected {path.name}: {errors[:3]}"
    assert "PROGRAM_END()" in out
    assert out.count("STRAIGHT_FEED(") > 0


def _side_program(feed_mode: str) -> str:
    """A groove on the +X face of a cube with the tool horizontal (B 90), a tilted approach
    turning C on the way, in the machine frame."""
    off = load_machine("hybrid-gantry").subtractive.tool_offset_mm
    tips = np.array([(430, 395, 40), (415, 395, 10), (409.7, 395, 10)]
                    + [(409.7, y, 10) for y in np.arange(396, 405.5, 1.0)] + [(415, 405, 10), (430, 405, 40)], float)
    axes = np.tile([1.0, 0, 0], (len(tips), 1))
    axes[0] = axes[-1] = (math.sin(0.6), 0.3, math.cos(0.6))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    kinds = ["clear", "approach", "plunge"] + ["carve"] * 10 + ["retract", "clear"]
    return write_gcode(ik(tips, axes, off), tips, kinds, GcodeSettings(feed_mode=feed_mode),
                       ["side groove (test), depth 0.3 mm"])


@pytest.fixture(scope="module")
def programs(tmp_path_factory) -> dict[str, Path]:
    from hybridfab.config.carve import load_job
    from hybridfab.subtractive.carve import run_job

    d = tmp_path_factory.mktemp("rs274")
    out = {}
    for name, over in {"image-g93": {"width_mm": 12, "spacing_mm": 1.0, "time_limit_s": 2},
                       "text-g94": {"image": "", "text": "SN (042)", "height_mm": 5, "spacing_mm": 1.0,
                                    "time_limit_s": 2, "feed_mode": "units_per_minute"},
                       "text-g93": {"image": "", "text": "B7", "height_mm": 4, "spacing_mm": 1.0,
                                    "time_limit_s": 2, "at": [425, 400, 16.2]}}.items():
        out[name] = d / f"{name}.ngc"
        out[name].write_text(run_job(load_job(EXAMPLE, over)).gcode)
    for mode, tag in (("inverse_time", "g93"), ("units_per_minute", "g94")):
        out[f"side-{tag}"] = d / f"side-{tag}.ngc"
        out[f"side-{tag}"].write_text(_side_program(mode))
    return out


@needs_rs274
@pytest.mark.parametrize("name", ["image-g93", "text-g94", "text-g93", "side-g93", "side-g94"])
def test_rs274_accepts_the_carve_programs(programs, name):
    text = programs[name].read_text()
    assert "G93" in text if "g93" in name else "G94" in text
    assert " B" in text and " C" in text
    accepted(programs[name])


@needs_rs274
def test_rs274_reports_what_it_rejects(tmp_path):
    """The acceptance test can fail: rs274 rejects a G93 feed without F, a nested comment and
    a missing program end, each with a nonzero exit and a message."""
    good = _side_program("inverse_time")
    lines = good.split("\n")
    i = next(k for k, ln in enumerate(lines) if ln.startswith("G1 "))
    cases = {"no-f": lines[:i] + [lines[i].split(" F")[0]] + lines[i + 1:],
             "nested": ["(a (b) c)"] + lines,
             "no-end": [ln for ln in lines if ln != "M2"]}
    for name, lines in cases.items():
        p = tmp_path / f"{name}.ngc"
        p.write_text("\n".join(lines))
        code, _, err = rs274(p)
        assert code != 0 and err.replace("executing", "").strip(), name


def test_the_writer_keeps_comments_flat():
    text = write_gcode(np.zeros((1, 5)), np.zeros((1, 3)), ["clear"], GcodeSettings(), ["logo (v2) on part"])
    assert text.splitlines()[0] == "(logo [v2] on part)"


@pytest.mark.parametrize("name", ["text-g93", "text-g94", "side-g93"])
def test_verify_and_estimate_read_the_same_programs(programs, name, capsys):
    p = str(programs[name])
    assert main(["verify", p, "--machine", "hybrid-gantry"]) == 0, capsys.readouterr().out
    assert main(["estimate", p, "--machine", "hybrid-gantry"]) == 0
    out = capsys.readouterr().out
    assert "error" not in out.lower()

"""Text carvings: single-stroke letters are open grooves (no outline), the cap height is the one
asked, placeholders expand (per placed copy), and a carve job with text writes a program."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from hybridfab.cli import main
from hybridfab.config import from_dict
from hybridfab.config.carve import CarveJob, load_job
from hybridfab.errors import UserError
from hybridfab.subtractive.image import polyline_length
from hybridfab.subtractive.text import expand_text, text_paths

EXAMPLE = Path(__file__).parent.parent / "examples" / "carve"


def _height(paths) -> float:
    pts = np.vstack(paths.polylines)
    return float(pts[:, 1].max() - pts[:, 1].min())


@pytest.mark.parametrize("font", ["single", "outline"])
@pytest.mark.parametrize("height", [2.0, 5.0, 12.5])
def test_capitals_are_as_tall_as_asked(font, height):
    assert _height(text_paths("HELL", height, font=font)) == pytest.approx(height, abs=1e-9)


def test_single_stroke_letters_are_open_strokes_not_outlines():
    one = text_paths("I", 5.0)
    assert len(one.polylines) == 1 and one.closed == [False]
    stroke = one.polylines[0]
    assert np.ptp(stroke[:, 0]) == pytest.approx(0.0, abs=1e-9)        # a line, no width: no outline
    assert polyline_length(stroke) == pytest.approx(5.0)
    outline = text_paths("I", 5.0, font="outline")
    assert all(outline.closed) and all(np.allclose(p[0], p[-1]) for p in outline.polylines)
    assert np.ptp(np.vstack(outline.polylines)[:, 0]) > 0.3              # the bar's outline has width
    # H: two uprights and a bar, three grooves; its outline is one closed contour twice as long
    h = text_paths("H", 5.0)
    assert len(h.polylines) == 3 and not any(h.closed)
    assert all(not np.allclose(p[0], p[-1]) for p in h.polylines)
    assert h.length_mm < 0.7 * text_paths("H", 5.0, font="outline").length_mm


def test_characters_the_single_stroke_font_lacks_are_an_error_not_dropped():
    with pytest.raises(UserError, match="has no 'é'.*outline"):
        text_paths("SN é", 5.0)
    assert text_paths("SN é", 5.0, font="outline").polylines


def test_placeholders_expand():
    assert expand_text("SN {copy:03d}", copy=7) == "SN 007"
    assert expand_text("{part}-{copy}", copy=2, part="dome") == "dome-2"
    assert expand_text("{date}", date="2026-12-18") == "2026-12-18"
    assert len(expand_text("{date}")) == 10
    with pytest.raises(UserError, match=r"unknown placeholder \{cpy\}; did you mean \{copy\}"):
        expand_text("SN {cpy}")
    with pytest.raises(UserError, match="text 'SN {copy'"):
        expand_text("SN {copy")


def test_job_keys_are_checked():
    with pytest.raises(UserError, match="did you mean 'text'"):
        from_dict(CarveJob, {"mesh": "m.stl", "txt": "SN"}, "carve job")
    with pytest.raises(UserError, match="either image or text"):
        CarveJob(mesh="m.stl", image="logo.png", text="SN")
    with pytest.raises(UserError, match="nothing to carve"):
        CarveJob(mesh="m.stl")
    with pytest.raises(UserError, match="font"):
        from_dict(CarveJob, {"mesh": "m.stl", "text": "SN", "font": "bold"}, "carve job")
    with pytest.raises(UserError, match="height_mm must be a positive number"):
        CarveJob(mesh="m.stl", text="SN", height_mm=0)


def test_a_carve_job_with_text_writes_a_program_per_copy(tmp_path):
    from hybridfab.subtractive.carve import run_job

    # two placed copies of the example dome, far apart; each gets its own serial number
    far = np.eye(4)
    far[:3, 3] = (300, 0, 0)
    parts = [{"name": "dome", "copy": k, "mesh": str(EXAMPLE / "dome.stl"), "transform": t.tolist()}
             for k, t in ((1, np.eye(4)), (2, far))]
    (tmp_path / "layout.json").write_text(json.dumps({"parts": parts}))
    job_file = tmp_path / "serial.toml"
    job_file.write_text('text = "SN {copy:03d}"\nheight_mm = 4\nspacing_mm = 1.0\ntime_limit_s = 2\n'
                        '[part]\nlayout = "layout.json"\nname = "dome"\ncopy = 2\n')
    out = run_job(load_job(job_file))
    assert out.summary["text"] == "SN 002" and out.summary["logo"]["mode"] == "text-single"
    assert out.summary["logo"]["size_mm"][1] == pytest.approx(4.0)
    assert "(hybridfab carve: text 'SN 002' on dome.stl" in out.gcode
    assert sum(1 for ln in out.gcode.splitlines() if ln.startswith("G1 ")) > 20
    assert out.summary["head_check"]["contacts"] == 0 and out.summary["head_check"]["parts"] == ["dome#1", "dome#2"]


def test_cli_text_replaces_the_job_files_image(tmp_path, capsys):
    assert main(["carve", str(EXAMPLE / "carve.toml"), "--text", "HF {part}", "--height-mm", "5",
                 "--spacing-mm", "1", "--out", str(tmp_path / "o"), "--no-report"]) == 0
    s = json.loads((tmp_path / "o" / "carve.json").read_text())
    assert s["text"] == "HF dome" and s["job"]["image"] == ""
    assert (tmp_path / "o" / "carve.gcode").read_text().count("G1 ") > 10

"""Room for the subtractive head in the layout: ``[[layout.head_room]]`` reserves it around a
part carved in place, so that the example plate's dome-top carve passes the head check (the
spindle entered the neighbouring cylinder without it), and bad entries are one-line errors."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from hybridfab.cli import main

EXAMPLES = Path(__file__).resolve().parent.parent / "examples" / "carve"


def _plate(tmp_path: Path, room: str) -> Path:
    for f in ("dome.stl", "cylinder.stl"):
        shutil.copy(EXAMPLES / f, tmp_path / f)
    text = (EXAMPLES / "plate.toml").read_text()
    text = text.split("[[layout.head_room]]")[0] + room
    (tmp_path / "plate.toml").write_text(text)
    return tmp_path / "plate.toml"


def test_the_example_plate_reserves_room_and_the_dome_top_carve_passes(tmp_path, capsys):
    assert "[[layout.head_room]]" in (EXAMPLES / "plate.toml").read_text()
    job = _plate(tmp_path, (EXAMPLES / "plate.toml").read_text().split("# The dome's top will be")[1]
                 .split("\n", 2)[2])
    assert main(["layout", str(job), "--out", str(tmp_path / "lay")]) == 0
    parts = {p["name"]: p for p in json.loads((tmp_path / "lay" / "layout.json").read_text())["parts"]}
    room, cyl = parts["dome"]["head_room"], parts["cylinder"]["min_rect"]
    assert "head_room" not in parts["cylinder"]
    assert (cyl["xmax"] <= room["xmin"] or cyl["xmin"] >= room["xmax"] or cyl["ymax"] <= room["ymin"]
            or cyl["ymin"] >= room["ymax"]), "the cylinder stands in the dome's head room"
    # the region covers more than the dome's own collision rectangle (the spindle's reach)
    dome = parts["dome"]["min_rect"]
    assert room["xmax"] - room["xmin"] > dome["xmax"] - dome["xmin"] + 100
    capsys.readouterr()
    assert main(["carve", "--layout", str(tmp_path / "lay" / "layout.json"), "--part", "dome",
                 "--image", str(EXAMPLES / "logo.svg"), "--width-mm", "40", "--spacing-mm", "1.0",
                 "--time-limit", "3", "--no-report", "--out", str(tmp_path / "carve")]) == 0
    hc = json.loads((tmp_path / "carve" / "carve.json").read_text())["head_check"]
    assert hc["contacts"] == 0 and sorted(hc["parts"]) == ["cylinder#1", "dome#1"]


@pytest.mark.parametrize("room, message", [
    ('[[layout.head_room]]\npart = "cone"\n', "layout.head_room[0].part 'cone' is not a part of the job; "
                                              "parts: cylinder, dome"),
    ('[[layout.head_room]]\npart = "dome"\nat = "bottom"\n', 'at must be "top" or a point'),
    ('[[layout.head_room]]\npart = "dome"\nradius = 3\n', "did you mean 'radius_mm'"),
    ('[[layout.head_room]]\npart = "dome"\nat = [0, 0, 500]\nradius_mm = 5\n', "no surface of part 'dome'"),
])
def test_bad_head_room_entries_are_one_line_errors(tmp_path, capsys, room, message):
    job = _plate(tmp_path, room)
    assert main(["layout", str(job), "--out", str(tmp_path / "lay")]) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err and len(err.strip().splitlines()) == 1


def test_head_room_poses_find_a_long_face_passing_under_at(tmp_path):
    """A cylinder lying along X, 80 mm long, with few long side faces: a point on its side at
    mid-length is 40 mm from every face corner but on the faces. The poses are the reachable
    surface within the radius of that point (not the faces' whole length), with outward axes."""
    import numpy as np
    import trimesh

    from hybridfab.additive.layout import head_room_poses, prepare_part
    from hybridfab.config.job import HeadRoomSpec, load_job
    from hybridfab.driver import Driver
    from hybridfab.machine import load_machine

    cyl = trimesh.creation.cylinder(radius=30, height=80, sections=24)
    cyl.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [0, 1, 0]))
    cyl.apply_translation((400, 600, 30))
    cyl.export(tmp_path / "cyl.stl")
    (tmp_path / "job.toml").write_text('machine = "hybrid-gantry"\n[[parts]]\nmesh = "cyl.stl"\norient = "keep"\n')
    job = load_job(tmp_path / "job.toml")
    m = load_machine("hybrid-gantry")
    prep = prepare_part(job.parts[0], job, m, Driver.for_job(job))
    at = np.array([400.0, 600 - 30 * np.cos(np.radians(25)), 30 + 30 * np.sin(np.radians(25))])
    cp = head_room_poses(HeadRoomSpec(part="cyl", at=tuple(at), radius_mm=15.0), prep, m)
    assert len(cp.tips) >= 50
    assert np.linalg.norm(cp.tips - at, axis=1).max() <= 15.0 + 1e-6        # the patch, not the whole faces
    radial = cp.tips[:, 1:] - [600, 30]
    assert np.all(np.einsum("ij,ij->i", cp.axes[:, 1:], radial) > 0)          # outward
    assert np.abs(np.linalg.norm(radial, axis=1) - 30).max() < 1.0            # on the side


def test_the_one_by_one_plate_is_not_laid_out_for_a_carved_part(tmp_path):
    """Two 130 mm towers (above the hybrid gantry's 120 mm beam: printed one by one) with a side
    carving on one: the one-by-one pack stage does not reserve head room, so the sequential
    strategy is left out with its one-line reason and the other strategies are laid out."""
    import numpy as np

    from hybridfab.additive.layout import CarvePoses, plan_layouts
    from hybridfab.config.job import load_job

    src = Path(__file__).resolve().parents[1] / "examples" / "layout" / "two_towers.toml"
    text = (src.read_text().replace('mesh = "', f'mesh = "{src.parent}/')
            .replace('machine = "desktop"', 'machine = "hybrid-gantry"').replace("copies = 2", "copies = 2\nscale = 1.3"))
    (tmp_path / "job.toml").write_text(text)
    job = load_job(tmp_path / "job.toml")
    side = CarvePoses(np.array([[17.0, 0.0, 50.0]]), np.array([[1.0, 0.0, 0.0]]), 0.3)   # the +X face, mid-height
    lays, unpacked = plan_layouts(job, head_room={0: side})
    assert "sequential" not in [lay.strategy.name for lay in lays] and lays
    assert unpacked["sequential"].startswith("sequential: the one-by-one pack stage does not reserve room")
    assert "\n" not in unpacked["sequential"]
    plain, none = plan_layouts(job)                     # without the carving it is laid out one by one
    assert "sequential" in [lay.strategy.name for lay in plain] and "sequential" not in none

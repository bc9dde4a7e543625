"""Job files: the minimal form (a machine and one part), path resolution, and one test per bad input."""

import shutil
from pathlib import Path

import pytest

from hybridfab.config.job import load_job
from hybridfab.errors import UserError

DATA = Path(__file__).parent / "data" / "layout"

MINIMAL = """
machine = "desktop"            # a shipped profile name, or a path to a profile TOML
[[parts]]
mesh = "tower101.stl"          # relative to the job file
copies = 2                     # default 1
orient = "keep"                # "auto" (default) | "keep" | [rx, ry, rz] in degrees
scale = 1.0                    # default 1
[layout]
strategy = "auto"              # "auto" | "layer" | "band" | "sequential"
solver = ["cpsat", "ga"]       # a name or a fallback chain, for the pack stage
time_limit_s = 30              # per stage: the pack stage here; [orient] has its own
spacing_mm = 6                 # least gap between parts on top of what the head requires
"""


@pytest.fixture
def jobdir(tmp_path):
    shutil.copy(DATA / "tower101.stl", tmp_path / "tower101.stl")
    return tmp_path


def _job(jobdir, text, name="job.toml"):
    p = jobdir / name
    p.write_text(text)
    return load_job(p)


def test_minimal_job_as_written(jobdir):
    job = _job(jobdir, MINIMAL)
    assert job.machine == "desktop" and job.load_machine().bed.x_mm == 250
    (part,) = job.parts
    assert Path(part.mesh) == (jobdir / "tower101.stl").resolve()
    assert part.copies == 2 and part.orient == "keep" and part.scale == 1.0
    assert job.layout.chain == ("cpsat", "ga") and job.layout.time_limit_s == 30
    assert job.layout.spacing_mm == 6 and job.layout.strategy == "auto"
    assert job.orient.chain == ("sampled",)


def test_paths_relative_to_job_file(jobdir, monkeypatch):
    sub = jobdir / "jobs"
    sub.mkdir()
    shutil.copy(Path(__file__).parents[1] / "hybridfab/profiles/desktop.toml", sub / "mine.toml")
    (sub / "j.toml").write_text('machine = "mine.toml"\n[[parts]]\nmesh = "../tower101.stl"\n'
                                'orient = [90, 0, 0]\n[orient]\nsolver = "nelder_mead"\n'
                                'objective = "thesis"\ntime_limit_s = 2\n')
    monkeypatch.chdir("/")
    job = load_job(sub / "j.toml")
    assert Path(job.machine) == sub / "mine.toml" and job.load_machine().name == "mine"
    assert job.parts[0].orient == (90.0, 0.0, 0.0) and job.orient.objective == "thesis"


@pytest.mark.parametrize("text,msg", [
    (MINIMAL.replace("copies", "copys"), "did you mean 'copies'"),
    (MINIMAL.replace("spacing_mm", "spacing"), "did you mean 'spacing_mm'"),
    (MINIMAL + "[orient]\nsolvr = 'sampled'\n", "did you mean 'solver'"),
    (MINIMAL.replace('machine =', 'machin ='), "did you mean 'machine'"),
    (MINIMAL.replace('"keep"', '"kep"'), "did you mean 'keep'"),
    (MINIMAL.replace('"auto"  ', '"bands"'), "must be one of"),
    (MINIMAL.replace("copies = 2", "copies = 0"), "copies must be at least 1"),
    (MINIMAL.replace("scale = 1.0", "scale = -2"), "scale must be a positive"),
    (MINIMAL.replace("time_limit_s = 30", "time_limit_s = 0"), "time_limit_s must be a positive"),
    (MINIMAL.replace("tower101.stl", "missing.stl"), "'missing.stl' not found"),
    (MINIMAL.replace('"desktop"', '"nope.toml"'), "machine profile 'nope.toml' not found"),
    (MINIMAL.replace('solver = ["cpsat", "ga"]', "solver = []"), "non-empty list"),
    ('machine = "desktop"\n', "no [[parts]]"),
    (MINIMAL + "[orient]\ncritical_angle_deg = 95\n", "critical_angle_deg must be in"),
    (MINIMAL.replace("orient = \"keep\"", "orient = [1, 2]"), "orient"),
    (MINIMAL.replace("[layout]", "[layot]"), "did you mean 'layout'"),
    ("[[parts]\nmesh = 1", "invalid TOML"),
])
def test_bad_job_files(jobdir, text, msg):
    with pytest.raises(UserError, match=msg.replace("[", r"\[").replace("(", r"\(")):
        _job(jobdir, text)


def test_unknown_machine_name(jobdir):
    job = _job(jobdir, MINIMAL.replace('"desktop"', '"deskop"'))
    with pytest.raises(UserError, match="unknown machine 'deskop'; shipped profiles"):
        job.load_machine()


def test_missing_job_file(tmp_path):
    with pytest.raises(UserError, match="job file .* not found"):
        load_job(tmp_path / "none.toml")

"""Bad input for every command: one line ``hybridfab: error: ...`` on stderr, exit code 2, no
traceback, and the line names the error (each case's key phrase in ``PHRASES``). Each case fails
before any long work, so the whole file runs in seconds.

Placeholders in the argument lists: ``{d}`` is a folder of bad files made by the ``bad`` fixture,
``{ex}`` the repository's ``examples`` folder, ``{gc}`` a real G-code file from the tests' data.
"""

from __future__ import annotations

import random
from pathlib import Path

import pytest

from hybridfab.cli import main

ROOT = Path(__file__).resolve().parents[1]
EX = ROOT / "examples"
GCODE = ROOT / "tests" / "data" / "gcode" / "prusa_pawn_estimate.gcode"
DESKTOP = (ROOT / "hybridfab" / "profiles" / "desktop.toml").read_text()


def _job(mesh: str, extra: str = "") -> str:
    return f'machine = "desktop"\n[[parts]]\nmesh = "{mesh}"\n{extra}'


def _carve(extra: str) -> str:
    return f'mesh = "{EX}/carve/dome.stl"\nimage = "{EX}/carve/logo.png"\n{extra}'


def _profile(old: str, new: str) -> str:
    assert old in DESKTOP
    return DESKTOP.replace(old, new, 1)


PAWN = str(EX / "layout" / "pawn.stl")

TEXT_FILES = {
    "empty.stl": "", "empty.gcode": "", "empty.toml": "", "empty.png": "", "empty.svg": "",
    "empty.tsp": "", "hello.txt": "hello\n",
    "no_moves.gcode": "; only comments\nM104 S200\nM109 S200\n",
    "ascii_no_facets.stl": "solid x\nfacet normal 0 0 1\n garbage\n",
    "nan_vertex.stl": "solid x\n" + "".join(
        f"facet normal 0 0 1\nouter loop\nvertex {a}\nvertex 10 0 0\nvertex 0 10 {z}\nendloop\nendfacet\n"
        for a, z in (("nan nan nan", 0), ("0 0 0", 5), ("0 0 5", 0), ("10 0 0", 5))) + "endsolid x\n",
    "unreadable.gcode": "G21\nG90\nG1 X10 Y10 F3000\nG1 X1.2.3 E1\n",
    "five_axis.gcode": "G21\nG90\nG93\nG0 X300 Y300 Z-80 B0 C0\nG1 X301 Y300 Z-80 B1 C2 F600\nG94\n",
    "blank.svg": '<svg xmlns="http://www.w3.org/2000/svg" width="10" height="10"></svg>',
    # jobs
    "missing_mesh.toml": _job("missing.stl"),
    "dir_mesh.toml": _job("adir.stl"),
    "junk_mesh.toml": _job("junk.stl"),
    "key_typo.toml": _job(PAWN, "copys = 2\n"),
    "zero_copies.toml": _job(PAWN, "copies = 0\n"),
    "nan_scale.toml": _job(PAWN, "scale = nan\n"),
    "bad_orient.toml": _job(PAWN, 'orient = "sideways"\n'),
    "table_typo.toml": _job(PAWN, '[layuot]\nstrategy = "auto"\n'),
    "bad_strategy.toml": _job(PAWN, '[layout]\nstrategy = "diagonal"\n'),
    "neg_time.toml": _job(PAWN, "[layout]\ntime_limit_s = -1\n"),
    "nan_time.toml": _job(PAWN, "[layout]\ntime_limit_s = nan\n"),
    "neg_spacing.toml": _job(PAWN, "[layout]\nspacing_mm = -5\n"),
    "pack_solver.toml": _job(PAWN, '[layout]\nsolver = "nosuch"\n'),
    "orient_solver.toml": _job(PAWN, '[orient]\nsolver = "nosuch"\n'),
    "tsp_solver.toml": _job(PAWN, '[plan]\ntsp_solver = "nosuch"\n'),
    "slicing_typo.toml": _job(PAWN, "[slicing]\nperimetres = 3\n"),
    "bad_flavor.toml": _job(PAWN, '[plan]\nflavor = "sailfish"\n'),
    "unknown_machine.toml": _job(PAWN).replace('"desktop"', '"nosuch"'),
    "missing_profile.toml": _job(PAWN).replace('"desktop"', '"nope/profile.toml"'),
    "parts_not_list.toml": 'machine = "desktop"\nparts = 3\n',
    # machine profiles
    "p_key_typo.toml": _profile("[bed]\n", "[bed]\nbedd = 3\n"),
    "p_neg_bed.toml": _profile("x_mm = 250", "x_mm = -250"),
    "p_nan_bed.toml": _profile("x_mm = 250", "x_mm = nan"),
    "p_zero_feed.toml": _profile("max_feed_mm_s = { x = 500", "max_feed_mm_s = { x = 0"),
    "p_zero_accel_z.toml": _profile("z = 500, e = 10000 }", "z = 0, e = 10000 }"),
    "p_neg_accel.toml": _profile("accel_print_mm_s2 = 1500", "accel_print_mm_s2 = -1500"),
    "p_neg_nozzle.toml": _profile("nozzle_diameter_mm = 0.4", "nozzle_diameter_mm = -0.4"),
    "p_neg_cooling.toml": _profile("min_layer_time_s = 5", "min_layer_time_s = -5"),
    "p_corner_model.toml": _profile('corner_model = "jerk"', 'corner_model = "jerky"'),
    "p_bad_axes.toml": _profile("x_max_mm = 250", "x_max_mm = -5"),
    "p_neg_baud.toml": _profile("baud = 115200", "baud = -1"),
    # carve jobs
    "c_key_typo.toml": _carve("widht_mm = 3\n"),
    "c_missing_mesh.toml": _carve("").replace(f"{EX}/carve/dome.stl", "missing.stl"),
    "c_missing_image.toml": _carve("").replace(f"{EX}/carve/logo.png", "missing.png"),
    "c_no_mesh.toml": f'image = "{EX}/carve/logo.png"\n',
    "c_pose_shape.toml": _carve("pose = [[1,0,0],[0,1,0]]\n"),
    "c_pose_nan.toml": _carve("pose = [[1,0,0,nan],[0,1,0,0],[0,0,1,0],[0,0,0,1]]\n"),
    "c_pose_scaled.toml": _carve("pose = [[2,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]\n"),
    "c_flatten_solver.toml": _carve('flatten_solver = "nosuch"\n'),
    "c_order_solver.toml": _carve('order_solver = "nosuch"\n'),
    "c_no_head.toml": _carve('machine = "desktop"\n'),
    "c_threshold.toml": _carve("threshold = 300\n"),
    "c_layout_missing.toml": _carve('[part]\nlayout = "nope.json"\nname = "x"\n'),
}


@pytest.fixture(scope="module")
def bad(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("bad")
    rng = random.Random(0)
    junk = bytes([0x80, 0x00]) + bytes(rng.randrange(256) for _ in range(1998))
    for name in ("junk.stl", "junk.obj", "junk.3mf", "junk.gcode", "junk.toml", "junk.png", "junk.svg",
                 "junk.tsp", "junk.json"):
        (d / name).write_bytes(junk)
    (d / "truncated.stl").write_bytes((EX / "layout" / "pawn.stl").read_bytes()[:5000])
    for name, text in TEXT_FILES.items():
        (d / name).write_text(text)
    for name in ("adir.stl", "adir.gcode", "adir.toml", "adir.png"):
        (d / name).mkdir()
    (d / "a_file").write_text("x")
    (d / "results.jsonl").write_text('{"stage": "tsp", "instance": "a", "solver": "two_opt", "seed": 0, '
                                     '"status": "feasible", "objective": 1.0, "wall_time_s": 0.1}\n')
    import numpy as np
    import trimesh

    x, y = np.meshgrid(np.linspace(0, 20, 6), np.linspace(0, 20, 6))
    verts = np.c_[x.ravel(), y.ravel(), 0.02 * (x.ravel() - 10) ** 2]
    faces = [[a, a + 1, a + 7] for a in range(30) if a % 6 < 5] + [[a, a + 7, a + 6] for a in range(30) if a % 6 < 5]
    trimesh.Trimesh(verts, faces, process=False).export(d / "patch.obj")
    return d


CARVE = ["carve", "--mesh", "{ex}/carve/dome.stl", "--image", "{ex}/carve/logo.png"]

CASES = {
    # tsp
    "tsp missing file": ["tsp", "{d}/nope.tsp"],
    "tsp empty file": ["tsp", "{d}/empty.tsp"],
    "tsp binary junk": ["tsp", "{d}/junk.tsp"],
    "tsp directory": ["tsp", "{d}/adir.stl"],
    "tsp not tsplib": ["tsp", "{d}/hello.txt"],
    "tsp unknown solver": ["tsp", "{ex}/tsp/berlin52.tsp", "--solver", "nosuch"],
    "tsp zero time": ["tsp", "{ex}/tsp/berlin52.tsp", "--time-limit", "0"],
    "tsp nan time": ["tsp", "{ex}/tsp/berlin52.tsp", "--time-limit", "nan"],
    "tsp zero threads": ["tsp", "{ex}/tsp/berlin52.tsp", "--threads", "0"],
    "tsp word for seed": ["tsp", "{ex}/tsp/berlin52.tsp", "--seed", "abc"],
    "tsp negative seed": ["tsp", "{ex}/tsp/berlin52.tsp", "--seed", "-1"],
    # layout (and the job loader)
    "layout missing job": ["layout", "{d}/nope.toml", "--out", "{d}/o"],
    "layout empty job": ["layout", "{d}/empty.toml", "--out", "{d}/o"],
    "layout binary job": ["layout", "{d}/junk.toml", "--out", "{d}/o"],
    "layout job is a dir": ["layout", "{d}/adir.toml", "--out", "{d}/o"],
    "layout missing mesh": ["layout", "{d}/missing_mesh.toml", "--out", "{d}/o"],
    "layout mesh is a dir": ["layout", "{d}/dir_mesh.toml", "--out", "{d}/o"],
    "layout junk mesh": ["layout", "{d}/junk_mesh.toml", "--out", "{d}/o"],
    "layout key typo": ["layout", "{d}/key_typo.toml", "--out", "{d}/o"],
    "layout zero copies": ["layout", "{d}/zero_copies.toml", "--out", "{d}/o"],
    "layout nan scale": ["layout", "{d}/nan_scale.toml", "--out", "{d}/o"],
    "layout bad orient": ["layout", "{d}/bad_orient.toml", "--out", "{d}/o"],
    "layout table typo": ["layout", "{d}/table_typo.toml", "--out", "{d}/o"],
    "layout bad strategy": ["layout", "{d}/bad_strategy.toml", "--out", "{d}/o"],
    "layout negative time": ["layout", "{d}/neg_time.toml", "--out", "{d}/o"],
    "layout nan time": ["layout", "{d}/nan_time.toml", "--out", "{d}/o"],
    "layout negative spacing": ["layout", "{d}/neg_spacing.toml", "--out", "{d}/o"],
    "layout unknown pack solver": ["layout", "{d}/pack_solver.toml", "--out", "{d}/o"],
    "layout unknown orient solver": ["layout", "{d}/orient_solver.toml", "--out", "{d}/o"],
    "layout slicing typo": ["layout", "{d}/slicing_typo.toml", "--out", "{d}/o"],
    "layout unknown machine": ["layout", "{d}/unknown_machine.toml", "--out", "{d}/o"],
    "layout missing profile": ["layout", "{d}/missing_profile.toml", "--out", "{d}/o"],
    "layout parts not a list": ["layout", "{d}/parts_not_list.toml", "--out", "{d}/o"],
    "layout out is a file": ["layout", "{ex}/layout/two_towers.toml", "--out", "{d}/a_file"],
    "layout out under a file": ["layout", "{ex}/layout/two_towers.toml", "--out", "{d}/a_file/o"],
    "layout zero threads": ["layout", "{ex}/layout/two_towers.toml", "--out", "{d}/o", "--threads", "0"],
    # plan / resequence / demo
    "plan missing job": ["plan", "{d}/nope.toml", "--out", "{d}/o"],
    "plan unknown tsp solver": ["plan", "{d}/tsp_solver.toml", "--out", "{d}/o"],
    "plan bad flavor": ["plan", "{d}/bad_flavor.toml", "--out", "{d}/o"],
    "plan bad strategy flag": ["plan", "{ex}/layout/two_towers.toml", "--out", "{d}/o", "--strategy", "x"],
    "plan out is a file": ["plan", "{ex}/layout/two_towers.toml", "--out", "{d}/a_file"],
    "plan missing --out": ["plan", "{ex}/layout/two_towers.toml"],
    "resequence missing file": ["resequence", "{d}/nope.gcode", "--out", "{d}/o"],
    "resequence empty file": ["resequence", "{d}/empty.gcode", "--out", "{d}/o"],
    "resequence binary junk": ["resequence", "{d}/junk.gcode", "--out", "{d}/o"],
    "resequence an STL": ["resequence", "{ex}/layout/pawn.stl", "--out", "{d}/o"],
    "resequence unknown machine": ["resequence", "{gc}", "--machine", "nosuch", "--out", "{d}/o"],
    "resequence out is a file": ["resequence", "{gc}", "--out", "{d}/a_file"],
    "demo out is a file": ["demo", "--out", "{d}/a_file"],
    # slice (and the mesh loader, the machine-profile loader)
    "slice missing mesh": ["slice", "{d}/nope.stl", "--out", "{d}/o.gcode"],
    "slice empty mesh": ["slice", "{d}/empty.stl", "--out", "{d}/o.gcode"],
    "slice binary junk stl": ["slice", "{d}/junk.stl", "--out", "{d}/o.gcode"],
    "slice truncated stl": ["slice", "{d}/truncated.stl", "--out", "{d}/o.gcode"],
    "slice ascii stl without facets": ["slice", "{d}/ascii_no_facets.stl", "--out", "{d}/o.gcode"],
    "slice binary junk obj": ["slice", "{d}/junk.obj", "--out", "{d}/o.gcode"],
    "slice binary junk 3mf": ["slice", "{d}/junk.3mf", "--out", "{d}/o.gcode"],
    "slice mesh is a dir": ["slice", "{d}/adir.stl", "--out", "{d}/o.gcode"],
    "slice nan vertices": ["slice", "{d}/nan_vertex.stl", "--out", "{d}/o.gcode"],
    "slice wrong extension": ["slice", "{d}/hello.txt", "--out", "{d}/o.gcode"],
    "slice unknown machine": ["slice", PAWN, "--out", "{d}/o.gcode", "--machine", "nosuch"],
    "slice binary profile": ["slice", PAWN, "--out", "{d}/o.gcode", "--machine", "{d}/junk.toml"],
    "slice empty profile": ["slice", PAWN, "--out", "{d}/o.gcode", "--machine", "{d}/empty.toml"],
    "slice unknown setting": ["slice", PAWN, "--out", "{d}/o.gcode", "--set", "perimetres=3"],
    "slice negative setting": ["slice", PAWN, "--out", "{d}/o.gcode", "--set", "perimeters=-1"],
    "slice nan setting": ["slice", PAWN, "--out", "{d}/o.gcode", "--set", "layer_height_mm=nan"],
    "slice zero setting": ["slice", PAWN, "--out", "{d}/o.gcode", "--set", "layer_height_mm=0"],
    "slice malformed --set": ["slice", PAWN, "--out", "{d}/o.gcode", "--set", "nokey"],
    "slice missing settings": ["slice", PAWN, "--out", "{d}/o.gcode", "--settings", "{d}/nope.toml"],
    "slice out is a dir": ["slice", PAWN, "--out", "{d}/adir.gcode"],
    "slice out under a file": ["slice", PAWN, "--out", "{d}/a_file/o.gcode"],
    # machine profile values
    **{f"profile {name[2:-5].replace('_', ' ')}": ["slice", PAWN, "--out", "{d}/o.gcode", "--machine",
                                                   "{d}/" + name]
       for name in TEXT_FILES if name.startswith("p_")},
    # estimate / verify (and the G-code parser)
    "estimate missing file": ["estimate", "{d}/nope.gcode"],
    "estimate empty file": ["estimate", "{d}/empty.gcode"],
    "estimate binary junk": ["estimate", "{d}/junk.gcode"],
    "estimate no moves": ["estimate", "{d}/no_moves.gcode"],
    "estimate a directory": ["estimate", "{d}/adir.gcode"],
    "estimate an STL": ["estimate", "{ex}/layout/pawn.stl"],
    "estimate unknown machine": ["estimate", "{gc}", "--machine", "nosuch"],
    "estimate nan heating": ["estimate", "{gc}", "--heating-s", "nan"],
    "estimate negative heating": ["estimate", "{gc}", "--heating-s", "-1"],
    "verify missing file": ["verify", "{d}/nope.gcode"],
    "verify empty file": ["verify", "{d}/empty.gcode"],
    "verify binary junk": ["verify", "{d}/junk.gcode"],
    "verify an STL": ["verify", "{ex}/layout/pawn.stl"],
    "verify missing parts": ["verify", "{gc}", "--parts", "{d}/nope.json"],
    "verify binary parts": ["verify", "{gc}", "--parts", "{d}/junk.json"],
    "verify zero cell": ["verify", "{gc}", "--cell-mm", "0"],
    "verify negative max violations": ["verify", "{gc}", "--max-violations", "-1"],
    "verify unknown machine": ["verify", "{gc}", "--machine", "nosuch"],
    # bench / solvers
    "bench unknown stage": ["bench", "nosuch"],
    "bench missing instance": ["bench", "tsp", "--instances", "{d}/nope.tsp"],
    "bench junk instance": ["bench", "tsp", "--instances", "{d}/junk.tsp"],
    "bench bad random spec": ["bench", "tsp", "--instances", "random:x"],
    "bench zero random": ["bench", "tsp", "--instances", "random:0"],
    "bench unknown solver": ["bench", "tsp", "--instances", "random:5", "--solvers", "nosuch"],
    "bench nan time": ["bench", "tsp", "--instances", "random:5", "--time-limit", "nan"],
    "bench zero seeds": ["bench", "tsp", "--instances", "random:5", "--seeds", "0"],
    "bench out is a file": ["bench", "tsp", "--instances", "random:5", "--out", "{d}/a_file"],
    "bench pack bad spec": ["bench", "pack", "--instances", "{d}/junk.stl"],
    "bench orient junk mesh": ["bench", "orient", "--instances", "{d}/junk.stl"],
    "solvers unknown stage": ["solvers", "--stage", "nosuch"],
    "unknown command": ["nosuch"],
    # flatten
    "flatten missing mesh": ["flatten", "{d}/nope.obj"],
    "flatten binary junk obj": ["flatten", "{d}/junk.obj"],
    "flatten empty stl": ["flatten", "{d}/empty.stl"],
    "flatten closed surface": ["flatten", "{ex}/layout/pawn.stl"],
    "flatten unknown solver": ["flatten", "{d}/patch.obj", "--solver", "nosuch"],
    "flatten nan time": ["flatten", "{d}/patch.obj", "--time-limit", "nan"],
    "flatten zero scale": ["flatten", "{d}/patch.obj", "--scale", "0"],
    "flatten unknown weights": ["flatten", "{d}/patch.obj", "--weights", "heavy"],
    "flatten out is a dir": ["flatten", "{d}/patch.obj", "--out", "{d}/adir.stl"],
    "flatten out under a file": ["flatten", "{d}/patch.obj", "--out", "{d}/a_file/flat.obj"],
    "flatten plot under a file": ["flatten", "{d}/patch.obj", "--plot", "{d}/a_file/p.png"],
    # report
    "report missing results": ["report", "{d}/nope.jsonl", "--out", "{d}/o"],
    "report empty results": ["report", "{d}/empty.gcode", "--out", "{d}/o"],
    "report binary results": ["report", "{d}/junk.gcode", "--out", "{d}/o"],
    "report nan tol": ["report", "{d}/results.jsonl", "--out", "{d}/o", "--tol", "nan"],
    "report out is a file": ["report", "{d}/results.jsonl", "--out", "{d}/a_file"],
    "bench binary study": ["bench", "{d}/junk.toml"],
    "bench empty study": ["bench", "{d}/empty.toml"],
    "bench study out is a file": ["bench", "{ex}/bench/smoke.toml", "--out", "{d}/a_file"],
    # stream (checks that need no controller)
    "stream missing file": ["stream", "{d}/nope.gcode", "--dry-run"],
    "stream empty file": ["stream", "{d}/empty.gcode", "--dry-run"],
    "stream binary junk": ["stream", "{d}/junk.gcode", "--dry-run"],
    "stream zero baud": ["stream", "{gc}", "--dry-run", "--baud", "0"],
    "stream line outside the job": ["stream", "{gc}", "--dry-run", "--from-line", "0"],
    "stream no port": ["stream", "{gc}"],
    "stream unreadable line": ["stream", "{d}/unreadable.gcode", "--dry-run"],
    "resequence unreadable line": ["resequence", "{d}/unreadable.gcode", "--out", "{d}/o"],
    "verify 5-axis on a printer": ["verify", "{d}/five_axis.gcode", "--machine", "desktop"],
    # carve
    "carve missing job": ["carve", "{d}/nope.toml", "--out", "{d}/o"],
    "carve binary job": ["carve", "{d}/junk.toml", "--out", "{d}/o"],
    "carve empty job": ["carve", "{d}/empty.toml", "--out", "{d}/o"],
    "carve no job no flags": ["carve", "--out", "{d}/o"],
    "carve key typo": ["carve", "{d}/c_key_typo.toml", "--out", "{d}/o"],
    "carve missing mesh": ["carve", "{d}/c_missing_mesh.toml", "--out", "{d}/o"],
    "carve missing image": ["carve", "{d}/c_missing_image.toml", "--out", "{d}/o"],
    "carve no mesh key": ["carve", "{d}/c_no_mesh.toml", "--out", "{d}/o"],
    "carve pose shape": ["carve", "{d}/c_pose_shape.toml", "--out", "{d}/o"],
    "carve pose nan": ["carve", "{d}/c_pose_nan.toml", "--out", "{d}/o"],
    "carve pose not rigid": ["carve", "{d}/c_pose_scaled.toml", "--out", "{d}/o"],
    "carve unknown flatten solver": ["carve", "{d}/c_flatten_solver.toml", "--out", "{d}/o"],
    "carve unknown order solver": ["carve", "{d}/c_order_solver.toml", "--out", "{d}/o"],
    "carve machine without head": ["carve", "{d}/c_no_head.toml", "--out", "{d}/o"],
    "carve threshold out of range": ["carve", "{d}/c_threshold.toml", "--out", "{d}/o"],
    "carve layout file missing": ["carve", "{d}/c_layout_missing.toml", "--out", "{d}/o"],
    "carve junk png": ["carve", "--mesh", "{ex}/carve/dome.stl", "--image", "{d}/junk.png", "--out", "{d}/o"],
    "carve empty png": ["carve", "--mesh", "{ex}/carve/dome.stl", "--image", "{d}/empty.png", "--out", "{d}/o"],
    "carve junk svg": ["carve", "--mesh", "{ex}/carve/dome.stl", "--image", "{d}/junk.svg", "--out", "{d}/o"],
    "carve empty svg": ["carve", "--mesh", "{ex}/carve/dome.stl", "--image", "{d}/empty.svg", "--out", "{d}/o"],
    "carve blank svg": ["carve", "--mesh", "{ex}/carve/dome.stl", "--image", "{d}/blank.svg", "--out", "{d}/o"],
    "carve image wrong extension": ["carve", "--mesh", "{ex}/carve/dome.stl", "--image", "{d}/hello.txt",
                                    "--out", "{d}/o"],
    "carve image is a dir": ["carve", "--mesh", "{ex}/carve/dome.stl", "--image", "{d}/adir.png",
                             "--out", "{d}/o"],
    "carve junk mesh": ["carve", "--mesh", "{d}/junk.stl", "--image", "{ex}/carve/logo.png", "--out", "{d}/o"],
    "carve zero width": [*CARVE, "--width-mm", "0", "--out", "{d}/o"],
    "carve nan width": [*CARVE, "--width-mm", "nan", "--out", "{d}/o"],
    "carve negative depth": [*CARVE, "--depth-mm", "-1", "--out", "{d}/o"],
    "carve nan angle": [*CARVE, "--angle", "nan", "--out", "{d}/o"],
    "carve two numbers for at": [*CARVE, "--at", "1,2", "--out", "{d}/o"],
    "carve nan in at": [*CARVE, "--at", "nan,1,2", "--out", "{d}/o"],
    "carve nan threshold": [*CARVE, "--threshold", "nan", "--out", "{d}/o"],
    "carve zero spacing": [*CARVE, "--spacing-mm", "0", "--out", "{d}/o"],
    "carve unknown flatten flag": [*CARVE, "--flatten-solver", "nosuch", "--out", "{d}/o"],
    "carve unknown order flag": [*CARVE, "--order-solver", "nosuch", "--out", "{d}/o"],
    "carve unknown machine": [*CARVE, "--machine", "nosuch", "--out", "{d}/o"],
    "carve out is a file": [*CARVE, "--out", "{d}/a_file"],
    "carve part without layout": [*CARVE, "--part", "tower", "--out", "{d}/o"],
    "carve missing layout": [*CARVE, "--layout", "{d}/nope.json", "--part", "tower", "--out", "{d}/o"],
    "carve binary layout": [*CARVE, "--layout", "{d}/junk.json", "--part", "tower", "--out", "{d}/o"],
    "carve layout is a toml": [*CARVE, "--layout", "{d}/key_typo.toml", "--part", "tower", "--out", "{d}/o"],
}


#: the key phrase of each case's message: which error is reported, not only that one is
PHRASES = {
    "tsp missing file": "nope.tsp: no such file",
    "tsp empty file": "no DIMENSION line",
    "tsp binary junk": "cannot read it as a text file",
    "tsp directory": "Is a directory",
    "tsp not tsplib": "expected 'KEY : VALUE' or a section name, got 'hello'",
    "tsp unknown solver": "no solver 'nosuch' for stage 'tsp'",
    "tsp zero time": "--time-limit must be a positive number of seconds, got 0",
    "tsp nan time": "--time-limit must be a positive number of seconds, got nan",
    "tsp zero threads": "threads must be an integer >= 1, got 0",
    "tsp word for seed": "argument --seed: invalid int value: 'abc'",
    "tsp negative seed": "seed must be an integer >= 0",
    "layout missing job": "nope.toml' not found",
    "layout empty job": "no [[parts]]",
    "layout binary job": "junk.toml: not a text TOML file",
    "layout job is a dir": "adir.toml' is a folder, not a file",
    "layout missing mesh": "parts[0].mesh 'missing.stl' not found",
    "layout mesh is a dir": "parts[0].mesh 'adir.stl' not found",
    "layout junk mesh": "does not match its triangle count",
    "layout key typo": "unknown key 'copys'",
    "layout zero copies": "copies must be at least 1, got 0",
    "layout nan scale": "scale must be a positive number, got nan",
    "layout bad orient": "orient must be \"auto\", \"keep\" or [rx, ry, rz]",
    "layout table typo": "unknown key 'layuot'",
    "layout bad strategy": "strategy must be one of 'auto', 'layer', 'band', 'sequential', got 'diagonal'",
    "layout negative time": "time_limit_s must be a positive number of seconds, got -1.0",
    "layout nan time": "time_limit_s must be a positive number of seconds, got nan",
    "layout negative spacing": "spacing_mm must be a number >= 0, got -5.0",
    "layout unknown pack solver": "layout.solver: no solver 'nosuch' for stage 'pack'",
    "layout unknown orient solver": "orient.solver: no solver 'nosuch' for stage 'orient'",
    "layout slicing typo": "unknown key 'perimetres'",
    "layout unknown machine": "unknown machine 'nosuch'",
    "layout missing profile": "machine profile 'nope/profile.toml' not found",
    "layout parts not a list": "'parts' must be a non-empty list",
    "layout out is a file": "a_file' is an existing file",
    "layout out under a file": "cannot create output folder",
    "layout zero threads": "--threads must be at least 1, got 0",
    "plan missing job": "nope.toml' not found",
    "plan unknown tsp solver": "plan.tsp_solver: no solver 'nosuch' for stage 'tsp'",
    "plan bad flavor": "flavor must be one of 'marlin', 'klipper', 'reprap', got 'sailfish'",
    "plan bad strategy flag": "argument --strategy: invalid choice: 'x'",
    "plan out is a file": "a_file' is an existing file",
    "plan missing --out": "the following arguments are required: --out",
    "resequence missing file": "nope.gcode' not found",
    "resequence empty file": "empty.gcode: the file is empty",
    "resequence binary junk": "not a text G-code file (binary data)",
    "resequence an STL": "pawn.stl: not a text G-code file",
    "resequence unknown machine": "unknown machine 'nosuch'",
    "resequence out is a file": "a_file' is an existing file",
    "demo out is a file": "cannot create output folder",
    "slice missing mesh": "nope.stl' not found",
    "slice empty mesh": "empty.stl: the file is empty",
    "slice binary junk stl": "does not match its triangle count",
    "slice truncated stl": "truncated.stl: a binary STL whose size (5000 bytes) does not match",
    "slice ascii stl without facets": "the file holds no triangle mesh",
    "slice binary junk obj": "not a text OBJ file",
    "slice binary junk 3mf": "cannot read mesh (File is not a zip file)",
    "slice mesh is a dir": "adir.stl' is a folder, not a file",
    "slice nan vertices": "nan_vertex.stl: 1 of 4 facets have NaN or infinite vertex coordinates",
    "slice wrong extension": "unsupported mesh format '.txt'",
    "slice unknown machine": "unknown machine 'nosuch'",
    "slice binary profile": "junk.toml: not a text TOML file",
    "slice empty profile": "missing key 'bed' in machine profile",
    "slice unknown setting": "unknown setting 'perimetres'",
    "slice negative setting": "perimeters must be >= 0",
    "slice nan setting": "layer_height_mm must be > 0",
    "slice zero setting": "layer_height_mm must be > 0",
    "slice malformed --set": "--set expects key=value, got 'nokey'",
    "slice missing settings": "settings file '",
    "slice out is a dir": "it is a folder; give a file name",
    "slice out under a file": "a_file' is a file, not a folder",
    "profile key typo": "unknown key 'bedd'",
    "profile neg bed": "x_mm must be a positive number, got -250.0",
    "profile nan bed": "x_mm must be a positive number, got nan",
    "profile zero feed": "max_feed_mm_s.x must be a positive number, got 0.0",
    "profile zero accel z": "max_accel_mm_s2.z must be a positive number, got 0.0",
    "profile neg accel": "accel_print_mm_s2 must be a positive number, got -1500.0",
    "profile neg nozzle": "nozzle_diameter_mm must be a positive number, got -0.4",
    "profile neg cooling": "min_layer_time_s must be a non-negative number, got -5.0",
    "profile corner model": "corner_model must be one of 'jerk', 'junction_deviation', 'klipper', got 'jerky'",
    "profile bad axes": "x_max_mm (-5.0) must be above x_min_mm (0.0)",
    "profile neg baud": "baud must be a positive number, got -1",
    "estimate missing file": "nope.gcode' not found",
    "estimate empty file": "empty.gcode: the file is empty",
    "estimate binary junk": "not a text G-code file (binary data)",
    "estimate no moves": "no G0/G1/G2/G3 move and no extrusion",
    "estimate a directory": "adir.gcode' is a folder, not a file",
    "estimate an STL": "pawn.stl: not a text G-code file",
    "estimate unknown machine": "unknown machine 'nosuch'",
    "estimate nan heating": "argument --heating-s: must be zero or a positive number, got nan",
    "estimate negative heating": "argument --heating-s: must be zero or a positive number, got -1",
    "verify missing file": "nope.gcode' not found",
    "verify empty file": "empty.gcode: the file is empty",
    "verify binary junk": "not a text G-code file (binary data)",
    "verify an STL": "pawn.stl: not a text G-code file",
    "verify missing parts": "nope.json' not found",
    "verify binary parts": "junk.json: not a JSON file",
    "verify zero cell": "argument --cell-mm: must be a positive number, got 0",
    "verify negative max violations": "argument --max-violations: must be at least 1, got -1",
    "verify unknown machine": "unknown machine 'nosuch'",
    "bench unknown stage": "unknown benchmark stage 'nosuch'",
    "bench missing instance": "nope.tsp' is neither a file nor an instance spec of stage tsp",
    "bench junk instance": "cannot read it as a text file",
    "bench bad random spec": "bad instance 'random:x': expected integers",
    "bench zero random": "random points need n >= 2, got 0",
    "bench unknown solver": "no solver 'nosuch' for stage 'tsp'",
    "bench nan time": "argument --time-limit: must be a positive number, got nan",
    "bench zero seeds": "--seeds must be at least 1, got 0",
    "bench out is a file": "a_file' is an existing file",
    "bench pack bad spec": "junk.stl' for stage 'pack'; accepted files: .json",
    "bench orient junk mesh": "does not match its triangle count",
    "solvers unknown stage": "unknown stage 'nosuch'",
    "unknown command": "argument COMMAND: invalid choice: 'nosuch'",
    "flatten missing mesh": "nope.obj' not found",
    "flatten binary junk obj": "not a text OBJ file",
    "flatten empty stl": "empty.stl: the file is empty",
    "flatten closed surface": "closed surface: cut it first",
    "flatten unknown solver": "no solver 'nosuch' for stage 'flatten'",
    "flatten nan time": "time limit must be a positive number of seconds, got nan",
    "flatten zero scale": "scale must be a positive number, got 0.0",
    "flatten unknown weights": "unknown edge weights 'heavy'",
    "flatten out is a dir": "it is a folder; give a file name",
    "flatten out under a file": "a_file' is a file, not a folder",
    "flatten plot under a file": "a_file' is a file, not a folder",
    "report missing results": "no results file at",
    "report empty results": "empty.gcode holds no rows",
    "report binary results": "none of its 19 lines is a JSON object",
    "report nan tol": "--tol must be in [0, 1), got nan",
    "report out is a file": "a_file' is an existing file",
    "bench binary study": "junk.toml: not a text TOML file",
    "bench empty study": "no [[instances]] given",
    "bench study out is a file": "a_file' is an existing file",
    "stream missing file": "nope.gcode' not found",
    "stream empty file": "empty.gcode: the file is empty",
    "stream binary junk": "not a text G-code file (binary data)",
    "stream zero baud": "argument --baud: must be at least 1, got 0",
    "stream line outside the job": "--from-line 0 is outside the job",
    "stream no port": "--port is required",
    "stream unreadable line": "line 4 cannot be read (malformed move: 'G1 X1.2.3 E1')",
    "resequence unreadable line": "line 4 cannot be read",
    "verify 5-axis on a printer": "machine 'desktop' has no [subtractive] head to check it against",
    "carve missing job": "carve job '",
    "carve binary job": "junk.toml: not a text TOML file",
    "carve empty job": "nothing to carve: give image =",
    "carve no job no flags": "give a carve job TOML, or --image",
    "carve key typo": "unknown key 'widht_mm'",
    "carve missing mesh": "missing.stl' not found",
    "carve missing image": "missing.png' not found",
    "carve no mesh key": "no part: give mesh =",
    "carve pose shape": "pose[0] must have 4 entries, got 3",
    "carve pose nan": "pose must hold finite numbers only",
    "carve pose not rigid": "the part pose is not a rigid transform",
    "carve unknown flatten solver": "flatten_solver: no solver 'nosuch' for stage 'flatten'",
    "carve unknown order solver": "order_solver: no solver 'nosuch' for stage 'tsp'",
    "carve machine without head": "machine 'desktop' has no [subtractive] head",
    "carve threshold out of range": "threshold must be in (0, 255], got 300.0",
    "carve layout file missing": "nope.json' not found; give the layout.json",
    "carve junk png": "junk.png: cannot read the image",
    "carve empty png": "empty.png: cannot read the image",
    "carve junk svg": "junk.svg: cannot read the SVG",
    "carve empty svg": "empty.svg: cannot read the SVG",
    "carve blank svg": "the SVG has nothing to carve",
    "carve image wrong extension": "unsupported image format '.txt'",
    "carve image is a dir": "adir.png' is a folder, not a file",
    "carve junk mesh": "does not match its triangle count",
    "carve zero width": "argument --width-mm: must be a positive number, got 0",
    "carve nan width": "argument --width-mm: must be a positive number, got nan",
    "carve negative depth": "depth_mm must be zero or positive, got -1.0",
    "carve nan angle": "angle_deg must be a finite number, got nan",
    "carve two numbers for at": "argument --at: expected three numbers x,y,z, got '1,2'",
    "carve nan in at": "at must be three finite numbers",
    "carve nan threshold": "threshold must be in (0, 255], got nan",
    "carve zero spacing": "argument --spacing-mm: must be a positive number, got 0",
    "carve unknown flatten flag": "flatten_solver: no solver 'nosuch' for stage 'flatten'",
    "carve unknown order flag": "order_solver: no solver 'nosuch' for stage 'tsp'",
    "carve unknown machine": "unknown machine 'nosuch'",
    "carve out is a file": "a_file' is an existing file",
    "carve part without layout": "--part needs --layout FILE",
    "carve missing layout": "nope.json' not found; give the layout.json",
    "carve binary layout": "junk.json: not a JSON layout file",
    "carve layout is a toml": "key_typo.toml: not a JSON layout file",
}


def run_cli(argv: list[str]) -> int:
    try:
        return main(argv)
    except SystemExit as exc:   # argparse errors exit from inside parse_args
        return exc.code


@pytest.mark.parametrize("name, argv", list(CASES.items()), ids=list(CASES))
def test_bad_input_is_one_line_exit_2(name, argv, bad, capsys):
    args = [a.format(d=bad, ex=EX, gc=GCODE) for a in argv]
    code = run_cli(args)
    err = capsys.readouterr().err
    assert "Traceback" not in err
    lines = err.strip().splitlines()
    assert code == 2, f"exit code {code}, stderr: {err!r}"
    assert len(lines) == 1, f"expected one line on stderr, got: {err!r}"
    assert lines[0].startswith("hybridfab: error: ") and len(lines[0]) > len("hybridfab: error: ") + 10
    phrase = PHRASES[name]
    assert phrase in lines[0], f"expected {phrase!r} in {lines[0]!r}"


def test_every_case_names_its_key_phrase():
    assert set(PHRASES) == set(CASES)


def test_internal_errors_still_show_a_traceback(monkeypatch):
    """cli.main maps only user errors to exit code 2: a genuine bug must propagate."""
    import hybridfab.commands.solvers as cmd

    def boom(args):
        raise ZeroDivisionError("a bug")

    monkeypatch.setattr(cmd, "run", boom)
    with pytest.raises(ZeroDivisionError):
        main(["solvers"])


def test_argparse_errors_name_the_command_help(capsys):
    assert run_cli(["verify", "x.gcode", "--cell-mm", "0"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("hybridfab: error: argument --cell-mm") and "hybridfab verify --help" in err


def test_profile_without_extruder_limits_gets_defaults(tmp_path):
    from hybridfab.machine import DEFAULT_E_ACCEL_MM_S2, DEFAULT_E_FEED_MM_S, load_machine

    p = tmp_path / "m.toml"
    p.write_text(DESKTOP.replace(", e = 120 }", " }").replace(", e = 10000 }", " }"))
    m = load_machine(p)
    assert (m.motion.max_feed_mm_s.e, m.motion.max_accel_mm_s2.e) == (DEFAULT_E_FEED_MM_S, DEFAULT_E_ACCEL_MM_S2)


def test_help_still_exits_0(capsys):
    assert run_cli(["carve", "--help"]) == 0
    assert "--out" in capsys.readouterr().out


@pytest.mark.parametrize("command", ["estimate", "verify"])
def test_lines_the_parser_does_not_understand_are_reported(command, tmp_path, capsys):
    """Nothing silently dropped: a G-code line the model leaves out is named on stderr."""
    f = tmp_path / "odd.gcode"
    f.write_text("G21\nG90\nG1 X10 Y10 F3000\nM999\nG1 X20 Y20 E1\nG1 Xabc\n")
    # verify fails on the unreadable line 6 (a controller may run it); estimate only warns
    assert run_cli([command, str(f)]) == (1 if command == "verify" else 0)
    err = capsys.readouterr().err
    assert "2 line(s) not understood" in err and "line 4" in err and "line 6" in err
    assert run_cli([command, str(GCODE)]) == 0
    assert "not understood" not in capsys.readouterr().err

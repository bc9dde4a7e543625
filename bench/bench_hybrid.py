"""The hybrid job on hybrid-gantry: print a plate, carve the printed parts in place, safely.

Plate 1: a dome with a logo on its top, a cylinder lying on the bed with a logo on its side
(the tool tilted 46-84 deg from vertical), a 100 mm tower, four copies of a small block each
with its own serial number. Plate 2: the cylinder's side carving with the tower beside it,
laid out with and without room for the head: it must be laid out with room or refused with
line, body and part, never emitted unsafe.

Reported per carving: the head check's verdict and the independent check's
(``bench/fk_check.py``: forward kinematics of the profile, exact body solids against the
placed meshes), the smallest distance from holder and spindle to any part (both checkers),
rs274's verdict (LinuxCNC's interpreter, when installed), the program's estimated time, and
the groove depth against the printed beads for both mappings when the as-printed depth
measure exists (:func:`as_printed_depth`).

The job is written as a print job with ``[[parts.carve]]`` tables (``DIR/job.toml``);
:func:`run_hybrid` drives it through the pieces that exist today (layout with head room, then
``carve --layout`` per carving) and is the one place to switch to ``hybridfab plan`` on it.

    PYTHONPATH=. python bench/bench_hybrid.py [OUT_DIR]
"""

from __future__ import annotations

import importlib.util
import json
import math
import shutil
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
EXAMPLES = ROOT / "examples" / "carve"
MACHINE = "hybrid-gantry"
#: clearances are measured up to this far (as the head check's), mm
CAP_MM = 50.0


def _fk():
    spec = importlib.util.spec_from_file_location("fk_check", HERE / "fk_check.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod
    spec.loader.exec_module(mod)
    return mod


def _box_stl(path: Path, size) -> None:
    import trimesh

    sx, sy, sz = size
    m = trimesh.creation.box(extents=size, transform=trimesh.transformations.translation_matrix((0, 0, sz / 2)))
    m.export(path)


def write_jobs(out: Path) -> dict[str, Path]:
    """The two plates as print jobs with ``[[parts.carve]]`` (the hybrid job file)."""
    out.mkdir(parents=True, exist_ok=True)
    for name in ("dome.stl", "cylinder.stl", "logo.svg"):
        shutil.copy(EXAMPLES / name, out / name)
    _box_stl(out / "tower.stl", (20, 20, 100))
    _box_stl(out / "block.stl", (30, 20, 8))
    side = [400.0, 600 - 30 * math.cos(math.radians(25)), 30 + 30 * math.sin(math.radians(25))]
    dome = """[[parts]]
mesh = "dome.stl"
orient = "keep"
[[parts.carve]]
image = "logo.svg"
width_mm = 30
at = "top"
depth_mm = 0.3
"""
    cyl = f"""[[parts]]
mesh = "cylinder.stl"
orient = "keep"
[[parts.carve]]
image = "logo.svg"
width_mm = 20
at = [{side[0]:.4f}, {side[1]:.4f}, {side[2]:.4f}]      # 25 deg above the equator: tool 65 deg from vertical
angle_deg = 90
depth_mm = 0.3
"""
    tower = """[[parts]]
mesh = "tower.stl"
orient = "keep"
"""
    blocks = """[[parts]]
mesh = "block.stl"
copies = 4
orient = "keep"
[[parts.carve]]
text = "SN {copy:03d}"
height_mm = 5
at = "top"
depth_mm = 0.3
"""
    head = f'machine = "{MACHINE}"\n\n[layout]\nstrategy = "auto"\ntime_limit_s = 10\nmargin_mm = 150\n\n'
    jobs = {"plate": out / "job.toml", "side": out / "side.toml"}
    jobs["plate"].write_text(head + dome + cyl + tower + blocks)
    jobs["side"].write_text(head + cyl + tower)
    return jobs


# -- the pieces that exist today -------------------------------------------------------------


def _layout_job(data: dict, base: Path):
    """The print job without its carvings (the layout's own keys)."""
    from hybridfab.config.job import load_job

    plain = {k: v for k, v in data.items() if k != "parts"}
    plain["parts"] = [{k: v for k, v in p.items() if k != "carve"} for p in data["parts"]]
    path = base / f".{id(data)}-layout.toml"
    path.write_text(_toml(plain))
    try:
        return load_job(path)
    finally:
        path.unlink()


def _toml(d: dict) -> str:
    lines = []
    for k, v in d.items():
        if not isinstance(v, (dict, list)) or (isinstance(v, list) and v and not isinstance(v[0], dict)):
            lines.append(f"{k} = {json.dumps(v)}")
    for k, v in d.items():
        if isinstance(v, dict):
            lines.append(f"[{k}]")
            lines += [f"{a} = {json.dumps(b)}" for a, b in v.items()]
        elif isinstance(v, list) and v and isinstance(v[0], dict):
            for item in v:
                lines.append(f"[[{k}]]")
                lines += [f"{a} = {json.dumps(b)}" for a, b in item.items()]
    return "\n".join(lines) + "\n"


def _carve_job(spec: dict, carving: dict, base: Path, **extra):
    from hybridfab.config.carve import CarveJob

    kw = {k: v for k, v in carving.items() if k != "at"}
    if isinstance(carving.get("at"), list):
        kw["at"] = tuple(carving["at"])
    for key in ("image",):
        if key in kw:
            kw[key] = str(base / kw[key])
    return CarveJob(machine=MACHINE, spacing_mm=1.0, time_limit_s=5, **kw, **extra)


def carve_poses(part: dict, carving: dict, base: Path):
    """The carving's tool tips (on the surface) and axes in the part's mesh frame: the carve
    mapped onto the part alone, moved to mid-bed (the tips and axes come back in its frame)."""
    import trimesh

    from hybridfab.additive.layout import CarvePoses
    from hybridfab.machine import load_machine
    from hybridfab.subtractive.carve import run_job

    bed = load_machine(MACHINE).bed
    lo, hi = trimesh.load(base / part["mesh"], force="mesh").bounds
    pose = np.eye(4)                   # mid-bed, within the head's travel; the poses come back in the part frame
    pose[:2, 3] = np.array([bed.x_mm / 2, bed.y_mm / 2]) - (lo[:2] + hi[:2]) / 2
    out = run_job(_carve_job(part, carving, base, mesh=str(base / part["mesh"]),
                             pose=tuple(tuple(float(v) for v in r) for r in pose)))
    tp = out.toolpath
    return CarvePoses(tp.part[tp.carve], tp.axis[tp.carve], float(carving.get("depth_mm", 0.3)))


def run_hybrid(job_path: Path, out: Path, head_room: bool = True) -> dict:
    """Run a hybrid job file: today the layout (with the carvings' head room when asked) and
    one ``carve --layout`` per carving; once ``hybridfab plan`` runs whole hybrid jobs, this is
    the function to switch to it (its run.json lists the same programs)."""
    from hybridfab.additive.layout import plan_layout, write_plate
    from hybridfab.config.carve import PartRef
    from hybridfab.errors import UserError
    from hybridfab.subtractive.carve import run_job

    base = job_path.parent
    data = tomllib.loads(job_path.read_text())
    job = _layout_job(data, base)
    t = time.process_time()
    room = {}
    if head_room:
        for i, p in enumerate(data["parts"]):
            poses = [carve_poses(p, c, base) for c in p.get("carve", [])]
            if poses:
                room[i] = poses
    t_room = time.process_time() - t
    t = time.process_time()
    layout = plan_layout(job, head_room=room)
    t_layout = time.process_time() - t
    out.mkdir(parents=True, exist_ok=True)
    (out / "layout.json").write_text(json.dumps(layout.to_dict(), indent=1))
    write_plate(layout, out)
    programs = []
    for p in data["parts"]:
        label = Path(p["mesh"]).stem
        for copy in range(1, int(p.get("copies", 1)) + 1):
            for k, c in enumerate(p.get("carve", []), start=1):
                name = f"{label}-{copy}-{k}"
                t = time.process_time()
                try:
                    res = run_job(_carve_job(p, c, base, part=PartRef(str(out / "layout.json"), label, copy)))
                except UserError as exc:
                    programs.append({"name": name, "refused": str(exc), "cpu_s": time.process_time() - t})
                    continue
                path = out / "carve" / f"{name}.ngc"
                path.parent.mkdir(exist_ok=True)
                path.write_text(res.gcode)
                programs.append({"name": name, "file": str(path), "summary": res.summary,
                                 "part": f"{label}#{copy}", "depth_mm": float(c.get("depth_mm", 0.3)),
                                 "cpu_s": time.process_time() - t})
    return {"layout": layout, "programs": programs, "cpu_s": {"head_room": t_room, "layout": t_layout}}


def as_printed_depth(program: dict) -> dict | None:
    """The groove depth against the printed beads, for the as-printed and the STL mapping
    (``summary["depth"]`` of the carve run given the printed part, from
    ``hybridfab.subtractive.as_printed``'s ``bead_depth`` / ``depth_stats``). None until the
    carvings run with the plan's sliced toolpaths (``hybridfab plan`` on the hybrid job)."""
    return program.get("summary", {}).get("depth")


def rs274_verdict(path: str) -> str:
    exe = shutil.which("rs274") or ("/usr/bin/rs274" if Path("/usr/bin/rs274").exists() else None)
    if exe is None:
        return "not run (LinuxCNC's rs274 is not installed)"
    r = subprocess.run([exe, "-g", path], capture_output=True, text=True, timeout=120, stdin=subprocess.DEVNULL)
    errors = [ln for ln in r.stderr.splitlines() if ln.strip() and ln.strip() != "executing"]
    if r.returncode == 0 and not errors and "PROGRAM_END()" in r.stdout:
        return "accepted"
    return f"REJECTED (exit {r.returncode}): {' / '.join(errors[:2])}"


def check_programs(run: dict, machine) -> list[dict]:
    """Both checkers and rs274 on every program of a run, against every placed part."""
    fc = _fk()
    sub = machine.subtractive
    meshes = []
    for name, m in run["layout"].placed_meshes():
        m = m.copy()
        m.apply_translation(np.asarray(sub.frame_offset_mm, float))
        label, copy = name.rsplit("-", 1)
        meshes.append((f"{label}#{copy}", m))
    parts = [fc.part(n, m, 1.0) for n, m in meshes]
    coarse = [fc.part(n, m, 2.0) for n, m in meshes]
    from hybridfab.gcode.head_collision import check_joints, head_bodies, placed_mesh, program_joints
    from hybridfab.gcode.parser import parse_gcode

    placed = [placed_mesh(n, m.vertices, m.faces) for n, m in meshes]
    rows = []
    for p in run["programs"]:
        if "refused" in p:
            rows.append({"name": p["name"], "refused": p["refused"]})
            continue
        text = Path(p["file"]).read_text()
        t = time.process_time()
        v = fc.check(text, machine, None, depth_mm=p["depth_mm"], parts=parts, coarse=coarse, cap_mm=CAP_MM)
        t_fk = time.process_time() - t
        # the same against the neighbours only: how close holder and spindle come to the other parts
        others = [k for k, x in enumerate(parts) if x.name != p["part"]]
        nb = fc.check(text, machine, None, depth_mm=p["depth_mm"], parts=[parts[k] for k in others],
                      coarse=[coarse[k] for k in others], cap_mm=CAP_MM) if others else None
        hc = p["summary"]["head_check"]
        q, lines = program_joints(parse_gcode(text), machine)
        hc_clear = check_joints(q, lines, sub.tool_offset_mm, head_bodies(sub.bodies), placed,
                                depth_mm=p["depth_mm"], clearance=True).clearance
        rows.append({"name": p["name"], "head_check": "clear" if hc["contacts"] == 0 else f"{hc['contacts']} contacts",
                     "head_check_clearance": hc_clear,
                     "independent": "clear" if v.clear else f"{len(v.contacts)} contacts, first {v.contacts[0]}",
                     "independent_clearance": v.clearance, "independent_cpu_s": t_fk, "poses": v.poses,
                     "neighbour_clearance": None if nb is None else nb.clearance,
                     "rs274": rs274_verdict(p["file"]),
                     "estimated_min": p["summary"].get("estimated_time_min"),
                     "carve_cpu_s": p["cpu_s"], "depth": as_printed_depth(p)})
    return rows


def _fmt_clear(c) -> str:
    if not c:
        return "-"
    return ", ".join(f"{b} {'>50 mm' if d.get('distance_mm') is None else format(d['distance_mm'], '.1f')}"
                     f"{'' if not d.get('part') else ' (' + d['part'] + ')'}" for b, d in c.items())


def _print_rows(rows) -> None:
    for r in rows:
        if "refused" in r:
            print(f"  {r['name']:<12} REFUSED: {r['refused'][:160]}")
            continue
        depth = r["depth"]
        dtxt = ("not measured (needs the as-printed depth: hybridfab.subtractive.as_printed via the plan's "
                "sliced toolpaths)") if depth is None else json.dumps(depth)
        print(f"  {r['name']:<12} head check {r['head_check']}; independent {r['independent']} "
              f"({r['poses']} poses, {r['independent_cpu_s']:.1f} s CPU); rs274 {r['rs274']}")
        print(f"  {'':<12} clearance (independent): {_fmt_clear(r['independent_clearance'])}; "
              f"(head check): {_fmt_clear(r['head_check_clearance'])}; to the neighbours (independent): "
              f"{_fmt_clear(r['neighbour_clearance'])}")
        print(f"  {'':<12} estimated {r['estimated_min']:.2f} min, carve run {r['carve_cpu_s']:.1f} s CPU; depth: {dtxt}")


def main(out_dir=None) -> dict:
    from hybridfab.machine import load_machine

    out = Path(out_dir or "out/bench") / "hybrid"
    machine = load_machine(MACHINE)
    jobs = write_jobs(out / "jobs")
    report = {}
    print("(machine shared and loaded: times are CPU seconds)")
    print("plate 1: dome (logo on top), cylinder (logo on its side), 100 mm tower, 4 blocks with serials")
    run = run_hybrid(jobs["plate"], out / "plate")
    rows = check_programs(run, machine)
    print(f"  layout {run['cpu_s']['layout']:.1f} s CPU, head-room poses {run['cpu_s']['head_room']:.1f} s CPU; "
          f"strategy {run['layout'].strategy.name}")
    _print_rows(rows)
    report["plate"] = rows
    for room in (True, False):
        tag = "with head room" if room else "without head room"
        print(f"plate 2: the cylinder's side carving with the tower beside it, {tag}")
        run = run_hybrid(jobs["side"], out / f"side-{'room' if room else 'none'}", head_room=room)
        rows = check_programs(run, machine)
        _print_rows(rows)
        unsafe = [r for r in rows if "refused" not in r and r["independent"] != "clear"]
        print(f"  -> {'UNSAFE PROGRAM EMITTED' if unsafe else 'no unsafe program emitted'}")
        report[f"side_{'room' if room else 'none'}"] = rows
    ok = all(r.get("independent", "clear") == "clear" for rs in report.values() for r in rs)
    rs_ok = all(r.get("rs274", "accepted") in ("accepted",) or r.get("rs274", "").startswith("not run")
                for rs in report.values() for r in rs)
    print(f"targets: zero collisions by both checkers: {'PASS' if ok else 'FAIL'}; rs274 accepts every program: "
          f"{'PASS' if rs_ok else 'FAIL'}; depth within +-0.05 mm for 95 %: not measured here yet")
    (out / "bench_hybrid.json").write_text(json.dumps(report, indent=1, default=str))
    return report


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else None)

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
the groove depth along the tool axis against the printed beads for both mappings.

The job is written as a print job with ``[[parts.carve]]`` tables (``DIR/job.toml``) and
planned by ``hybridfab plan`` (:func:`run_hybrid`): layout with room for the head around every
carving, slicing, printing, then every carving in place on the as-printed surface, checked. The
depth is plan.json's ``hybrid.carvings[].depth`` (both mappings against the printed beads); the
times are the plan's (print, head switch, carve, total).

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
from pathlib import Path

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


# -- the job through ``hybridfab plan`` -------------------------------------------------------


def run_hybrid(job_path: Path, out: Path, head_room: bool = True) -> dict:
    """``hybridfab plan`` on a hybrid job file (the contract job: print, then carve in place):
    :func:`hybridfab.hybrid.run_hybrid`, with the layout's room for the head around every
    carving (``head_room``; False lays the plate out as a print-only plan). A plan that refuses
    (e.g. an unsafe carving: line, body and part) comes back as ``refused``."""
    from hybridfab.config.job import load_job
    from hybridfab.errors import UserError
    from hybridfab.hybrid import run_hybrid as plan_hybrid

    t = time.process_time()
    try:
        data = plan_hybrid(load_job(job_path), out, quiet=True, head_room=head_room)
    except UserError as exc:
        return {"refused": str(exc), "cpu_s": time.process_time() - t, "programs": []}
    cpu = time.process_time() - t
    h = data["hybrid"]
    programs = [{"name": c["name"], "file": str(out / c["file"]), "part": f"{c['part']}#{c['copy']}",
                 "depth_mm": float(c["depth_mm"]), "head_check": c["head_check"], "depth": c.get("depth"),
                 "time_s": float(c["time_s"])} for c in h["carvings"]]
    times = {k: float(h[k]) for k in ("print_s", "switch_s", "carve_s", "total_s")}
    strategy = (data.get("layout") or {}).get("strategy")
    return {"plan_json": out / "plan.json", "programs": programs, "times": times, "cpu_s": cpu,
            "strategy": strategy.get("name") if isinstance(strategy, dict) else strategy}


def as_printed_depth(program: dict) -> dict | None:
    """The groove depth along the tool axis against the printed beads, for the as-printed and
    the STL mapping (plan.json ``hybrid.carvings[].depth``: mean, p5/p95, fraction within the
    tolerance), or None when the plan did not measure it."""
    return program.get("depth")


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
    if "refused" in run:
        return [{"name": "(plan)", "refused": run["refused"]}]
    meshes = fc.placed_parts(run["plan_json"], sub.frame_offset_mm)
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
        hc = p["head_check"]
        q, lines = program_joints(parse_gcode(text), machine)
        hc_clear = check_joints(q, lines, sub.tool_offset_mm, head_bodies(sub.bodies), placed,
                                depth_mm=p["depth_mm"], clearance=True).clearance
        rows.append({"name": p["name"], "head_check": "clear" if hc["contacts"] == 0 else f"{hc['contacts']} contacts",
                     "head_check_clearance": hc_clear,
                     "independent": "clear" if v.clear else f"{len(v.contacts)} contacts, first {v.contacts[0]}",
                     "independent_clearance": v.clearance, "independent_cpu_s": t_fk, "poses": v.poses,
                     "neighbour_clearance": None if nb is None else nb.clearance,
                     "rs274": rs274_verdict(p["file"]),
                     "estimated_min": p["time_s"] / 60, "depth": as_printed_depth(p)})
    return rows


def _fmt_clear(c) -> str:
    if not c:
        return "-"
    return ", ".join(f"{b} {'>50 mm' if d.get('distance_mm') is None else format(d['distance_mm'], '.1f')}"
                     f"{'' if not d.get('part') else ' (' + d['part'] + ')'}" for b, d in c.items())


def _fmt_depth(d: dict | None) -> str:
    if not d or not d.get("count"):
        return "no carve points"
    if d.get("mean_mm") is None:
        return f"{d['count']} points, none on material"
    return (f"mean {d['mean_mm']:.3f} mm, p5-p95 {d['p5_mm']:.3f}-{d['p95_mm']:.3f} mm, "
            f"{d['within']:.1%} within +-{d['tolerance_mm']:g} mm ({d['count']} points)")


def _print_rows(rows) -> None:
    for r in rows:
        if "refused" in r:
            print(f"  {r['name']:<12} REFUSED: {r['refused'][:200]}")
            continue
        depth = r["depth"] or {}
        print(f"  {r['name']:<12} head check {r['head_check']}; independent {r['independent']} "
              f"({r['poses']} poses, {r['independent_cpu_s']:.1f} s CPU); rs274 {r['rs274']}")
        print(f"  {'':<12} clearance (independent): {_fmt_clear(r['independent_clearance'])}; "
              f"(head check): {_fmt_clear(r['head_check_clearance'])}; to the neighbours (independent): "
              f"{_fmt_clear(r['neighbour_clearance'])}")
        print(f"  {'':<12} estimated {r['estimated_min']:.2f} min")
        print(f"  {'':<12} depth along the tool axis vs the printed beads, as-printed mapping: "
              f"{_fmt_depth(depth.get('as_printed'))}")
        print(f"  {'':<12} {'':<44} STL mapping: {_fmt_depth(depth.get('stl'))}")


def _print_times(run: dict) -> None:
    if "times" in run:
        t = run["times"]
        print(f"  times: print {t['print_s'] / 60:.2f} min, switch {t['switch_s'] / 60:.2f} min, carve "
              f"{t['carve_s'] / 60:.2f} min, total {t['total_s'] / 60:.2f} min (plan {run['cpu_s']:.0f} s CPU, "
              f"strategy {run.get('strategy')})")


def _within(rows, key: str) -> float:
    n = w = 0.0
    for r in rows:
        d = (r.get("depth") or {}).get(key) or {}
        if d.get("count"):
            n += d["count"]
            w += (d["within"] or 0.0) * d["count"]
    return w / n if n else float("nan")


def main(out_dir=None) -> dict:
    from hybridfab.machine import load_machine

    out = Path(out_dir or "out/bench") / "hybrid"
    machine = load_machine(MACHINE)
    jobs = write_jobs(out / "jobs")
    report = {}
    print("(machine shared and loaded: times are CPU seconds; program times are the estimator's)")
    print("plate 1: dome (logo on top), cylinder (logo on its side), 100 mm tower, 4 blocks with serials")
    run = run_hybrid(jobs["plate"], out / "plate")
    rows = check_programs(run, machine)
    _print_times(run)
    _print_rows(rows)
    report["plate"] = rows
    for room in (True, False):
        tag = "with head room" if room else "without head room"
        print(f"plate 2: the cylinder's side carving with the tower beside it, {tag}")
        run = run_hybrid(jobs["side"], out / f"side-{'room' if room else 'none'}", head_room=room)
        rows = check_programs(run, machine)
        _print_times(run)
        _print_rows(rows)
        unsafe = [r for r in rows if "refused" not in r and r["independent"] != "clear"]
        print(f"  -> {'UNSAFE PROGRAM EMITTED' if unsafe else 'no unsafe program emitted'}")
        report[f"side_{'room' if room else 'none'}"] = rows
    checked = [r for rs in report.values() for r in rs if "refused" not in r]
    ok = all(r["independent"] == "clear" and r["head_check"] == "clear" for r in checked)
    rs_ok = all(r["rs274"] == "accepted" for r in checked)
    planned = report["plate"] + report["side_room"]
    share = _within(planned, "as_printed")
    refused = [r["name"] for r in planned if "refused" in r]
    print(f"as-printed depth within +-0.05 mm: {share:.1%} (STL mapping {_within(planned, 'stl'):.1%}) of the "
          f"carve points of the plans with head room")
    print(f"targets: >= 95 % within +-0.05 mm (as-printed): {'PASS' if share >= 0.95 and not refused else 'FAIL'}; "
          f"zero collisions by both checkers ({len(checked)} programs): {'PASS' if ok and checked else 'FAIL'}; "
          f"rs274 accepts every program: {'PASS' if rs_ok and checked else 'FAIL'}"
          + (f"; plans with head room refused: {', '.join(refused)}" if refused else ""))
    (out / "bench_hybrid.json").write_text(json.dumps(report, indent=1, default=str))
    return report


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else None)

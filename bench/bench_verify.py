"""The verifier's speed on large plates: its compiled checks against their numpy references.

    PYTHONPATH=$PWD python bench/bench_verify.py [out_dir] [PLATE.gcode PARTS.json MACHINE]

Plates: the one given, else the print-farm plates ``bench_plan.py`` wrote under
``out_dir/farm/*/`` (``plate.gcode``, ``plan.json``; ``make bench`` runs it first), else the
30-part farm plate planned here. Per plate, CPU seconds of each check (the file parsed once):
the collision check (kernels) against the whole-array numpy code of
``tests/verify_reference.py``, the overhang check (kernels) against its cKDTree / numpy code
(``overhang._judge(fast=False)``), whether both give the same violations and overhang report
(exactly), and the wall time of ``Verifier.verify`` (the overhang check in a second process).
Target: the 100-part plate verified in <= 10 s wall on 2 cores, the answer unchanged.
"""

from __future__ import annotations

import dataclasses
import json
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TARGET_WALL_S = 10.0


def _plates(out_dir: Path) -> list[tuple[str, Path, Path, str]]:
    found = sorted(p.parent for p in (out_dir / "farm").glob("*/plate.gcode"))
    if found:
        return [(d.name, d / "plate.gcode", d / "plan.json", json.loads((d / "plan.json").read_text())["machine"])
                for d in found]
    sys.path.insert(0, str(ROOT / "bench"))
    import bench_plan

    from hybridfab.additive.plan import run_plan
    from hybridfab.config.job import load_job

    with tempfile.TemporaryDirectory() as td:
        jp = Path(td) / "job.toml"
        jp.write_text(bench_plan.FARM_JOB.format(root=bench_plan.ROOT, cubes=12, b2=9, pawns=9))
        run_plan(load_job(jp), out_dir / "verify_plate", quiet=True, report=None)
    d = out_dir / "verify_plate"
    return [("30_parts", d / "plate.gcode", d / "plan.json", "hybrid-gantry")]


def measure(name: str, gcode: Path, parts_path: Path, machine_name: str) -> dict:
    from hybridfab.gcode import overhang
    from hybridfab.gcode.checks import check_collisions
    from hybridfab.gcode.parser import parse_file
    from hybridfab.gcode.verify import Verdict, Verifier, load_parts
    from hybridfab.machine import load_machine
    from tests import verify_reference

    machine = load_machine(machine_name)
    parsed = parse_file(gcode)
    parts = load_parts(parts_path)
    v = Verifier(machine)
    ex = machine.extrusion
    row = {"plate": name, "moves": len(parsed.moves)}

    def collisions(fn):
        out, verdict = [], Verdict()
        c0 = time.process_time()
        fn(v, parsed, parts, out, verdict)
        return time.process_time() - c0, (out, verdict.blocks, verdict.max_height_mm, verdict.truncated)

    def overhangs(fast):
        base = overhang._judge
        overhang._judge = lambda *a: base(*a, fast=fast)
        try:
            c0 = time.process_time()
            rep = overhang.check_overhangs(parsed, threshold_deg=v.overhang_deg, filament_mm=ex.filament_diameter_mm,
                                           nozzle_mm=ex.nozzle_diameter_mm)
            return time.process_time() - c0, dataclasses.asdict(rep)
        finally:
            overhang._judge = base

    collisions(check_collisions)                # compiled kernels loaded from the cache first
    row["collisions_s"], fast_c = collisions(check_collisions)
    row["collisions_ref_s"], ref_c = collisions(verify_reference.check_collisions)
    row["overhangs_s"], fast_o = overhangs(True)
    row["overhangs_ref_s"], ref_o = overhangs(False)
    row["same_collisions"], row["same_overhangs"] = fast_c == ref_c, fast_o == ref_o
    row["violations"] = len(fast_c[0])
    row["unsupported_mm"] = fast_o["unsupported_mm"]
    t0 = time.perf_counter()
    verdict = v.verify(parsed, parts)
    row["verify_wall_s"] = time.perf_counter() - t0
    row["verify_cpu_s"] = dict(verdict.cpu_s)
    return row


def table(rows: list[dict]) -> str:
    lines = ["| plate | moves | collisions CPU s (numpy) | overhangs CPU s (numpy) | same answer | "
             f"Verifier.verify wall s (target <= {TARGET_WALL_S:g}) |", "|---|---|---|---|---|---|"]
    for r in rows:
        same = "yes" if r["same_collisions"] and r["same_overhangs"] else "NO"
        lines.append(f"| {r['plate']} | {r['moves']} | {r['collisions_s']:.2f} ({r['collisions_ref_s']:.2f}, "
                     f"{r['collisions_ref_s'] / max(r['collisions_s'], 1e-9):.1f}x) | {r['overhangs_s']:.2f} "
                     f"({r['overhangs_ref_s']:.2f}, {r['overhangs_ref_s'] / max(r['overhangs_s'], 1e-9):.1f}x) | "
                     f"{same} ({r['violations']} violations, {r['unsupported_mm']:.1f} mm unsupported) | "
                     f"{r['verify_wall_s']:.1f} |")
    return "\n".join(lines)


def main(out_dir: Path, plates: list | None = None) -> None:
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    rows = [measure(*p) for p in (plates or _plates(out_dir))]
    (out_dir / "bench_verify.json").write_text(json.dumps(rows, indent=1))
    md = table(rows)
    (out_dir / "bench_verify.md").write_text(md + "\n")
    print(md)
    print("(CPU seconds of this process; the machine may be shared: wall times are then inflated)")


if __name__ == "__main__":
    args = sys.argv[1:]
    out = Path(args[0]) if args else ROOT / "out" / "bench"
    given = [("given", Path(args[1]), Path(args[2]), args[3])] if len(args) >= 4 else None
    main(out, given)

"""``hybridfab postprocess`` inside PrusaSlicer's export, on the bundled plates.

For each example job: lay it out (``hybridfab layout``, the placed parts as plate.3mf), export
G-code from that plate with the real ``prusa-slicer`` twice -- plain, and with
``--post-process "hybridfab postprocess --strategy auto"`` -- and compare the two files with the
same estimator and the same machine limits: inter-part transitions and their time, total time,
filament. No skirt (the layout keeps the parts 3 mm from the bed edge; PrusaSlicer's skirt, 6 mm
out, would leave the bed and the verifier would refuse the plan). Skips (says so) without
PrusaSlicer.

    PYTHONPATH=$PWD python bench/bench_postprocess.py [OUT_DIR]
"""

from __future__ import annotations

import json
import os
import shlex
import shutil
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

JOBS = ["examples/plan/two_towers.toml", "examples/plan/five_parts.toml"]


def _extruded(path) -> float:
    from hybridfab.gcode.moves import Kind
    from hybridfab.gcode.parser import parse_file

    m = parse_file(path).moves
    return float(m.de[(m.kind == Kind.PRINT) & (m.de > 0)].sum())


def _export(plate: Path, out: Path, post: str | None) -> float:
    cmd = [shutil.which("prusa-slicer"), "--export-gcode", "--dont-arrange", "--gcode-label-objects",
           "--bed-shape", "0x0,250x0,250x210,0x210", "--max-print-height", "210",
           # the layout keeps parts 3 mm from the bed edge: a skirt 6 mm out would leave the bed
           "--skirts", "0"]
    if post:
        cmd += ["--post-process", post]
    env = {**os.environ, "PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    t0 = time.perf_counter()
    r = subprocess.run([*cmd, str(plate), "--output", str(out)], capture_output=True, text=True, env=env,
                       timeout=1800)
    if r.returncode != 0 or "failed" in r.stdout + r.stderr and post:
        raise RuntimeError(f"prusa-slicer failed: {(r.stdout + r.stderr)[-2000:]}")
    return time.perf_counter() - t0


def main(out_dir) -> None:
    from hybridfab.gcode.estimate import estimate_file
    from hybridfab.machine import load_machine

    out_dir = Path(out_dir) / "postprocess"
    out_dir.mkdir(parents=True, exist_ok=True)
    if shutil.which("prusa-slicer") is None:
        print("postprocess: skipped, prusa-slicer is not installed")
        return
    machine = load_machine("desktop")
    rows = []
    for job in JOBS:
        name = Path(job).stem
        d = out_dir / name
        subprocess.run([sys.executable, "-m", "hybridfab", "layout", str(ROOT / job), "--out", str(d), "--quiet"],
                       check=True, cwd=ROOT, env={**os.environ, "PYTHONPATH": str(ROOT)})
        plain, post = d / "plain.gcode", d / "post.gcode"
        t_plain = _export(d / "plate.3mf", plain, None)
        line = f"{shlex.quote(sys.executable)} -m hybridfab postprocess --machine desktop --strategy auto"
        t_post = _export(d / "plate.3mf", post, line)
        e0, e1 = estimate_file(plain, machine), estimate_file(post, machine)
        head = post.read_text().splitlines()[0]
        rows.append({"plate": name, "strategy": head.removeprefix("; hybridfab postprocess: ").split(" plan")[0]
                     if head.startswith("; hybridfab postprocess") else "unchanged",
                     "transitions": [e0.transitions, e1.transitions],
                     "transition_s": [round(e0.transition_s, 1), round(e1.transition_s, 1)],
                     "total_min": [round(e0.total_s / 60, 2), round(e1.total_s / 60, 2)],
                     "filament_mm": [round(_extruded(plain), 3), round(_extruded(post), 3)],
                     "export_s": [round(t_plain, 1), round(t_post, 1)]})
        r = rows[-1]
        print(f"postprocess {name}: {r['strategy']}; transitions {r['transitions'][0]} -> {r['transitions'][1]} "
              f"({r['transition_s'][0]} s -> {r['transition_s'][1]} s, "
              f"{100 * (1 - r['transition_s'][1] / max(r['transition_s'][0], 1e-9)):.1f} % less); total "
              f"{r['total_min'][0]} -> {r['total_min'][1]} min; filament {r['filament_mm'][0]} / "
              f"{r['filament_mm'][1]} mm; export {r['export_s'][0]} s -> {r['export_s'][1]} s")
    (out_dir / "postprocess.json").write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else Path("out/bench"))

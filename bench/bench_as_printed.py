"""The surface that was printed: groove depth of the as-printed mapping against the STL mapping.

Each part is sliced by the built-in slicer (0.2 mm layers), its as-printed surface built, and
the carving mapped both ways; the depth of every carve point is measured along the commanded
tool axis against the printed beads (``bead_depth``). Cases:

1. the example dome (74 mm, 25 mm high), the example logo on top;
2. the example cylinder lying on the bed (R 30), a 20 mm logo 65 deg down its side (tool 65 deg
   from vertical);
3. a small dome cap (R 12, 7 mm high) with the serial number "SN 007", 3 mm high (single-stroke font);
4. the same sliced by PrusaSlicer, where it is installed (its infill overlaps the perimeters: the
   built-in slicer's solid infill does not, and the beads leave gaps there that the reference
   depth counts as air).

Target: >= 95 % of the carve points within ±0.05 mm of the requested 0.3 mm with the
as-printed mapping. Also: CPU time of ``as_printed_mesh`` (target < 1 s on the example dome)
and of ``bead_depth`` for 10,000 points.

    PYTHONPATH=. python bench/bench_as_printed.py [OUT_DIR]
"""

from __future__ import annotations

import json
import math
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent


def _slice(mesh, name, engine="builtin"):
    from hybridfab.additive.slicing import slice_mesh
    from hybridfab.config.slicing import SliceSettings
    from hybridfab.machine import load_machine

    if engine == "prusaslicer":
        from hybridfab.additive.prusaslicer import slice_part

        return slice_part(mesh, SliceSettings(engine="prusaslicer"), load_machine("hybrid-gantry"), name)
    return slice_mesh(mesh, SliceSettings(), load_machine("hybrid-gantry"), name=name, cooling=False)


def _cases(tmp: Path):
    import trimesh

    ex = ROOT / "examples" / "carve"
    small = trimesh.creation.icosphere(subdivisions=4, radius=12.0).slice_plane([0, 0, 5.0], [0, 0, 1.0], cap=True)
    small.apply_translation([400.0, 300.0, -5.0])
    small.export(tmp / "small_dome.stl")
    from hybridfab.additive import prusaslicer

    tilt = math.radians(65)
    cases = [
        ("dome top", ex / "dome.stl", {"image": str(ex / "logo.png"), "width_mm": 40.0, "at": (400.0, 400.0, 25.0)},
         "builtin"),
        ("cylinder side", ex / "cylinder.stl",
         {"image": str(ex / "logo.png"), "width_mm": 20.0, "angle_deg": 90.0,
          "at": (400.0, 600.0 - 30 * math.sin(tilt), 30.0 + 30 * math.cos(tilt))}, "builtin"),
        ("small part, serial", tmp / "small_dome.stl", {"text": "SN 007", "height_mm": 3.0}, "builtin"),
    ]
    if prusaslicer.available():   # PrusaSlicer overlaps its infill with the perimeters (infill_overlap)
        cases.append(("small, PrusaSlicer", tmp / "small_dome.stl", {"text": "SN 007", "height_mm": 3.0},
                      "prusaslicer"))
    else:
        print("PrusaSlicer not installed: its case is skipped")
    return cases


def main(out_dir=None) -> dict:
    import tempfile

    from hybridfab.config.carve import CarveJob
    from hybridfab.mesh import load_mesh
    from hybridfab.subtractive.as_printed import Beads, as_printed_mesh, bead_depth
    from hybridfab.subtractive.carve import run_job

    out = Path(out_dir or tempfile.mkdtemp(prefix="bench_as_printed_"))
    out.mkdir(parents=True, exist_ok=True)
    results = {}
    print("machine loaded by other work: CPU times (process_time), not wall clock")
    print(f"{'case':<20} {'mapping':<11} {'mean':>6} {'p5':>6} {'p95':>6} {'within':>7} {'air':>4}  n")
    for name, mesh_path, keys, engine in _cases(out):
        mesh = load_mesh(mesh_path).mesh
        t = time.process_time()
        part = _slice(mesh, name, engine)
        slice_s = time.process_time() - t
        t = time.process_time()
        surface = as_printed_mesh(part)
        mesh_s = time.process_time() - t
        job = CarveJob(mesh=str(mesh_path), order_solver="two_opt", time_limit_s=5.0, **keys)
        res = run_job(job, surface=surface, printed=part)
        d = res.summary["depth"]
        results[name] = {"depth": d, "slice_cpu_s": slice_s, "as_printed_mesh_cpu_s": mesh_s,
                         "surface": res.summary["surface"], "layers": len(part.layers),
                         "tilt_max_deg": float(np.degrees(np.arccos(np.clip(res.toolpath.axis[res.toolpath.carve, 2],
                                                                            -1, 1))).max())}
        for key in ("as_printed", "stl"):
            s = d[key]
            print(f"{name:<20} {key:<11} {s['mean_mm']:6.3f} {s['p5_mm']:6.3f} {s['p95_mm']:6.3f} "
                  f"{100 * s['within']:6.1f}% {s['in_air']:4d}  {s['count']}")
        print(f"{'':<20} as_printed_mesh {mesh_s:.2f} s CPU ({len(part.layers)} layers), tool up to "
              f"{results[name]['tilt_max_deg']:.0f} deg from vertical")
    # bead_depth speed: 10,000 points on the example dome's top
    part = _slice(load_mesh(ROOT / "examples" / "carve" / "dome.stl").mesh, "dome")
    rng = np.random.default_rng(0)
    tips = np.c_[rng.uniform(385, 415, (10_000, 2)), np.full(10_000, 24.7)]
    axes = np.tile([0.0, 0.0, 1.0], (10_000, 1))
    t = time.process_time()
    beads = Beads.of(part)
    build_s = time.process_time() - t
    t = time.process_time()
    bead_depth(tips, axes, beads)
    depth_s = time.process_time() - t
    results["bead_depth_10k_cpu_s"] = {"build_beads": build_s, "measure": depth_s}
    print(f"bead_depth: beads {build_s:.2f} s, 10,000 points {depth_s:.2f} s CPU")
    ok = [v["depth"]["as_printed"]["within"] >= 0.95 for v in results.values() if "surface" in v]
    print(f"target >= 95 % within ±0.05 mm (as printed): {sum(ok)} of {len(ok)} cases")
    (out / "as_printed.json").write_text(json.dumps(results, indent=1, default=float))
    return results


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else None)

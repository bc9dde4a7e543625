"""Carving benchmarks: projection length error, mapping speed, whole-job time.

1. Cylinder (R 30), sphere cap (R 40) and cone patch, ~1 mm meshes, a 40 mm letter "B" outline
   at 0.5 mm point spacing: mean and max |l2d - l3d| (thesis eq. 5-4) for orthogonal and
   flattening projection (every registered flatten solver). Targets: developable <= 5e-5 mm
   mean; sphere cap max error >= 3x below orthogonal.
2. Mapping a 20,000-point path (split at triangle edges + point location + barycentric map +
   normals) on the cylinder patch: target < 0.1 s.
3. The whole carve job (`run_job` + files) on a 500 x 500 image: target < 5 s.

    PYTHONPATH=. python bench/bench_carve.py [OUT_DIR] [--all]   (--all: also ipopt, spring)
"""

from __future__ import annotations

import json
import math
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np


def _letter(height_mm: float = 40.0):
    from hybridfab.subtractive.image import raster_paths

    img = np.full((400, 400), 255, np.uint8)
    cv2.putText(img, "B", (60, 350), cv2.FONT_HERSHEY_SIMPLEX, 12, 0, 40)
    p = raster_paths(img, 10.0)
    w, h = p.size_mm
    return raster_paths(img, 10.0 * height_mm / h).polylines


def _patches():
    from formulations.flatten import meshes

    slope = math.radians(30)
    return {
        "cylinder R30": (meshes.cylinder_strip(30.0, 2 * np.pi / 3, 60.0, 61, 64), (0.0, 0.0, 30.0)),
        "sphere cap R40": (meshes.sphere_cap(40.0, np.deg2rad(50), 35, 200), (0.0, 0.0, 40.0)),
        "cone 30deg": (meshes.cone_strip(10.0, 60.0, slope, 2 * np.pi / 3, 51, 65),
                       (35.0, 0.0, -35.0 * math.tan(slope))),
    }


#: flatten solvers that take a minute on these ~13k-face patches (run with --all)
SLOW = ("ipopt", "spring")


def projection_errors(spacing_mm: float = 0.5, include_slow: bool = False) -> list[dict]:
    from hybridfab.errors import UserError
    from hybridfab.subtractive.image import Paths2D
    from hybridfab.subtractive.patch import default_radius_mm, extract_patch, flatten_patch
    from hybridfab.subtractive.projection import length_errors, project
    from solvers import is_available, solvers_for

    letter = _letter()
    radius = default_radius_mm(Paths2D(letter, [True] * len(letter), "contours", 1.0).size_mm)
    rows = []
    for name, ((v, f), at) in _patches().items():
        base = extract_patch(v, f, at, 90.0, radius)   # the carve job's default patch
        ortho = length_errors(project(letter, base, "orthogonal", spacing_mm=spacing_mm), spacing_mm)
        rows.append({"surface": name, "faces": len(base.faces), **ortho, "method": "orthogonal"})
        for solver in solvers_for("flatten"):
            if not is_available("flatten", solver) or (solver in SLOW and not include_slow):
                continue
            t = time.perf_counter()
            try:
                patch = flatten_patch(base, solver, time_limit_s=60.0)
            except UserError as exc:
                rows.append({"surface": name, "method": f"flatten/{solver}", "error": str(exc)})
                continue
            t_flat = time.perf_counter() - t
            e = length_errors(project(letter, patch, "flatten", spacing_mm=spacing_mm), spacing_mm)
            rows.append({"surface": name, "faces": len(base.faces), "flatten_s": t_flat, **e,
                         "method": f"flatten/{solver}",
                         "max_error_ratio_vs_ortho": ortho["max_abs_error_mm"] / max(e["max_abs_error_mm"], 1e-300)})
    return rows


def mapping_speed(n_points: int = 20_000, repeats: int = 5) -> dict:
    from formulations.flatten import meshes
    from hybridfab.subtractive.patch import extract_patch, flatten_patch
    from hybridfab.subtractive.projection import PlaneMesh, flattened_placement, map_paths

    v, f = meshes.cylinder_strip(30.0, 2 * np.pi / 3, 60.0, 61, 64)
    patch = flatten_patch(extract_patch(v, f, (0.0, 0.0, 30.0), 90.0), "lscm")
    # a spiral of exactly n_points points, 0.2 mm apart after resampling at 0.25 mm
    t = np.linspace(0, 30 * np.pi, n_points)
    r = 2 + 18 * t / t[-1]
    spiral = [np.c_[r * np.cos(t), r * np.sin(t)]]
    pl = flattened_placement(patch, 0.0)
    mesh = PlaneMesh.build(patch.uv, patch.faces)
    best, best_locate = math.inf, math.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        m = map_paths(spiral, patch, patch.uv, pl, 10.0, "flatten", mesh=mesh)
        best = min(best, time.perf_counter() - t0)
        q = pl.to_plane(m.logo)
        t0 = time.perf_counter()
        tri, bary = mesh.locate(q)
        fv = patch.faces[tri]
        np.einsum("ni,nij->nj", bary, patch.vertices[fv])
        patch.axis_at(tri, bary)
        best_locate = min(best_locate, time.perf_counter() - t0)
    t0 = time.perf_counter()
    PlaneMesh.build(patch.uv, patch.faces)
    build = time.perf_counter() - t0
    return {"input_points": n_points, "mapped_points": int(len(m.points)), "faces": int(len(patch.faces)),
            "map_paths_s": best, "locate_bary_normals_s": best_locate, "index_build_s": build}


def whole_job(out_dir: Path) -> dict:
    from hybridfab.config.carve import load_job
    from hybridfab.subtractive.carve import run_job, write_outputs

    here = Path(__file__).resolve().parents[1] / "examples" / "carve"
    with tempfile.TemporaryDirectory() as tmp:
        img = np.full((500, 500), 255, np.uint8)
        cv2.circle(img, (250, 250), 225, 0, 20)
        cv2.putText(img, "HF", (100, 315), cv2.FONT_HERSHEY_SIMPLEX, 5, 0, 25)
        png = Path(tmp) / "logo500.png"
        cv2.imwrite(str(png), img)
        job = load_job(here / "carve.toml", {"image": str(png)})
        t0 = time.perf_counter()
        out = run_job(job)
        t_plan = time.perf_counter() - t0
        write_outputs(out, out_dir / "carve_job")
        t_all = time.perf_counter() - t0
    s = out.summary
    return {"image_px": [500, 500], "plan_s": t_plan, "plan_and_files_s": t_all,
            "timings_s": s["timings_s"], "points": s["point_count"], "carve_mm": s["carve_length_mm"],
            "penup_mm": s["penup_length_mm"], "lifts": s["lifts"], "order_solver": s["order_solver"]}


def main(out_dir: Path, include_slow: bool = False) -> None:
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    rows = projection_errors(include_slow=include_slow)
    speed = mapping_speed()
    job = whole_job(out_dir)
    lines = ["| surface | method | mean abs mm | max abs mm | mean rel | max vs ortho | flatten s |",
             "|---|---|---|---|---|---|---|"]
    for r in rows:
        if "error" in r:
            lines.append(f"| {r['surface']} | {r['method']} | {r['error']} | | | | |")
            continue
        lines.append(f"| {r['surface']} | {r['method']} | {r['mean_abs_error_mm']:.3g} | {r['max_abs_error_mm']:.3g} "
                     f"| {r['mean_rel_error']:.3g} | {r.get('max_error_ratio_vs_ortho', 1.0):.3g}x "
                     f"| {r.get('flatten_s', 0.0):.2f} |")
    lines += ["", f"spacing 0.5 mm (segments split at triangle edges; mean segment "
                  f"{rows[0]['mean_segment_mm']:.3f} mm), letter 'B' 40 mm tall",
              f"mapping {speed['mapped_points']} points (from {speed['input_points']}): map_paths "
              f"{speed['map_paths_s']:.4f} s, locate+barycentric+normals {speed['locate_bary_normals_s']:.4f} s, "
              f"index build {speed['index_build_s']:.4f} s ({speed['faces']} faces)",
              f"whole carve job, 500x500 image: plan {job['plan_s']:.2f} s, with files and report "
              f"{job['plan_and_files_s']:.2f} s ({job['points']} points, {job['lifts']} lifts, "
              f"pen-up {job['penup_mm']:.1f} mm, {job['order_solver']})"]
    text = "\n".join(lines)
    print(text)
    (out_dir / "bench_carve.md").write_text(text + "\n")
    (out_dir / "bench_carve.json").write_text(json.dumps({"projection": rows, "mapping": speed, "job": job},
                                                         indent=1, default=float))


if __name__ == "__main__":
    args = [a for a in sys.argv[1:] if a != "--all"]
    main(Path(args[0]) if args else Path("out/bench"), include_slow="--all" in sys.argv)

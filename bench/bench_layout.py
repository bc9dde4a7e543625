"""Layout benchmarks: packing (ga, cpsat, decomp at equal time limits) and orientation.

Packing: 5, 10 and 20 rectangles (collision regions of 20-60 mm, seeded) on the 250 x 210 bed
with 3 mm margins; tour in the chebyshev metric (what CP-SAT encodes, = gantry move time at
equal axis speeds) and, for n = 5, manhattan (CP-SAT's exact model). Reported: tour, proven
bound, gap, time. Reference: PrusaSlicer's own arrangement (``--merge``) of boxes of the same
rectangle sizes (``--duplicate-distance 0.5``: the rectangles already hold the spacing; with 0 its
arrangement lets boxes overlap slightly), priced by
the same tour.

Orientation: every shipped model, as given, in a random pose, and oriented by ``sampled``,
``nelder_mead``, the literal thesis objective and an exhaustive search of our own (dense sphere
plus face-normal candidates, robust objective). Our support estimate (mm^3) and time per part;
with ``prusa-slicer`` on the PATH also the support filament (mm) PrusaSlicer generates at a 45
degree threshold (extrusion under ``;TYPE:Support material`` and its interface).

Run: ``PYTHONPATH=$PWD python bench/bench_layout.py [OUT_DIR] [--time-limit S] [--no-slicer]``.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
MODELS = ROOT / "tests" / "data" / "layout"
BED = (250.0, 210.0)
MARGIN = 3.0


# -- packing -------------------------------------------------------------------------------------
def pack_instance(n: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed + n)
    return rng.integers(20, 61, size=(n, 2)).astype(float)


def prusa_arrangement(sizes: np.ndarray) -> np.ndarray | None:
    """Centres of boxes of these sizes as PrusaSlicer arranges them on the bed, or None."""
    import trimesh

    if shutil.which("prusa-slicer") is None:
        return None
    with tempfile.TemporaryDirectory() as td:
        files = []
        for i, (w, h) in enumerate(sizes):
            # tiny height differences tag each box so that it can be found again
            box = trimesh.creation.box((w, h, 2.0 + 0.01 * i)).apply_translation((0, 0, 1.0 + 0.005 * i))
            p = Path(td) / f"r{i}.stl"
            box.export(p)
            files.append(str(p))
        out = Path(td) / "merged.stl"
        bed = f"0x0,{BED[0]:g}x0,{BED[0]:g}x{BED[1]:g},0x{BED[1]:g}"
        cmd = ["prusa-slicer", "--merge", "--export-stl", "--duplicate-distance", "0.5",
               "--bed-shape", bed, "-o", str(out), *files]
        r = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
        if r.returncode != 0 or not out.is_file():
            return None
        merged = trimesh.load(out)
        centres = np.zeros((len(sizes), 2))
        for p in merged.split(only_watertight=False):
            k = int(round((p.extents[2] - 2.0) / 0.01))
            centres[k] = p.bounds[:, :2].mean(axis=0)
        # the merged model comes out centred on the origin: put its box at the bed centre
        return centres - merged.bounds[:, :2].mean(axis=0) + np.asarray(BED) / 2


def bench_pack(time_limit_s: float, out: list) -> None:
    from formulations.pack import PackProblem
    from solvers import SolveOptions, get_solver

    for n in (5, 10, 20):
        sizes = pack_instance(n)
        metrics = ["chebyshev"] + (["manhattan"] if n == 5 else [])
        for metric in metrics:
            p = PackProblem(sizes, bed_mm=BED, margin_mm=MARGIN, cost=metric)
            row_ref = None
            c = prusa_arrangement(sizes)
            if c is not None:
                # PrusaSlicer ignores our margin: report whether it respected it
                row_ref = {"tour": p.objective(c), "violations": len(p.violations(c))}
            for name in ("ga", "cpsat", "decomp"):
                r = get_solver("pack", name).solve(p, SolveOptions(time_limit_s=time_limit_s, seed=0,
                                                                   threads=2 if name != "ga" else 1))
                row = {"bench": "pack", "n": n, "metric": metric, "solver": name,
                       "status": r.status.value, "tour_mm": r.objective, "bound_mm": r.bound,
                       "gap": r.gap, "wall_time_s": round(r.wall_time_s, 2), "time_limit_s": time_limit_s,
                       "prusa_tour_mm": None if row_ref is None else row_ref["tour"],
                       "prusa_violations": None if row_ref is None else row_ref["violations"]}
                out.append(row)
                gap = "-" if r.gap is None else f"{100 * r.gap:.1f}%"
                bound = "-" if r.bound is None else f"{r.bound:.1f}"
                pr = "-" if row_ref is None else f"{row_ref['tour']:.1f}"
                obj = "-" if r.objective is None else f"{r.objective:.1f}"
                print(f"pack n={n:2d} {metric:9s} {name:6s} {r.status.value:9s} tour {obj:>7s} "
                      f"bound {bound:>7s} gap {gap:>6s} time {r.wall_time_s:6.2f}s  prusa-arrange {pr}",
                      flush=True)


# -- orientation ---------------------------------------------------------------------------------
def support_filament_mm(mesh, td: Path, tag: str) -> float | None:
    """Support filament PrusaSlicer extrudes for the mesh as posed (45 deg threshold), mm."""
    if shutil.which("prusa-slicer") is None:
        return None
    stl = td / f"{tag}.stl"
    mesh.export(stl)
    gcode = td / f"{tag}.gcode"
    cmd = ["prusa-slicer", "--export-gcode", "--support-material", "--support-material-threshold", "45",
           "--layer-height", "0.2", "--bed-shape", "0x0,250x0,250x210,0x210", "-o", str(gcode), str(stl)]
    try:
        r = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    except subprocess.TimeoutExpired:
        return None
    if r.returncode != 0 or not gcode.is_file():
        return None
    from hybridfab.gcode.parser import parse_file

    return parse_file(gcode).support_filament_mm()


def exhaustive_up(problem, n: int = 6000) -> np.ndarray:
    from formulations.orient import fibonacci_sphere

    cands = np.vstack([problem.candidate_directions(48), fibonacci_sphere(n)])
    vals = np.array([problem.objective(u) for u in cands])
    return cands[int(np.argmin(vals))]


def bench_orient(use_slicer: bool, out: list) -> None:
    import trimesh
    from scipy.spatial.transform import Rotation

    from formulations.orient import OrientProblem, rotation_to_up
    from solvers import SolveOptions, get_solver

    names = sorted(p.name for p in MODELS.glob("*.stl"))
    totals: dict[str, float] = {}
    with tempfile.TemporaryDirectory() as tdir:
        td = Path(tdir)
        for fname in names:
            mesh = trimesh.load(MODELS / fname)
            base = OrientProblem(mesh.vertices, mesh.faces)
            poses = {"given": np.eye(3)}
            times = {}
            for solver, objective in (("sampled", "robust"), ("nelder_mead", "robust"), ("sampled", "thesis")):
                t0 = time.perf_counter()
                p = OrientProblem(mesh.vertices, mesh.faces, objective)
                r = get_solver("orient", solver).solve(p, SolveOptions(time_limit_s=10))
                times[f"{solver}/{objective}"] = time.perf_counter() - t0
                poses[f"{solver}/{objective}"] = rotation_to_up(r.solution)
            t0 = time.perf_counter()
            poses["exhaustive"] = rotation_to_up(exhaustive_up(base))
            times["exhaustive"] = time.perf_counter() - t0
            rot = Rotation.random(random_state=11).as_matrix()
            pr = OrientProblem(mesh.vertices @ rot.T, mesh.faces)
            r = get_solver("orient", "sampled").solve(pr, SolveOptions(time_limit_s=10))
            poses["random-input/sampled"] = rotation_to_up(r.solution) @ rot
            for pose, R in poses.items():
                up = R.T @ np.array([0.0, 0.0, 1.0])
                terms = {k: float(v[0]) for k, v in base.terms(up).items()}
                m = mesh.copy()
                M = np.eye(4)
                M[:3, :3] = R
                m.apply_transform(M)
                fil = support_filament_mm(m, td, f"{Path(fname).stem}_{pose.replace('/', '_')}") \
                    if use_slicer else None
                row = {"bench": "orient", "model": fname, "faces": len(mesh.faces), "pose": pose,
                       "support_est_mm3": terms["support_mm3"], "contact_mm2": terms["contact_mm2"],
                       "height_mm": terms["height_mm"], "time_s": times.get(pose),
                       "prusa_support_mm": fil}
                out.append(row)
                if fil is not None:
                    totals[pose] = totals.get(pose, 0.0) + fil
                t = "" if pose not in times else f" time {times[pose]:.3f}s"
                f = "-" if fil is None else f"{fil:.0f}"
                print(f"orient {fname:14s} {pose:20s} support est {terms['support_mm3']:9.0f} mm3 "
                      f"contact {terms['contact_mm2']:7.0f} mm2 prusa support {f:>6s} mm{t}", flush=True)
    if totals:
        print("orient totals (PrusaSlicer support filament, mm): "
              + ", ".join(f"{k} {v:.0f}" for k, v in totals.items()), flush=True)
        out.append({"bench": "orient-totals", **totals})


def main(out_dir: Path | None = None, time_limit_s: float = 20.0, use_slicer: bool = True) -> None:
    out_dir = Path(out_dir or ROOT / "out" / "bench")
    out_dir.mkdir(parents=True, exist_ok=True)
    rows: list = []
    bench_pack(time_limit_s, rows)
    bench_orient(use_slicer, rows)
    (out_dir / "layout.json").write_text(json.dumps(rows, indent=1))
    print(f"wrote {out_dir / 'layout.json'}")


if __name__ == "__main__":
    args = sys.argv[1:]
    tl = 20.0
    if "--time-limit" in args:
        k = args.index("--time-limit")
        tl = float(args[k + 1])
        del args[k:k + 2]
    slicer = "--no-slicer" not in args
    args = [a for a in args if a != "--no-slicer"]
    main(Path(args[0]) if args else None, time_limit_s=tl, use_slicer=slicer)

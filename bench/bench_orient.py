"""Orientation of organic (scanned, no flat face) parts against PrusaSlicer and Tweaker-3.

Three parts, every part scaled to a 40 mm largest extent:

1. ``sphere``: for a few organic meshes, the objective against PrusaSlicer 2.5's support
   filament over a Fibonacci sphere of up directions (``--directions``, default 24): the
   previous robust objective (every column down to the bed, ``min_contact_mm2`` of flat contact
   required), ``robust`` as it was with 60 mm of column per mm^2 of landing on the part, the
   current ``robust`` (columns land on the part, interface and landing costs derived from the
   slicer's settings, footing) and ``support_area`` (sliced). ``--sphere all|NAME,...`` picks the
   meshes (default: three of critter, moai, armadillo, bunny). Spearman's rank correlation per
   mesh and a scatter plot ``orient_sphere.png`` in the output folder (objective / its median vs
   support filament).
2. ``choice``: the support filament of the pose each method chooses: ``sampled`` with the
   previous robust objective, with ``robust`` with landing 60 mm, with ``robust``, with
   ``support_area``, and Tweaker-3's ``-x``
   mode when a checkout of it is found (``TWEAKER3_DIR`` or ``--tweaker DIR``, the folder
   holding ``Tweaker.py``; it is run as a separate program, never imported). Ratios against
   Tweaker-3 per part and for the totals: of every part, of the meshes the costs were checked on
   while they were chosen (:data:`TUNED`) and of the others (held out).
3. ``time``: the orient solve (``sampled``) of the 31k-face cup and of every mesh with at least
   20k faces, wall and CPU seconds (target < 1 s at 30k faces).

Meshes: ``tests/data/organic/*.stl`` (generated), the moai scan of ``/work/shared/data/models``
when present, and every STL in ``--scans DIR`` / ``ORGANIC_SCANS`` (e.g. the tue-alga
``dataset/a.S0`` scans). PrusaSlicer: ``--support-material --support-material-threshold 45``,
0.2 mm layers, no infill or solid layers (the support does not depend on them; it halves the
slicing time); support filament = extrusion under ``;TYPE:Support material`` and its interface.

Run: ``PYTHONPATH=$PWD python bench/bench_orient.py [OUT_DIR] [--quick] [--directions N]
[--scans DIR] [--tweaker DIR] [--no-slicer] [--cache DIR] [--sphere all|NAME,NAME]``.
PrusaSlicer's support filament and Tweaker-3's choices are cached by a hash of the posed STL and
the options (default ``$TMPDIR/hybridfab-orient-cache``; ``--cache ""`` turns it off).
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
ORGANIC = ROOT / "tests" / "data" / "organic"
SHARED = Path("/work/shared/data/models")
CUP = ROOT / "tests" / "data" / "layout" / "cup1.stl"
SIZE_MM = 40.0
PRUSA_OPTS = ["--support-material", "--support-material-threshold", "45", "--layer-height", "0.2",
              "--fill-density", "0%", "--perimeters", "1", "--top-solid-layers", "0",
              "--bottom-solid-layers", "0", "--skirts", "0", "--bed-shape", "0x0,250x0,250x210,0x210"]


# -- meshes and measurements -----------------------------------------------------------------------
def organic_meshes(scans: Path | None) -> dict[str, object]:
    import trimesh

    paths = sorted(ORGANIC.glob("*.stl"))
    if (SHARED / "moai.stl").is_file():
        paths.append(SHARED / "moai.stl")
    if scans is not None:
        paths += sorted(Path(scans).glob("*.stl"))
    out = {}
    for p in paths:
        m = trimesh.load(p, force="mesh")
        m.apply_scale(SIZE_MM / float(np.max(m.extents)))
        m.apply_translation(-m.bounds[0])
        out[p.stem] = m
    return out


def posed(mesh, up):
    from formulations.orient import rotation_to_up

    m = mesh.copy()
    M = np.eye(4)
    M[:3, :3] = rotation_to_up(up)
    m.apply_transform(M)
    return m


def support_filament_mm(gcode: Path) -> dict[str, float]:
    """Filament extruded under ``;TYPE:Support material`` (``support_mm``, interface included)
    and under ``;TYPE:Support material interface`` alone (``interface_mm``), mm."""
    from hybridfab.gcode.parser import parse_file

    g = parse_file(gcode)
    by = g.extruded_by(part=False)
    return {"support_mm": g.support_filament_mm(),
            "interface_mm": float(sum(v for (_, label), v in by.items()
                                      if label and label.lower() == "support material interface"))}


#: PrusaSlicer's and Tweaker-3's answers, keyed by a hash of the posed STL and the options: the
#: bench slices the same poses again and again (``ORIENT_CACHE`` or ``--cache DIR``; ``--cache ""``
#: turns it off)
CACHE_DIR: Path | None = Path(tempfile.gettempdir()) / "hybridfab-orient-cache"


def _cache_key(kind: str, stl: Path, *opts: str) -> str:
    h = hashlib.sha256(kind.encode())
    h.update("\0".join(opts).encode())
    h.update(stl.read_bytes())
    return h.hexdigest()[:32]


def _cache_get(key: str):
    if CACHE_DIR is None:
        return None
    f = CACHE_DIR / f"{key}.json"
    return json.loads(f.read_text()) if f.is_file() else None


def _cache_put(key: str, value) -> None:
    if CACHE_DIR is not None:
        CACHE_DIR.mkdir(parents=True, exist_ok=True)
        (CACHE_DIR / f"{key}.json").write_text(json.dumps(value))


def prusa_support(mesh, up, td: Path, tag: str) -> float | None:
    """PrusaSlicer's support filament (mm) for the mesh with ``up`` turned to +Z, or None."""
    d = prusa_support_detail(mesh, up, td, tag)
    return None if d is None else d["support_mm"]


def prusa_support_detail(mesh, up, td: Path, tag: str) -> dict | None:
    """:func:`support_filament_mm` of PrusaSlicer's G-code for the mesh with ``up`` turned to +Z
    (``interface_mm`` may be missing from an older cache entry), or None."""
    stl, gcode = td / f"{tag}.stl", td / f"{tag}.gcode"
    posed(mesh, up).export(stl)
    key = _cache_key("prusa-support", stl, *PRUSA_OPTS)
    hit = _cache_get(key)
    if hit is not None:
        stl.unlink()
        return hit
    try:
        r = subprocess.run(["prusa-slicer", "--export-gcode", *PRUSA_OPTS, "-o", str(gcode), str(stl)],
                           capture_output=True, text=True, timeout=900)
    except subprocess.TimeoutExpired:
        return None
    if r.returncode != 0 or not gcode.is_file():
        print(f"  prusa-slicer failed on {tag}: {r.stderr.strip()[-200:]}", file=sys.stderr)
        return None
    v = support_filament_mm(gcode)
    gcode.unlink()
    stl.unlink()
    _cache_put(key, v)
    return v


def tweaker_up(tweaker: Path, mesh, td: Path, tag: str) -> np.ndarray | None:
    """Tweaker-3's ``-x`` choice: the input frame's direction it turns to +Z."""
    stl = td / f"{tag}_tw.stl"
    mesh.export(stl)
    key = _cache_key("tweaker-x", stl, str(tweaker.resolve()))
    hit = _cache_get(key)
    if hit is not None:
        return np.array(hit["up"])
    r = subprocess.run([sys.executable, "Tweaker.py", "-i", str(stl), "-x", "-r"], cwd=tweaker,
                       capture_output=True, text=True, timeout=900)
    m = re.search(r"Tweaked Z-axis:\s*\[([^\]]*)\]", r.stdout)
    if m is None:
        print(f"  Tweaker-3 gave no result for {tag}: {r.stderr.strip()[-200:]}", file=sys.stderr)
        return None
    up = [float(s) for s in m.group(1).replace(",", " ").split()]
    _cache_put(key, {"up": up})
    return np.array(up)


def previous_robust(problem, up) -> float:
    """The robust objective before support landed on the part: every column to the bed, and
    ``contact_required_mm2`` of flat contact (not footing) required."""
    t = problem.terms(np.asarray(up, float).reshape(1, 3), landed=False)
    req = problem.contact_required_mm2
    deficit = max(req - float(t["contact_mm2"][0]), 0.0) / req if req > 0 else 0.0
    big = problem.total_area_mm2 * problem.size_mm
    return float(t["robust_support_mm3"][0] + big * deficit
                 + 2e-3 * problem.total_area_mm2 * float(t["height_mm"][0]))


def landing_60(problem, up) -> float:
    """``robust`` as it was with 60 mm of column per mm^2 of landing (a value fitted to a G-code
    measure that counted every de-retraction inside the support as support filament)."""
    from formulations.orient.problem import INTERFACE_MM

    t = problem.terms(np.asarray(up, float).reshape(1, 3), full=False)
    support = t["landed_support_mm3"] + INTERFACE_MM * t["overhang_proj_mm2"] + 60.0 * t["on_part_mm2"]
    return float(problem._with_footing(t, support)[0])


#: the meshes the support costs were checked on while they were chosen (the rest is held out):
#: every other one of the 11 scans in name order, and the three generated meshes
TUNED = ("armadillo", "bunny", "cat", "dino2", "goathead", "spot", "critter", "lumpy", "mushroom")


def solve_up(mesh, objective) -> tuple[np.ndarray, float, float]:
    from formulations.orient import OrientProblem
    from solvers import SolveOptions, get_solver

    w, c = time.perf_counter(), time.process_time()
    p = OrientProblem(mesh.vertices, mesh.faces, objective)
    r = get_solver("orient", "sampled").solve(p, SolveOptions(time_limit_s=60))
    return np.asarray(r.solution, float), time.perf_counter() - w, time.process_time() - c


# -- 1. the sphere ---------------------------------------------------------------------------------
def bench_sphere(meshes: dict, n_dirs: int, use_slicer: bool, out_dir: Path, rows: list,
                 names: list[str] | None = None) -> None:
    from scipy.stats import spearmanr

    from formulations.orient import OrientProblem, fibonacci_sphere
    from formulations.orient.problem import INTERFACE_MM, LANDING_MM

    if names is None:
        names = [n for n in ("critter", "moai", "armadillo", "bunny") if n in meshes][:3]
    names = [n for n in names if n in meshes]
    if not use_slicer or not names:
        print("sphere: skipped (no prusa-slicer or no mesh)")
        return
    series = {}
    with tempfile.TemporaryDirectory() as tdir:
        for name in names:
            mesh = meshes[name]
            p = OrientProblem(mesh.vertices, mesh.faces)
            ps = OrientProblem(mesh.vertices, mesh.faces, "support_area")
            U = fibonacci_sphere(n_dirs)
            y = np.array([prusa_support(mesh, u, Path(tdir), f"{name}_{i}") for i, u in enumerate(U)],
                         dtype=float)
            objs = {"previous robust": np.array([previous_robust(p, u) for u in U]),
                    "robust, landing 60": np.array([landing_60(p, u) for u in U]),
                    "robust": p.evaluate_many(U), "support_area": ps.evaluate_many(U)}
            # the support estimates alone (no contact / footing penalty, no height term)
            t = p.terms(U)
            sl = [p.sliced_terms(u) for u in U]
            ests = {"previous robust": t["robust_support_mm3"],
                    "robust, landing 60": p._landed_cost(t) + (60.0 - LANDING_MM) * t["on_part_mm2"],
                    "robust": p._landed_cost(t),
                    "support_area": np.array([d["sliced_support_mm3"] + INTERFACE_MM * d["sliced_overhang_mm2"]
                                              + LANDING_MM * d["sliced_on_part_mm2"] for d in sl])}
            ok = np.isfinite(y)
            rho = {k: float(spearmanr(v[ok], y[ok])[0]) for k, v in objs.items()}
            rho_est = {k: float(spearmanr(v[ok], y[ok])[0]) for k, v in ests.items()}
            at_min = {k: float(y[ok][np.argmin(v[ok])]) for k, v in objs.items()}
            series[name] = (y, objs, ests)
            print(f"sphere {name:10s} {n_dirs} directions: PrusaSlicer support {np.nanmin(y):.0f}.."
                  f"{np.nanmax(y):.0f} mm; Spearman rho objective "
                  + ", ".join(f"{k} {v:+.2f}" for k, v in rho.items())
                  + "; support estimate alone " + ", ".join(f"{k} {v:+.2f}" for k, v in rho_est.items())
                  + "; PrusaSlicer at each objective's best direction: "
                  + ", ".join(f"{k} {v:.0f}" for k, v in at_min.items()), flush=True)
            rows.append({"bench": "orient-sphere", "mesh": name, "directions": n_dirs,
                         "ups": U.tolist(), "prusa_support_mm": y.tolist(), "rho": rho,
                         "rho_estimate": rho_est,
                         "prusa_at_objective_min": at_min,
                         "objectives": {k: v.tolist() for k, v in objs.items()}})
    plot_sphere(series, out_dir / "orient_sphere.png")


def plot_sphere(series: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, len(series), figsize=(5 * len(series), 8.4), squeeze=False)
    marks = {"previous robust": ("x", "tab:red"), "robust, landing 60": ("s", "tab:orange"),
             "robust": ("o", "tab:blue"),
             "support_area": ("^", "tab:green")}
    for col, (name, (y, objs, ests)) in enumerate(series.items()):
        for row, (what, vals) in enumerate((("objective", objs), ("support estimate", ests))):
            ax = axes[row][col]
            for k, v in vals.items():
                # the penalty of a missing contact / footing is off the chart: clip at 5 x the median
                med = float(np.median(v))
                x = np.minimum(v / med, 5.0) if med > 0 else v
                m, c = marks[k]
                ax.scatter(x, y, marker=m, color=c, s=18, alpha=0.7, label=k)
            ax.set_title(f"{name}: {what} vs PrusaSlicer support", fontsize=10)
            ax.set_xlabel(f"{what} / its median (clipped at 5)")
            ax.set_ylabel("PrusaSlicer support filament (mm)")
            ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    print(f"wrote {path}")


# -- 2. the choices --------------------------------------------------------------------------------
def bench_choice(meshes: dict, tweaker: Path | None, use_slicer: bool, rows: list) -> None:
    methods = ["previous robust", "robust, landing 60", "robust", "support_area"]
    methods += ["tweaker-3 -x"] if tweaker else []
    sup_by: dict[str, dict] = {}
    with tempfile.TemporaryDirectory() as tdir:
        td = Path(tdir)
        for name, mesh in meshes.items():
            ups = {"previous robust": solve_up(mesh, previous_robust)[0],
                   "robust, landing 60": solve_up(mesh, landing_60)[0],
                   "robust": solve_up(mesh, "robust")[0], "support_area": solve_up(mesh, "support_area")[0]}
            if tweaker:
                u = tweaker_up(tweaker, mesh, td, name)
                if u is not None:
                    ups["tweaker-3 -x"] = u
            sup = {k: (prusa_support(mesh, u, td, f"{name}_{i}") if use_slicer else None)
                   for i, (k, u) in enumerate(ups.items())}
            sup_by[name] = sup
            ref = sup.get("tweaker-3 -x")
            print(f"choice {name:12s} " + "  ".join(
                f"{k} {'-' if v is None else f'{v:.0f}'}" for k, v in sup.items())
                + ("" if not ref else "  (ratio to Tweaker-3: " + ", ".join(
                    f"{k} {v / ref:.2f}" for k, v in sup.items() if v is not None and k != "tweaker-3 -x") + ")"),
                flush=True)
            rows.append({"bench": "orient-choice", "mesh": name, "faces": len(mesh.faces),
                         "tuned": name in TUNED,
                         "ups": {k: list(map(float, u)) for k, u in ups.items()}, "prusa_support_mm": sup})
    if not use_slicer:
        return
    groups = {"all": list(sup_by), "tuned": [n for n in sup_by if n in TUNED],
              "held out": [n for n in sup_by if n not in TUNED]}
    for group, names in groups.items():
        if not names:
            continue
        # a part counts in a total only when every method has a measure for it
        names = [n for n in names if all(sup_by[n].get(m) is not None for m in methods)]
        totals = {m: sum(sup_by[n][m] for n in names) for m in methods}
        ref = totals.get("tweaker-3 -x")
        parts = []
        for m in methods:
            txt = f"{m} {totals[m]:.0f}"
            if ref and m != "tweaker-3 -x":
                worst = max((sup_by[n][m] / sup_by[n]["tweaker-3 -x"], n) for n in names)
                txt += f" ({totals[m] / ref:.3f}x Tweaker-3, worst part {worst[0]:.2f}x on {worst[1]})"
            parts.append(txt)
        print(f"choice totals, {group} ({len(names)} parts; PrusaSlicer support filament, mm): "
              + ", ".join(parts), flush=True)
        rows.append({"bench": "orient-choice-totals", "group": group, "parts": names, **totals})


# -- 3. time ---------------------------------------------------------------------------------------
def bench_time(meshes: dict, rows: list) -> None:
    import trimesh

    solve_up(trimesh.creation.icosphere(subdivisions=2, radius=10.0), "robust")   # warm-up
    big = {"cup1": trimesh.load(CUP)} if CUP.is_file() else {}
    big.update({k: m for k, m in meshes.items() if len(m.faces) >= 20_000})
    for name, mesh in big.items():
        for objective in ("robust", "support_area"):
            _, wall, cpu = solve_up(mesh, objective)
            print(f"time {name:12s} {len(mesh.faces):6d} faces {objective:12s} wall {wall:6.2f} s "
                  f"cpu {cpu:6.2f} s", flush=True)
            rows.append({"bench": "orient-time", "mesh": name, "faces": len(mesh.faces),
                         "objective": objective, "wall_s": wall, "cpu_s": cpu})


def main(out_dir: Path | None = None, quick: bool | None = None, n_dirs: int | None = None,
         scans: str | None = None, tweaker: str | None = None, use_slicer: bool = True,
         cache: str | None = None, sphere: str | None = None) -> None:
    global CACHE_DIR
    cache = os.environ.get("ORIENT_CACHE") if cache is None else cache
    if cache is not None:
        CACHE_DIR = Path(cache) if cache else None
    out_dir = Path(out_dir or ROOT / "out" / "bench")
    out_dir.mkdir(parents=True, exist_ok=True)
    quick = bool(os.environ.get("HYBRIDFAB_BENCH_QUICK")) if quick is None else quick
    n_dirs = n_dirs or (8 if quick else 24)
    scans = scans or os.environ.get("ORGANIC_SCANS")
    tw = Path(tweaker or os.environ.get("TWEAKER3_DIR", "")) if (tweaker or os.environ.get("TWEAKER3_DIR")) else None
    if tw is not None and not (tw / "Tweaker.py").is_file():
        print(f"no Tweaker.py in {tw}: Tweaker-3 left out", file=sys.stderr)
        tw = None
    use_slicer = use_slicer and shutil.which("prusa-slicer") is not None
    if not use_slicer:
        print("prusa-slicer not on the PATH: no support filament measured", file=sys.stderr)
    meshes = organic_meshes(Path(scans) if scans else None)
    rows: list = []
    bench_time(meshes, rows)
    names = None if not sphere else (list(meshes) if sphere == "all" else sphere.split(","))
    bench_sphere(meshes, n_dirs, use_slicer, out_dir, rows, names)
    bench_choice(meshes, tw, use_slicer, rows)
    (out_dir / "orient.json").write_text(json.dumps(rows, indent=1))
    print(f"wrote {out_dir / 'orient.json'}")


if __name__ == "__main__":
    args = sys.argv[1:]
    opts: dict = {}
    for flag, key in (("--directions", "n_dirs"), ("--scans", "scans"), ("--tweaker", "tweaker"),
                      ("--cache", "cache"), ("--sphere", "sphere")):
        if flag in args:
            k = args.index(flag)
            opts[key] = args[k + 1]
            del args[k:k + 2]
    if "n_dirs" in opts:
        opts["n_dirs"] = int(opts["n_dirs"])
    quick = "--quick" in args
    slicer = "--no-slicer" not in args
    args = [a for a in args if a not in ("--quick", "--no-slicer")]
    main(Path(args[0]) if args else None, quick=quick or None, use_slicer=slicer, **opts)

"""Benchmark of the heuristic TSP solvers (two_opt, ga, routing, lkh) and of
``formulations.tsp.fast.shortest_tour``.

Three parts, each row straight from a Result (plus gap and memory):
1. TSPLIB instances (51..1,655 cities, known optima from tests/data/tsplib/OPTIMA.md).
2. Random 8-24-point instances: shortest_tour (time per call, gap to the exact optimum from
   Held-Karp for n <= 16, from the exact ``dfj`` solver beyond).
3. 5,000- and 20,000-point open paths sampled along the edges of a drawn image (OpenCV
   drawing -> Canny edges): two_opt against lkh given a long budget (the reference).

Run: ``PYTHONPATH=$PWD python bench/bench_tsp_heuristics.py [out_dir] [--quick]
[--only=small,tsplib,large]`` (the full run takes about 25 min on a loaded 2-core machine,
mostly the lkh reference on the large paths).
Writes ``tsp_heuristics.json`` and ``tsp_heuristics.md`` under out_dir.
"""

from __future__ import annotations

import json
import sys
import time
import tracemalloc
from pathlib import Path

import numpy as np

from formulations.tsp import TourProblem, fast
from formulations.tsp.tsplib import read_tsplib
from solvers import SolveOptions, get_solver, is_available

DATA = Path(__file__).resolve().parents[1] / "tests" / "data" / "tsplib"
TSPLIB = ["eil51", "berlin52", "pr76", "kroB100", "lin105", "ch130", "d198", "lin318", "pr439",
          "u724", "vm1084", "d1655"]
# (solver, time limit s, largest n it is run on)
TSPLIB_SOLVERS = [("two_opt", 2.0, 10**9), ("routing", 10.0, 1100), ("ga", 10.0, 130),
                  ("lkh", 60.0, 10**9)]


def _run(name, problem, opts):
    tracemalloc.start()
    res = get_solver("tsp", name).solve(problem, opts)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    return res, peak / 2**20


def _row(part, instance, n, res, ref, mem_mb, **more):
    gap = None if res.objective is None or not ref else res.objective / ref - 1
    return {"part": part, "instance": instance, "n": n, "solver": res.solver,
            "status": res.status.value, "objective": res.objective, "reference": ref,
            "gap": gap, "wall_time_s": res.wall_time_s, "stop_reason": res.stop_reason,
            "peak_python_mb": mem_mb, **more}


def bench_tsplib(rows, quick):
    for inst in TSPLIB[:4] if quick else TSPLIB:
        p = read_tsplib(DATA / f"{inst}.tsp")
        for name, limit, nmax in TSPLIB_SOLVERS:
            if p.n > nmax or not is_available("tsp", name):
                continue
            backend = {"runs": 1} if name == "lkh" else {}
            res, mem = _run(name, p, SolveOptions(time_limit_s=limit / (4 if quick else 1), backend=backend))
            rows.append(_row("tsplib", inst, p.n, res, p.optimum, mem))
            print(f"  {inst:9s} {name:8s} {res.status.value:9s} obj {res.objective}  "
                  f"gap {_pct(rows[-1]['gap'])}  {res.wall_time_s:.2f}s", flush=True)


def bench_small(rows, quick):
    rng = np.random.default_rng(2024)
    fast.warm_up()
    reps = 10 if quick else 40
    for n in (8, 12, 16, 20, 24):
        gaps, times = [], []
        for _ in range(reps):
            pts = rng.random((n, 2)) * 100
            D = np.sqrt(((pts[:, None] - pts[None]) ** 2).sum(-1))
            t0 = time.perf_counter()
            _, length = fast.shortest_tour(D)
            times.append(time.perf_counter() - t0)
            if n <= 16:
                order = fast._held_karp(np.ascontiguousarray(D[1:, 1:]), D[0, 1:].copy(), D[1:, 0].copy())
                opt = fast.tour_length(D, np.r_[0, order + 1])
            else:
                r = get_solver("tsp", "dfj").solve(TourProblem(points=pts), SolveOptions(time_limit_s=30))
                opt = r.bound if r.status.value == "optimal" else None
            if opt:
                gaps.append(length / opt - 1)
        rows.append({"part": "small", "instance": f"random{n}", "n": n, "solver": "fast.shortest_tour",
                     "status": "feasible", "instances": reps,
                     "mean_time_ms": 1e3 * float(np.mean(times)),
                     "median_time_ms": 1e3 * float(np.median(times)),
                     "p95_time_ms": 1e3 * float(np.percentile(times, 95)),
                     "gap": float(np.mean(gaps)) if gaps else None,
                     "max_gap": float(np.max(gaps)) if gaps else None,
                     "exact": n <= fast.EXACT_MAX_N})
        print(f"  random{n:<3d} shortest_tour mean {rows[-1]['mean_time_ms']:.3f} ms  "
              f"median {rows[-1]['median_time_ms']:.3f} ms  "
              f"p95 {rows[-1]['p95_time_ms']:.3f} ms  mean gap {_pct(rows[-1]['gap'])}  "
              f"max gap {_pct(rows[-1]['max_gap'])}", flush=True)


def drawing_points(n: int, seed: int = 0) -> np.ndarray:
    """n points (mm) on the edges of a synthetic drawing: circles, polylines and text."""
    import cv2

    rng = np.random.default_rng(seed)
    img = np.zeros((2400, 2400), np.uint8)
    for _ in range(40):
        c = tuple(int(v) for v in rng.integers(100, 2300, 2))
        cv2.circle(img, c, int(rng.integers(20, 300)), 255, int(rng.integers(2, 12)))
    for _ in range(25):
        poly = rng.integers(50, 2350, (int(rng.integers(3, 8)), 1, 2)).astype(np.int32)
        cv2.polylines(img, [poly], bool(rng.integers(0, 2)), 255, int(rng.integers(2, 10)))
    for k, word in enumerate(["hybridfab", "additive", "subtractive", "5-axis"]):
        cv2.putText(img, word, (80, 500 + 520 * k), cv2.FONT_HERSHEY_SIMPLEX, 7, 255, 14)
    ys, xs = np.nonzero(cv2.Canny(img, 50, 150))
    pick = rng.choice(xs.size, size=n, replace=xs.size < n)
    pts = np.c_[xs[pick], 2400 - ys[pick]].astype(float) * 0.1  # 0.1 mm pixels
    return pts + rng.uniform(-0.02, 0.02, pts.shape)  # no exact duplicates


def bench_large(rows, quick):
    sizes = (5000,) if quick else (5000, 20000)
    for n in sizes:
        p = TourProblem(points=drawing_points(n), closed=False, name=f"drawing{n}")
        ref = None
        if is_available("tsp", "lkh"):
            # LKH's TIME_LIMIT is CPU time after preprocessing; the wall budget leaves room
            # for a loaded machine
            cpu = 20 if quick else (60 if n <= 5000 else 120)
            res, mem = _run("lkh", p, SolveOptions(
                time_limit_s=6 * cpu, backend={"runs": 1, "max_trials": 10**6,
                                               "params": {"TIME_LIMIT": cpu, "TOTAL_TIME_LIMIT": 2 * cpu}}))
            ref = res.objective
            rows.append(_row("large", p.name, n, res, ref, mem))
            print(f"  {p.name:11s} lkh      obj {res.objective}  {res.wall_time_s:.1f}s  (reference)", flush=True)
        lim = 20.0 if n <= 5000 else 60.0
        res, mem = _run("two_opt", p, SolveOptions(time_limit_s=lim / (4 if quick else 1) - 0.5))
        rows.append(_row("large", p.name, n, res, ref, mem, kicks=res.extra.get("kicks")))
        first = res.history[0] if res.history else (None, None)
        print(f"  {p.name:11s} two_opt  obj {res.objective}  gap to lkh {_pct(rows[-1]['gap'])}  "
              f"{res.wall_time_s:.1f}s  peak python mem {mem:.1f} MB  "
              f"(after 2-opt+Or-opt: {first[1]:.6g} at {first[0]:.2f}s)", flush=True)


def _pct(x):
    return "-" if x is None else f"{100 * x:.2f}%"


def _markdown(rows) -> str:
    out = ["# Heuristic TSP solvers", "",
           "## TSPLIB (gap to the known optimum) and large open paths (gap to lkh)", "",
           "| part | instance | n | solver | status | objective | reference | gap | time s |",
           "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        if r["part"] == "small":
            continue
        obj = "-" if r["objective"] is None else f"{r['objective']:.6g}"
        ref = "-" if not r["reference"] else f"{r['reference']:.6g}"
        out.append(f"| {r['part']} | {r['instance']} | {r['n']} | {r['solver']} | {r['status']} | {obj} | "
                   f"{ref} | {_pct(r['gap'])} | {r['wall_time_s']:.2f} |")
    out += ["", "## fast.shortest_tour on random instances (gap to the exact optimum)", "",
            "| n | instances | exact DP | mean ms | median ms | p95 ms | mean gap | max gap |",
            "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        if r["part"] == "small":
            out.append(f"| {r['n']} | {r['instances']} | {r['exact']} | {r['mean_time_ms']:.3f} | "
                       f"{r.get('median_time_ms', float('nan')):.3f} | "
                       f"{r['p95_time_ms']:.3f} | {_pct(r['gap'])} | {_pct(r['max_gap'])} |")
    return "\n".join(out) + "\n"


def main(out_dir: Path, quick: bool = False, parts=("small", "tsplib", "large")) -> None:
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    rows: list[dict] = []
    if "small" in parts:
        print("fast.shortest_tour, random instances:")
        bench_small(rows, quick)
    if "tsplib" in parts:
        print("TSPLIB:")
        bench_tsplib(rows, quick)
    if "large" in parts:
        print("large open paths (drawing edges):")
        bench_large(rows, quick)
    (out_dir / "tsp_heuristics.json").write_text(json.dumps(rows, indent=1))
    md = _markdown(rows)
    (out_dir / "tsp_heuristics.md").write_text(md)
    print(md)


if __name__ == "__main__":
    args = [a for a in sys.argv[1:] if not a.startswith("--")]
    only = [a[len("--only="):] for a in sys.argv[1:] if a.startswith("--only=")]
    main(Path(args[0]) if args else Path("out/bench"), quick="--quick" in sys.argv,
         parts=tuple(only[0].split(",")) if only else ("small", "tsplib", "large"))

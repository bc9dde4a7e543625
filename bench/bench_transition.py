"""Transition models on a reference random set of typical transitions
(:func:`random_set`: travel on a 200 x 200 bed with a small hop and 1-3 corners): T/STOP per method, TOPPRA
CPU time, SOCP agreement, and the vectorised ``stop`` throughput.

    PYTHONPATH=$PWD python bench/bench_transition.py [OUT_DIR]
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np

from formulations.transition import (
    TransitionProblem,
    lift_travel_time_batch,
    stop_time_batch,
    transition_waypoints,
)
from solvers import SolveOptions, get_solver

VMAX = (300.0, 300.0, 12.0, 120.0)
AMAX = (3000.0, 3000.0, 200.0, 1250.0)
DELTAS = (0.013, 0.05, 0.5, 2.0)


def random_set(n: int = 200, seed: int = 0) -> list[np.ndarray]:
    """Waypoints: start on a 200 x 200 bed at z 10, hop 0.4 mm, 1-3 corners turning 20-150°,
    XY length 50-200 mm."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        k = int(rng.integers(1, 4))
        lengths = rng.dirichlet(np.ones(k + 1)) * rng.uniform(50, 200)
        heading = rng.uniform(0, 2 * np.pi)
        p = rng.uniform(0, 200, 2)
        pts = [p]
        for i, L in enumerate(lengths):
            if i:
                heading += np.radians(rng.uniform(20, 150)) * rng.choice([-1, 1])
            p = p + L * np.array([np.cos(heading), np.sin(heading)])
            pts.append(p)
        pts = np.array(pts)
        out.append(transition_waypoints([*pts[0], 10.0], [*pts[-1], 10.0], 10.4, via=pts[1:-1]))
    return out


def problem(w, delta=0.0) -> TransitionProblem:
    return TransitionProblem(w, VMAX, AMAX, deviation_mm=delta, z_safe_mm=10.4, retract_mm=0.8,
                             retract_speed_mm_s=35.0)


def _solve(name, p):
    return get_solver("transition", name).solve(p, SolveOptions(time_limit_s=30))


def main(out_dir: Path) -> None:
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    ws = random_set()
    stop = np.array([_solve("stop", problem(w)).objective for w in ws])
    rows = {}
    cf = np.array([_solve("closed_form", problem(w)).extra["claimed_duration_s"] for w in ws])
    rows["closed_form (claimed; infeasible at corners)"] = cf
    rows["stop"] = stop
    cpu, failures = {}, []
    for d in DELTAS:
        ts, ms = [], []
        for w in ws:
            t0 = time.process_time()
            r = _solve("toppra", problem(w, d))
            ms.append(1e3 * (time.process_time() - t0))
            if not r.status.has_solution:
                failures.append((d, r.extra.get("violations")))
            ts.append(r.objective if r.status.has_solution else np.nan)
        rows[f"toppra δ={d}"] = np.array(ts)
        cpu[d] = np.array(ms)
    socp, socp_ms = [], []
    for w in ws:
        t0 = time.process_time()
        r = _solve("socp", problem(w, 0.5))
        socp_ms.append(1e3 * (time.process_time() - t0))
        socp.append(r.objective if r.status.has_solution else np.nan)
    rows["socp δ=0.5"] = np.array(socp)
    tp05 = rows["toppra δ=0.5"]
    agree = np.nanmax(np.abs(np.array(socp) - tp05) / tp05)

    # throughput of the vectorised stop model
    rng = np.random.default_rng(0)
    B = 200_000
    w6 = rng.uniform(0, 200, (B, 6, 3))
    s, e = rng.uniform(0, 200, (B, 3)), rng.uniform(0, 200, (B, 3))
    best_poly = best_lift = np.inf
    for _ in range(5):   # best of 5: the machine is shared, the slowest runs measure the others
        t0 = time.perf_counter()
        stop_time_batch(w6, VMAX[:3], AMAX[:3], 150.0, 1500.0)
        best_poly = min(best_poly, time.perf_counter() - t0)
        t0 = time.perf_counter()
        lift_travel_time_batch(s, e, 20.0, VMAX[:3], AMAX[:3], 150.0, 1500.0)
        best_lift = min(best_lift, time.perf_counter() - t0)
    rate_poly, rate_lift = B / best_poly, B / best_lift

    lines = ["| method | mean T [s] | T/STOP mean | min | max | cpu ms median / p90 |", "|---|---|---|---|---|---|"]
    report = {"n": len(ws), "seed": 0, "methods": {}}
    for name, t in rows.items():
        r = t / stop
        c = ""
        if name.startswith("toppra"):
            d = float(name.split("=")[1])
            c = f"{np.median(cpu[d]):.1f} / {np.percentile(cpu[d], 90):.1f}"
        elif name.startswith("socp"):
            c = f"{np.median(socp_ms):.1f} / {np.percentile(socp_ms, 90):.1f}"
        lines.append(f"| {name} | {np.nanmean(t):.4f} | {np.nanmean(r):.4f} | {np.nanmin(r):.4f} | "
                     f"{np.nanmax(r):.4f} | {c} |")
        report["methods"][name] = {"mean_s": float(np.nanmean(t)), "ratio_mean": float(np.nanmean(r)),
                                   "ratio_min": float(np.nanmin(r)), "ratio_max": float(np.nanmax(r))}
    lines.append("")
    lines.append(f"toppra without a feasible answer: {len(failures)} {failures[:3]}")
    lines.append(f"socp vs toppra at δ=0.5: max relative difference {agree:.2e}")
    lines.append(f"stop throughput: {rate_poly:,.0f} transitions/s (6-point polylines), "
                 f"{rate_lift:,.0f} transitions/s (lift-travel-lower)")
    report.update(socp_toppra_max_rel_diff=float(agree), toppra_failures=len(failures), stop_rate_polyline_per_s=rate_poly,
                  stop_rate_lift_per_s=rate_lift,
                  toppra_cpu_ms_median={str(d): float(np.median(v)) for d, v in cpu.items()})
    text = "\n".join(lines)
    print(text)
    (out_dir / "transition.md").write_text(text + "\n")
    (out_dir / "transition.json").write_text(json.dumps(report, indent=1))


if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else Path("out/bench"))

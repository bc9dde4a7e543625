"""Exact TSP solvers against the issue-2 targets: ``dfj`` or ``circuit`` proves eil51 and
berlin52 optimal in < 5 s each and every TSPLIB instance up to 100 cities in < 60 s; MTZ's
honest bound and gap under a time limit; small random instances (8-24 points).

    PYTHONPATH=$PWD python bench/bench_tsp_exact.py [OUT_DIR]

Writes OUT_DIR/tsp_exact.{json,md,png} and appends to OUT_DIR/results.jsonl (harness rows).
"""

from __future__ import annotations

import sys
from pathlib import Path

from hybridfab.benchmarks.harness import run_benchmark, write_reports
from hybridfab.benchmarks.tsp import load_instance

DATA = Path(__file__).resolve().parents[1] / "tests" / "data" / "tsplib"
TARGETS_S = {"eil51": 5.0, "berlin52": 5.0, "pr76": 60.0, "kroB100": 60.0}
LIMIT_S = 60.0


def main(out_dir: Path) -> None:
    out_dir = Path(out_dir)
    tsplib = [load_instance(str(DATA / f"{name}.tsp")) for name in TARGETS_S]
    rows = run_benchmark("tsp", tsplib, ["dfj", "circuit"], time_limit_s=LIMIT_S, on_run=_print)
    rows += run_benchmark("tsp", tsplib, ["mtz"], time_limit_s=30.0, on_run=_print)
    small = [load_instance(f"random:{n}:{s}") for n in (8, 16, 24) for s in (0, 1)]
    rows += run_benchmark("tsp", small, ["dfj", "circuit", "mtz"], time_limit_s=10.0, on_run=_print)
    write_reports("tsp", rows, out_dir, title="Exact TSP solvers (dfj, circuit, mtz)", name="tsp_exact")
    lines = ["", "targets: proven optimal within the time"]
    for name, limit in TARGETS_S.items():
        best = [r for r in rows if r["instance"] == name and r["status"] == "optimal"
                and r["objective"] == r["known_optimum"]]
        fastest = min(best, key=lambda r: r["wall_time_s"]) if best else None
        verdict = ("PASS" if fastest and fastest["wall_time_s"] < limit else "FAIL")
        what = f"{fastest['solver']} {fastest['wall_time_s']:.2f} s" if fastest else "not proven"
        lines.append(f"  {name:<9} < {limit:>4.0f} s: {verdict}  ({what})")
    for r in rows:
        if r["solver"] == "mtz" and r["known_optimum"]:
            lines.append(f"  mtz {r['instance']}: {r['status']} ({r['stop_reason']}) objective {r['objective']} "
                         f"bound {r['bound']} gap {100 * (r['gap'] or 0):.1f} % in {r['wall_time_s']:.1f} s")
    small_rows = [r for r in rows if r["instance"].startswith("random")]
    for solver in ("dfj", "circuit", "mtz"):
        ts = [r["wall_time_s"] for r in small_rows if r["solver"] == solver]
        ok = sum(r["status"] == "optimal" for r in small_rows if r["solver"] == solver)
        lines.append(f"  random 8-24 points, {solver}: {ok}/{len(ts)} proven, max {max(ts) * 1000:.0f} ms")
    text = "\n".join(lines)
    print(text)
    with (out_dir / "tsp_exact.md").open("a") as fh:
        fh.write(text + "\n")


def _print(row) -> None:
    gap = "-" if row["gap"] is None else f"{100 * row['gap']:.2f} %"
    print(f"  {row['instance']:<12} {row['solver']:<8} {row['status']:<9} {str(row['objective']):>10} "
          f"bound {str(row['bound']):>10} gap {gap:>8} {row['wall_time_s']:7.2f} s ({row['stop_reason']})",
          flush=True)


if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else Path("out/bench"))

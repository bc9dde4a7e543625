"""Exact TSP solvers against the issue-2 targets: ``dfj`` or ``circuit`` proves eil51 and
berlin52 optimal in < 5 s each and every TSPLIB instance up to 100 cities in < 60 s; MTZ's
honest bound and gap under a time limit; small random instances (8-24 points).

    PYTHONPATH=$PWD python bench/bench_tsp_exact.py [OUT_DIR]

Runs three studies (serially, in this process) into OUT_DIR/results.jsonl, writes
``hybridfab report``'s OUT_DIR/report and OUT_DIR/tsp_exact.md (the targets).
"""

from __future__ import annotations

import sys
from dataclasses import asdict
from pathlib import Path

from hybridfab.benchmarks.study.spec import (
    InstanceSet,
    SolverEntry,
    StageSettings,
    Study,
    StudyHeader,
    parse_study,
)
from hybridfab.benchmarks.study.store import read_rows
from hybridfab.benchmarks.study.sweep import run_sweep
from hybridfab.report.bench_report import write_report

DATA = Path(__file__).resolve().parents[1] / "tests" / "data" / "tsplib"
TARGETS_S = {"eil51": 5.0, "berlin52": 5.0, "pr76": 60.0, "kroB100": 60.0}
LIMIT_S = 60.0


def _study(name: str, limit_s: float, instances, solvers) -> Study:
    st = Study(StudyHeader(name=name, time_limit_s=limit_s), {"tsp": StageSettings()}, tuple(instances),
               tuple(SolverEntry("tsp", s) for s in solvers))
    data = asdict(st)
    for k in ("path", "sha256"):
        data.pop(k)
    data["stages"] = {}
    return parse_study(data)


def main(out_dir: Path) -> None:
    out_dir = Path(out_dir)
    files = InstanceSet("tsp", files=tuple(str(DATA / f"{n}.tsp") for n in TARGETS_S))
    small = [InstanceSet("tsp", generator="random_points", name=f"random{n}", seeds=(0, 1),
                         params={"n": n, "size_mm": 1000.0}) for n in (8, 16, 24)]
    for study in (_study("tsp-exact", LIMIT_S, [files], ["dfj", "circuit"]),
                  _study("tsp-exact-mtz", 30.0, [files], ["mtz"]),
                  _study("tsp-exact-small", 10.0, small, ["dfj", "circuit", "mtz"])):
        run_sweep(study, out_dir, executor="serial")
    rows = read_rows(out_dir)[0]
    for r in rows:
        _print(r)
    write_report(out_dir, out_dir / "report")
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
    with (out_dir / "tsp_exact.md").open("w") as fh:
        fh.write(text + "\n")


def _print(row) -> None:
    gap = "-" if row["gap"] is None else f"{100 * row['gap']:.2f} %"
    print(f"  {row['instance']:<12} {row['solver']:<8} {row['status']:<9} {str(row['objective']):>10} "
          f"bound {str(row['bound']):>10} gap {gap:>8} {row['wall_time_s']:7.2f} s ({row['stop_reason']})",
          flush=True)


if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else Path("out/bench"))

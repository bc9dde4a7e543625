"""``hybridfab demo --out DIR``: what ``make demo`` runs for now -- solve the bundled TSPLIB
instance berlin52 with every available TSP solver and write a small benchmark under DIR
(``tsp.json``, ``tsp.md``, ``tsp.png``, ``results.jsonl``) plus the best tour
(``berlin52_tour.json``, ``berlin52_tour.png``)."""

from __future__ import annotations

import json
from pathlib import Path

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"


def register(sub) -> None:
    p = sub.add_parser("demo", help="run the demo job (for now: a TSP solve and a solver benchmark)",
                       description="Solve the bundled TSP instance with every available solver and write a "
                                   "small benchmark report (JSON, markdown, PNG) under --out.")
    p.add_argument("--out", default="out", metavar="DIR", help="output folder (default out)")
    p.add_argument("--time-limit", type=float, default=5.0, metavar="S", help="per solver, s (default 5)")
    p.add_argument("--instance", default=str(EXAMPLES / "tsp" / "berlin52.tsp"), metavar="FILE.tsp",
                   help="TSPLIB instance (default: the bundled berlin52)")
    p.set_defaults(func=run)


def run(args) -> int:
    from hybridfab.benchmarks.harness import run_benchmark, write_reports
    from hybridfab.benchmarks.tsp import load_instance
    from hybridfab.errors import UserError
    from hybridfab.progress import progress
    from solvers import solvers_for

    if not args.time_limit > 0:
        raise UserError(f"--time-limit must be a positive number of seconds, got {args.time_limit:g}")
    if not Path(args.instance).is_file():
        raise UserError(f"demo instance {args.instance} not found; give --instance FILE.tsp")
    inst = load_instance(args.instance)
    names = solvers_for("tsp", available_only=True, problem=inst.problem)
    out = Path(args.out)
    print(f"demo: {inst.name} ({inst.size} cities, known optimum {inst.known_optimum:g}) with "
          f"{', '.join(names)}; {args.time_limit:g} s each")
    with progress("demo: tsp solvers", total=len(names)) as advance:
        def on_run(row):
            advance(1, description=f"{row['solver']}: {row['status']}")
            gap = "-" if row["gap"] is None else f"{100 * row['gap']:.2f} %"
            print(f"  {row['solver']:<9} {row['status']:<11} objective {row['objective']} bound {row['bound']} "
                  f"gap {gap} time {row['wall_time_s']:.2f} s")

        rows = []
        for name in names:
            row = run_benchmark("tsp", [inst], [name], time_limit_s=args.time_limit, on_run=on_run,
                                include_solution=True)[0]
            rows.append(row)
    paths = write_reports("tsp", rows, out, title=f"Demo: TSP solvers on {inst.name}")
    solved = [r for r in rows if r["objective"] is not None and r.get("solution") is not None]
    if solved:
        best = min(solved, key=lambda r: (r["objective"], r["wall_time_s"]))
        tour = [int(v) for v in best["solution"]]
        tour_json = out / f"{inst.name}_tour.json"
        tour_json.write_text(json.dumps({k: best[k] for k in ("instance", "solver", "status", "objective",
                                                                "bound", "wall_time_s")} | {"tour": tour}) + "\n")
        paths["tour"] = tour_json
        paths["tour_png"] = _plot_tour(inst.problem, tour, best, out / f"{inst.name}_tour.png")
    print()
    for kind, path in paths.items():
        print(f"{kind:>8}: {path}")
    return 0


def _plot_tour(problem, tour, row: dict, path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    pts = np.asarray(problem.points)
    order = np.r_[tour, tour[:1]] if problem.closed else np.asarray(tour)
    fig, ax = plt.subplots(figsize=(6, 5), dpi=110)
    ax.plot(pts[order, 0], pts[order, 1], "-", color="tab:blue", lw=1.2)
    ax.plot(pts[:, 0], pts[:, 1], "o", color="tab:orange", ms=3)
    ax.set_aspect("equal")
    ax.set_title(f"{problem.name}: {row['solver']} {row['status']}, length {row['objective']:g}")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path

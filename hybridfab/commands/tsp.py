"""``hybridfab tsp FILE.tsp [--solver NAME] [--time-limit S] [--seed N] [--open] [--json]``.

Solves a TSPLIB instance with one registered solver and prints the objective (in the
instance's own metric), bound, gap, status and time; ``--json`` prints one JSON object with
``solver, status, objective, bound, gap, wall_time_s, tour`` (0-based node indices in the
file's order, in visiting order, the first not repeated) and a few more keys.
"""

from __future__ import annotations

import json
import math


def _defaults() -> tuple[str, ...]:
    from hybridfab.driver import DEFAULT_CHAINS

    return DEFAULT_CHAINS["tsplib"]


def default_solver() -> str:
    """The first registered name of the driver's ``tsplib`` chain (fast heuristic, then exact)."""
    from hybridfab.driver import DEFAULT_CHAINS
    from solvers import solvers_for

    known = solvers_for("tsp")
    for name in DEFAULT_CHAINS["tsplib"]:
        if name in known:
            return name
    return known[0] if known else DEFAULT_CHAINS["tsplib"][0]


def register(sub) -> None:
    p = sub.add_parser("tsp", help="solve a TSPLIB instance",
                       description="Solve a TSPLIB instance (.tsp) with a registered TSP solver "
                                   "(see 'hybridfab solvers --stage tsp').")
    p.add_argument("file", metavar="FILE.tsp", help="TSPLIB file (EUC_2D, CEIL_2D, ATT, GEO or EXPLICIT)")
    p.add_argument("--solver", default=None,
                   help=f"solver name (default: the first registered of {', '.join(_defaults())})")
    p.add_argument("--time-limit", type=float, default=10.0, metavar="S",
                   help="wall-clock budget in seconds (default 10)")
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p.add_argument("--threads", type=int, default=1, help="backend threads (default 1)")
    p.add_argument("--open", action="store_true", help="an open path instead of a closed tour")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=run)


def run(args) -> int:
    from formulations.tsp.tsplib import read_tsplib
    from hybridfab.errors import UserError
    from solvers import SolveOptions, get_solver

    t = args.time_limit
    if not (t > 0 and math.isfinite(t)):
        raise UserError(f"--time-limit must be a positive number of seconds, got {t:g}")
    options = SolveOptions(time_limit_s=float(t), seed=args.seed, threads=args.threads)
    name = args.solver or default_solver()
    solver = get_solver("tsp", name)
    problem = read_tsplib(args.file, closed=not args.open)
    result = solver.solve(problem, options)
    tour = None if result.solution is None else [int(v) for v in result.solution]
    if args.json:
        d = result.to_dict()
        print(json.dumps({
            "instance": problem.name, "n": problem.n, "closed": problem.closed,
            "solver": name, "status": d["status"], "objective": d["objective"], "bound": d["bound"],
            "gap": d["gap"], "wall_time_s": d["wall_time_s"], "stop_reason": d["stop_reason"],
            "known_optimum": problem.optimum, "tour": tour,
        }))
    else:
        print(_text(problem, name, result))
    return 0 if result.status.has_solution else 1


def _text(problem, name, result) -> str:
    def num(x):
        return "-" if x is None else f"{x:.10g}"

    def pct(x):
        return "-" if x is None else f"{100 * x:.4g} %"

    kind = "closed tour" if problem.closed else "open path"
    lines = [f"{problem.name or 'instance'}: {problem.n} nodes, {problem.metric_name}, {kind}; solver {name}",
             f"  status     {result.status.value}" + (f" ({result.stop_reason})" if result.stop_reason else ""),
             f"  objective  {num(result.objective)}",
             f"  bound      {num(result.bound)}",
             f"  gap        {pct(result.gap)}"]
    if problem.optimum is not None and result.objective is not None:
        lines.append(f"  optimum    {num(problem.optimum)} (known; "
                     f"{pct((result.objective - problem.optimum) / problem.optimum)} above)")
    lines.append(f"  time       {result.wall_time_s:.3f} s")
    if not result.status.has_solution and result.log:
        lines.append(f"  log        {result.log.strip().splitlines()[-1][:200]}")
    return "\n".join(lines)

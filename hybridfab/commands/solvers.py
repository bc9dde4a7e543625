"""``hybridfab solvers [--json | --markdown]``: the registered solvers, one line each."""

from __future__ import annotations

import json


def register(sub) -> None:
    p = sub.add_parser("solvers", help="list the registered solvers",
                       description="List every registered solver: stage, name, kind, whether its "
                                   "backend is installed, what its bound is (proven lower bound or "
                                   "none) and the unit of its work limit (SolveOptions.work_limit).")
    p.add_argument("--json", action="store_true", help="print a JSON list")
    p.add_argument("--markdown", action="store_true",
                   help="print a Markdown table (the one in docs/reference/solvers.md)")
    p.add_argument("--stage", help="only this stage")
    p.set_defaults(func=run)


def run(args) -> int:
    from hybridfab.errors import UserError
    from solvers import describe_all

    rows = describe_all()
    stages = sorted({r["stage"] for r in rows})
    if args.stage is not None and args.stage not in stages:
        raise UserError(f"unknown stage {args.stage!r}; known stages: {', '.join(stages)}")
    rows = [r for r in rows if args.stage is None or r["stage"] == args.stage]
    if args.markdown:
        from hybridfab.docgen import solver_table

        table = solver_table().splitlines()
        keep = [ln for ln in table[2:] if args.stage is None or ln.startswith(f"| {args.stage} |")]
        print("\n".join(table[:2] + keep))
        return 0
    if args.json:
        print(json.dumps(rows, indent=1))
        return 0
    for r in rows:
        avail = "installed" if r["available"] else "missing: " + ",".join(r["requires"])
        print(f"{r['stage']:<11} {r['name']:<12} {r['kind']:<10} {avail:<10} bound {r['bound'] or '-':<10} "
              f"{r['description']}")
        if r["work_unit"]:
            print(f"{'':<11} {'':<12} work limit in {r['work_unit']}")
    return 0
